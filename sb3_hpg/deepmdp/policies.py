"""Policies of DeepMDP: SAC with a latent transition model and a latent reward model."""

from typing import Any

from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_hpg.baselines.representation import LatentModelSACPolicy
from sb3_hpg.common.decoders import mirror_decoder
from sb3_hpg.common.torch_layers import DrQv2Encoder


class DeepMDPPolicy(LatentModelSACPolicy):
    """
    Policy of DeepMDP: SB3's SAC actor and twin critic on a shared encoder E (trained by the critic and the
    DeepMDP latent losses; the actor reads it detached), and ``representation``, a
    :class:`~sb3_hpg.common.latent_models.LatentModel` on E's features: the latent transition model P_hat(z' | z, a)
    and the latent reward model R_hat(z, a) (DeepMDP's, and the DBC code base's DeepMDP agent's).

    Parameters: those of :class:`~sb3_hpg.common.representation.LatentModelSACPolicy` (``transition_model``:
    ``"gaussian"``, default, the probabilistic model of the DBC code base's DeepMDP agent, which the DHPG paper
    ran; ``"deterministic"``, the DeepMDP paper's point prediction) and
    :class:`~sb3_hpg.common.representation.RepresentationSACPolicy`, and

    :param next_observation_decoder: also build ``representation.decoder``, a SAC-AE pixel decoder mirroring the
        encoder, of o_{t+1} from the predicted next latent (set by the algorithm: ``reconstruction_coef > 0``)
    :param separate_decoder_optimizer: the decoder has its own optimiser, ``representation.decoder.optimizer``,
        and the latent model's holds P_hat and R_hat only (set by the algorithm: ``reconstruction_step="separate"``)
    :param decoder_weight_decay: L2 weight decay of the decoder's parameters (set by the algorithm)
    """

    algorithm_name = "DeepMDP"
    reward_input = "latent_action"

    def __init__(
        self,
        *args: Any,
        next_observation_decoder: bool = False,
        separate_decoder_optimizer: bool = False,
        decoder_weight_decay: float = 0.0,
        **kwargs: Any,
    ) -> None:
        self.next_observation_decoder = bool(next_observation_decoder)
        self.separate_decoder_optimizer = bool(separate_decoder_optimizer)
        self.decoder_weight_decay = float(decoder_weight_decay)
        super().__init__(*args, **kwargs)

    def _make_representation(self, features_dim: int, action_dim: int) -> nn.Module:
        model = super()._make_representation(features_dim, action_dim)
        if self.next_observation_decoder:  # a submodule: stepped by the representation optimiser, saved with it
            model.decoder = mirror_decoder(
                self.critic.features_extractor,
                self.observation_space,
                features_dim,
                "DeepMDP (reconstruction_coef > 0)",
            )
        return model

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        decoder = getattr(self.representation, "decoder", None)
        if decoder is None or not (self.separate_decoder_optimizer or self.decoder_weight_decay):
            return
        decoder_ids = {id(p) for p in decoder.parameters()}
        model_parameters = [p for p in self.representation.parameters() if id(p) not in decoder_ids]
        kwargs = {**self.optimizer_kwargs, **self._representation_optimizer_kwargs()}
        decoder_group = {"params": list(decoder.parameters()), "weight_decay": self.decoder_weight_decay}
        if self.separate_decoder_optimizer:
            self.representation.optimizer = self.optimizer_class(model_parameters, lr=lr_schedule(1), **kwargs)
            decoder.optimizer = self.optimizer_class(  # type: ignore[call-arg]
                [decoder_group], lr=lr_schedule(1), **self.optimizer_kwargs
            )
        else:
            self.representation.optimizer = self.optimizer_class(
                [{"params": model_parameters}, decoder_group], lr=lr_schedule(1), **kwargs
            )

    def _representation_arguments(self) -> dict[str, Any]:
        arguments = {**super()._representation_arguments(), "next_observation_decoder": self.next_observation_decoder}
        if self.separate_decoder_optimizer or self.decoder_weight_decay:
            arguments.update(
                separate_decoder_optimizer=self.separate_decoder_optimizer,
                decoder_weight_decay=self.decoder_weight_decay,
            )
        return arguments


MlpPolicy = DeepMDPPolicy


class CnnPolicy(DeepMDPPolicy):
    """DeepMDP policy for pixel observations: :class:`DeepMDPPolicy` with ``DrQv2Encoder`` (50 features) by default."""

    default_features_extractor_class = DrQv2Encoder
