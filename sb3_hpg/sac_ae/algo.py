"""SAC-AE: SAC with a regularised deterministic autoencoder (Yarats et al., AAAI 2021) on this package's batch path."""

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import is_image_space
from torch.nn import functional as F

from sb3_hpg.baselines.representation import AUTHORS_SAC, REPRESENTATION_STEPS, RepresentationSAC, check_choice
from sb3_hpg.common.decoders import reconstruction_target
from sb3_hpg.common.off_policy import EncodedBatch
from sb3_hpg.sac_ae.policies import CnnPolicy, PixelDecoder, SACAEPolicy

#: SAC-AE's tables of defaults (``defaults=``): ``"paper"`` is this signature's; ``"authors"`` the released agent
DEFAULT_TABLES: dict[str, dict[str, Any]] = {
    "paper": {},
    "authors": {
        **AUTHORS_SAC,
        "reconstruction_step": "separate",  # update_encoder_and_decoder after critic, actor and targets
        "critic_trains_encoder": False,  # critic_opt holds the critic only (sacae.py:72, :137-139, :192)
    },
}


class SACAE(RepresentationSAC):
    """
    SAC-AE (Yarats et al., "Improving Sample Efficiency in Model-Free Reinforcement Learning from Images",
    AAAI 2021): SAC whose pixel encoder is trained, with the critic, by the reconstruction loss of a deterministic
    decoder (a regularised autoencoder), one of the DHPG paper's pixel baselines. Pixel observations only.

    Loss of each gradient step, back-propagated together with the critic's soft n-step TD loss:
    ``||D(z) - target(o_t)||^2 (mean over pixels) + decoder_latent_coef * 0.5 ||z||^2 (mean over the batch)``, with
    z = E(o_t) and the target the observation as SAC-AE preprocesses it: quantised to ``reconstruction_bits`` bits,
    scaled to [-0.5, 0.5) and dequantised with uniform noise of one bin. With augmentation on, o_t is the shifted
    image that the encoder read. The decoder's optimiser has weight decay ``decoder_weight_decay`` (the decoder
    only). The actor reads the features detached. Differences from SAC-AE's code: ``docs/differences.rst``,
    "Baselines: DBC, DeepMDP, SAC-AE".

    :param policy: ``"CnnPolicy"`` (the encoder must be a ``DrQv2Encoder``: the decoder mirrors it)
    :param env: The environment to learn from (uint8 channel-first images; if registered in Gym, can be str)
    :param decoder_latent_coef: lambda_z, the weight of the L2 penalty on the latent (SAC-AE: 1e-6)
    :param decoder_weight_decay: lambda_theta, the decoder's weight decay (SAC-AE: 1e-7)
    :param reconstruction_bits: bit depth of the reconstruction target (SAC-AE: 5; 8 keeps every level)
    :param reconstruction_step: ``"joint"`` (default): the reconstruction loss is back-propagated with the critic's,
        one step of critic, encoder and decoder; ``"separate"`` (the authors', ``sacae.py:174-200, :234-236``): a
        step of the encoder and the decoder alone, after the critic, actor and target updates
    :param critic_trains_encoder: whether the critic's TD loss trains the encoder (default ``True``); ``False``: the
        authors' (their critic optimiser holds the critic only, ``sacae.py:72``, and the encoder's TD gradient is
        discarded before the autoencoder step, ``:192``): the encoder is a pure autoencoder. With
        ``reconstruction_step="separate"`` the step reuses the critic step's forward pass of o_t (the encoder has not
        moved since), where the authors encode o_t twice
    :param defaults: the table of defaults of the arguments not given: ``"paper"`` (default: this signature's) or
        ``"authors"`` (:data:`DEFAULT_TABLES`: the authors' released SAC-AE agent, ``cfgs/agent/sacae_aug.yaml``,
        update for update)
    :param kwargs: the arguments of :class:`~sb3_hpg.baselines.RepresentationSAC` (``learning_rate``,
        ``n_steps``, ``augment_images``, ``policy_delay``, ``ent_coef``, ...) and of SB3's ``SAC``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"CnnPolicy": CnnPolicy}
    default_tables: ClassVar[dict[str, dict[str, Any]]] = DEFAULT_TABLES
    policy: SACAEPolicy
    representation: PixelDecoder

    def __init__(
        self,
        policy: str | type[SACAEPolicy],
        env: Any,
        decoder_latent_coef: float = 1e-6,
        decoder_weight_decay: float = 1e-7,
        reconstruction_bits: int = 5,
        reconstruction_step: str | None = None,
        critic_trains_encoder: bool | None = None,
        defaults: str = "paper",
        **kwargs: Any,
    ) -> None:
        if policy == "MlpPolicy":
            raise ValueError(
                "SACAE reconstructs image observations and has no 'MlpPolicy': use 'CnnPolicy' on pixels "
                "(for state observations: DBC, DeepMDP or SAC)"
            )
        env, own = self._resolve_defaults(
            defaults,
            env,
            kwargs,
            dict(
                reconstruction_step=(reconstruction_step, "joint"), critic_trains_encoder=(critic_trains_encoder, True)
            ),
        )
        self.defaults = defaults
        self._check_coefficients(decoder_latent_coef=decoder_latent_coef, decoder_weight_decay=decoder_weight_decay)
        if isinstance(reconstruction_bits, bool) or reconstruction_bits not in range(1, 9):
            raise ValueError(f"reconstruction_bits must be an integer in [1, 8], got {reconstruction_bits!r}")
        if not isinstance(own["critic_trains_encoder"], bool):
            raise ValueError(f"critic_trains_encoder must be True or False, got {own['critic_trains_encoder']!r}")
        self.decoder_latent_coef = float(decoder_latent_coef)
        self.decoder_weight_decay = float(decoder_weight_decay)
        self.reconstruction_bits = int(reconstruction_bits)
        self.reconstruction_step = check_choice("reconstruction_step", own["reconstruction_step"], REPRESENTATION_STEPS)
        self.critic_trains_encoder = own["critic_trains_encoder"]
        super().__init__(policy, env, **kwargs)

    def _algorithm_policy_kwargs(self) -> dict[str, Any]:
        return {**super()._algorithm_policy_kwargs(), "decoder_weight_decay": self.decoder_weight_decay}

    def _setup_model(self) -> None:
        if not is_image_space(self.observation_space, check_channels=False):
            raise ValueError(
                f"SACAE reconstructs image observations (uint8, channel-first), got {self.observation_space}; "
                "for state observations use DBC, DeepMDP or SAC"
            )
        if not self.policy_kwargs.get("normalize_images", True):
            raise ValueError("SACAE builds its reconstruction target from uint8 images: keep normalize_images=True")
        super()._setup_model()

    def _reconstruction_target(self, observations: th.Tensor) -> th.Tensor:
        """SAC-AE's ``preprocess_obs``: quantise [0, 255] to ``reconstruction_bits`` bits, centre, dequantise."""
        return reconstruction_target(observations, self.reconstruction_bits)

    def _reads_one_step_fields(self) -> bool:
        # SAC-AE reconstructs o_t; the package's default still encodes o_{t+1} (its random draws kept as they were)
        return self.reconstruction_step == "joint"

    def _has_separate_step(self) -> bool:
        return self.reconstruction_step == "separate"

    def _critic_side_optimizers(self) -> list[th.optim.Optimizer]:
        return [] if self._has_separate_step() else super()._critic_side_optimizers()

    def _separate_step_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.representation.optimizer]

    def _critic_loss(self, batch: EncodedBatch, *args: Any, **kwargs: Any) -> Any:
        if not self.critic_trains_encoder:  # the TD loss reads the features detached: no gradient into the encoder
            batch = batch._replace(features=batch.features.detach())
        return super()._critic_loss(batch, *args, **kwargs)

    def _autoencoder_loss(self, latents: th.Tensor, observations: th.Tensor) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        target = self._reconstruction_target(observations)
        reconstruction = F.mse_loss(self.representation(latents), target)
        latent_penalty = 0.5 * latents.pow(2).sum(dim=1).mean()
        total = reconstruction + self.decoder_latent_coef * latent_penalty
        return total, {"reconstruction_loss": reconstruction, "latent_loss": latent_penalty}

    def _representation_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        if self._has_separate_step():
            return th.zeros((), device=batch.features.device), {}
        latents = batch.features
        reconstruction = F.mse_loss(self.representation(latents), self._reconstruction_target(batch.observations))
        latent_penalty = 0.5 * latents.pow(2).sum(dim=1).mean()
        total = reconstruction + self.decoder_latent_coef * latent_penalty
        return total, {"reconstruction_loss": reconstruction, "latent_loss": latent_penalty}

    def _separate_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """The authors' ``update_encoder_and_decoder``: reconstruction of o_t plus the latent penalty."""
        # the encoder has not moved since the critic step when the critic does not train it: reuse that forward pass
        latents = batch.features if not self.critic_trains_encoder else self.policy.critic_features(batch.observations)
        return self._autoencoder_loss(latents, batch.observations)
