"""DeepMDP (Gelada et al., ICML 2019) on this package's SAC batch path."""

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import is_image_space
from torch.nn import functional as F

from sb3_hpg.baselines.representation import (
    AUTHORS_SAC,
    REPRESENTATION_STEPS,
    LatentModelSAC,
    check_choice,
)
from sb3_hpg.common.decoders import PixelDecoder, reconstruction_target
from sb3_hpg.common.off_policy import EncodedBatch
from sb3_hpg.deepmdp.policies import CnnPolicy, DeepMDPPolicy, MlpPolicy

#: DeepMDP's tables of defaults (``defaults=``): ``"paper"`` is this signature's; ``"authors"`` the released agent
DEFAULT_TABLES: dict[str, dict[str, Any]] = {
    "paper": {},
    "authors": {
        **AUTHORS_SAC,
        "model_targets": "n_step",  # the batch's n-step reward and o_{t+n}
        "model_weight_decay": 1e-7,  # weight_lambda (transition_reward_opt)
        "reconstruction_coef": 1.0,  # decoder on: loss = mse(preprocess(o_{t+n}), D(sample of P_hat(E(o_t), a)))
        "reconstruction_step": "separate",  # update_encoder_and_decoder after critic, actor and targets
        "decoder_weight_decay": 1e-7,  # decoder_weight_lambda
        "policy_kwargs": {
            **AUTHORS_SAC["policy_kwargs"],
            "representation_net_arch": [256, 256],  # RewardPredictor, ProbabilisticTransitionModel
            "transition_sigma": "sigmoid",  # 1e-4 + (10 - 1e-4) sigmoid (transition_model.py:384-385)
            "reward_input": "next_latent",  # R_hat(sample of P_hat(z, a)), deepmdp.py:138-140
        },
    },
}


class DeepMDP(LatentModelSAC):
    """
    DeepMDP (Gelada et al., ICML 2019): SAC whose encoder phi is trained, with the critic, by the DeepMDP latent
    losses, one of the DHPG paper's pixel baselines (run there from the DBC code base's DeepMDP agent).

    Losses of each gradient step, on the 1-step fields of the batch (z = phi(o_t) with gradient, z' the target
    encoder's phi(o_{t+1}), a fixed target), back-propagated together with the critic's soft n-step TD loss:

    - transition loss (weight ``transition_coef``): with the policy's ``transition_model="gaussian"`` (default) the
      NLL of z' under P_hat(. | z, a); with ``"deterministic"`` ``||P_hat(z, a) - z'||^2``; terminal steps masked.
      It trains P_hat and the encoder.
    - reward loss (weight ``reward_coef``): ``(R_hat(z, a) - r_t)^2``; it trains R_hat and the encoder.

    - reconstruction loss (weight ``reconstruction_coef``, default 0: off; pixels only): the DBC code base's DeepMDP
      agent's pixel decoder, which the DHPG paper ran ("DeepMDP ... requires image reconstruction"): a SAC-AE
      :class:`~sb3_hpg.common.decoders.PixelDecoder` D reconstructs the next observation o_{t+1} from a
      reparameterised sample of P_hat(. | z, a) (the mean with ``transition_model="deterministic"``), target
      o_{t+1} quantised to ``reconstruction_bits`` bits and centred as SAC-AE / DBC preprocess it. It trains D,
      P_hat and the encoder. (The DBC code reconstructs the first RGB frame of the stack and steps it separately;
      here the whole frame stack, in the same step as the other losses.)

    The actor reads phi's features detached. Not implemented: the DeepMDP paper's Lipschitz (gradient penalty)
    regularisation of P_hat and R_hat (``docs/differences.rst``, "Baselines: DBC, DeepMDP, SAC-AE").

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param transition_coef: weight of the transition loss (default 1)
    :param reward_coef: weight of the reward loss (default 1)
    :param reconstruction_coef: weight of the next-observation reconstruction loss (0: no decoder; the DBC code
        base: 1)
    :param reconstruction_bits: bit depth of the reconstruction target (SAC-AE / DBC: 5)
    :param reconstruction_step: ``"joint"`` (default): the reconstruction loss is back-propagated with the critic's
        and the latent-model losses, its decoder stepped by the latent model's optimiser; ``"separate"`` (the
        authors', ``deepmdp.py:211-230, :268-269``): after the critic, actor and target updates, o_t is encoded again
        (the encoder has just been stepped by the critic loss) and the reconstruction loss steps the encoder and the
        decoder (its own optimiser) alone: the encoder takes two optimiser steps per update; P_hat's gradient from
        it is not stepped. The target's noise is drawn before P_hat's sample (the authors' order).
    :param decoder_weight_decay: L2 weight decay of the decoder's parameters (default 0; the authors'
        ``decoder_weight_lambda`` 1e-7)
    :param defaults: the table of defaults of the arguments not given: ``"paper"`` (default: this signature's) or
        ``"authors"`` (:data:`DEFAULT_TABLES`: the authors' released DeepMDP agent, ``cfgs/agent/deepmdp_aug.yaml``,
        update for update, its model optimiser stepping; the decoder on image observations only, as their agent
        runs on pixels only)
    :param kwargs: ``model_targets`` (the reconstruction target is o_{t+1} or, with ``"n_step"``, o_{t+n}),
        ``model_weight_decay`` (:class:`~sb3_hpg.baselines.LatentModelSAC`), the arguments of
        :class:`~sb3_hpg.baselines.RepresentationSAC` (``learning_rate``, ``n_steps``, ``augment_images``,
        ``policy_delay``, ``ent_coef``, ...) and of SB3's ``SAC``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy}
    default_tables: ClassVar[dict[str, dict[str, Any]]] = DEFAULT_TABLES
    policy: DeepMDPPolicy

    def __init__(
        self,
        policy: Any,
        env: Any,
        reconstruction_coef: float | None = None,
        reconstruction_bits: int = 5,
        reconstruction_step: str | None = None,
        decoder_weight_decay: float | None = None,
        defaults: str = "paper",
        **kwargs: Any,
    ) -> None:
        env, own = self._resolve_defaults(
            defaults,
            env,
            kwargs,
            dict(
                reconstruction_coef=(reconstruction_coef, 0.0),
                reconstruction_step=(reconstruction_step, "joint"),
                decoder_weight_decay=(decoder_weight_decay, 0.0),
            ),
        )
        reconstruction_coef = own["reconstruction_coef"]
        self.defaults = defaults
        self._check_coefficients(
            reconstruction_coef=reconstruction_coef, decoder_weight_decay=own["decoder_weight_decay"]
        )
        if isinstance(reconstruction_bits, bool) or reconstruction_bits not in range(1, 9):
            raise ValueError(f"reconstruction_bits must be an integer in [1, 8], got {reconstruction_bits!r}")
        self.reconstruction_coef = float(reconstruction_coef)
        self.reconstruction_bits = int(reconstruction_bits)
        self.reconstruction_step = check_choice("reconstruction_step", own["reconstruction_step"], REPRESENTATION_STEPS)
        self.decoder_weight_decay = float(own["decoder_weight_decay"])
        super().__init__(policy, env, **kwargs)

    @classmethod
    def _adapt_table(cls, table: dict[str, Any], env: Any) -> dict[str, Any]:
        if env is not None and not is_image_space(env.observation_space, check_channels=False):
            # the authors' DeepMDP runs on pixels only (utils._PIXEL_AGENTS): no decoder of state vectors
            return {k: v for k, v in table.items() if k not in ("reconstruction_coef", "reconstruction_step")}
        return table

    def _algorithm_policy_kwargs(self) -> dict[str, Any]:
        kwargs = {**super()._algorithm_policy_kwargs(), "next_observation_decoder": self.reconstruction_coef > 0}
        if self.reconstruction_coef > 0 and (self.reconstruction_step == "separate" or self.decoder_weight_decay):
            kwargs.update(
                separate_decoder_optimizer=self.reconstruction_step == "separate",
                decoder_weight_decay=self.decoder_weight_decay,
            )
        return kwargs

    def _setup_model(self) -> None:
        if self.reconstruction_coef > 0:
            if not is_image_space(self.observation_space, check_channels=False):
                raise ValueError(
                    f"DeepMDP's reconstruction loss (reconstruction_coef={self.reconstruction_coef}) decodes image "
                    f"observations (uint8, channel-first), got {self.observation_space}; set reconstruction_coef=0"
                )
            if not self.policy_kwargs.get("normalize_images", True):
                raise ValueError(
                    "DeepMDP builds its reconstruction target from uint8 images: keep normalize_images=True"
                )
        super()._setup_model()

    def _separate(self) -> bool:
        return self.reconstruction_step == "separate" and self.reconstruction_coef > 0

    def _has_separate_step(self) -> bool:
        return self._separate()

    def _separate_step_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.representation.decoder.optimizer]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        if self._separate():
            state_dicts = [*state_dicts, "representation.decoder.optimizer"]
        return state_dicts, tensors

    def _representation_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        losses, total = self._latent_model_losses(batch)
        parts = {"transition_loss": losses.transition, "reward_loss": losses.reward}
        decoder: PixelDecoder | None = getattr(self.representation, "decoder", None)
        if decoder is not None and not self._separate():
            predicted = losses.next_mean
            if self.representation.transition_model_type == "gaussian":
                predicted = predicted + losses.next_std * th.randn_like(predicted)
            target = reconstruction_target(self._model_targets(batch)[3], self.reconstruction_bits)
            parts["reconstruction_loss"] = F.mse_loss(decoder(predicted), target)
            total = total + self.reconstruction_coef * parts["reconstruction_loss"]
        return total, parts

    def _separate_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """The authors' ``update_encoder_and_decoder``: D(sample of P_hat(E(o_t), a_t)) against the target."""
        features = self.policy.critic_features(batch.observations)  # the encoder as the critic step left it
        target = reconstruction_target(self._model_targets(batch)[3], self.reconstruction_bits)
        mean, std = self.representation.transition_model(features, batch.actions)
        predicted = mean + std * th.randn_like(std) if self.representation.transition_model_type == "gaussian" else mean
        reconstruction = F.mse_loss(self.representation.decoder(predicted), target)
        return self.reconstruction_coef * reconstruction, {"reconstruction_loss": reconstruction}
