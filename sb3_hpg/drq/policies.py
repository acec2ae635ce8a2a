"""Policies of DrQ (SAC with a critic-trained encoder and DrQ's image augmentation)."""

import math
from typing import Any, ClassVar

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, Actor, SACPolicy
from torch import nn

from sb3_hpg.common.policies import EncodedPolicyMixin, check_observation_space, default_optimizer_kwargs
from sb3_hpg.common.torch_layers import DrQv2Encoder, orthogonal_init

#: how the actor's raw log-SD output is bounded (``log_std_squash``)
LOG_STD_SQUASHES = ("clamp", "tanh")
#: initialisations of the policy's networks (``weight_init``)
WEIGHT_INITS = ("default", "orthogonal")


def squash_log_std(
    log_std: th.Tensor, squash: str = "clamp", bounds: tuple[float, float] = (LOG_STD_MIN, LOG_STD_MAX)
) -> th.Tensor:
    """
    Bound a raw log-SD output: ``"clamp"`` (SB3's SAC) clamps it to ``bounds``; ``"tanh"`` (SAC-AE's, the DHPG
    authors' ``StochasticActor``) maps it smoothly, ``lo + 0.5 (hi - lo) (tanh(x) + 1)``.
    """
    low, high = bounds
    if squash == "tanh":
        return low + 0.5 * (high - low) * (th.tanh(log_std) + 1)
    return th.clamp(log_std, low, high)


def actor_distribution_from_features(actor: Actor, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Mean and log-SD of the (pre-tanh) Gaussian of an SB3 SAC ``Actor`` on already extracted features (the log-SD
    bounded as the actor's ``log_std_squash`` says: SB3's clamp for a plain ``Actor``)."""
    latent_pi = actor.latent_pi(features)
    mean, log_std = actor.mu(latent_pi).float(), actor.log_std(latent_pi).float()  # type: ignore[operator]
    squash = getattr(actor, "log_std_squash", "clamp")
    return mean, squash_log_std(log_std, squash, getattr(actor, "log_std_bounds", (LOG_STD_MIN, LOG_STD_MAX)))


def orthogonal_actor_init(actor: Actor, joint_head: bool = False) -> None:
    """
    The authors' ``utils.weight_init`` on an SB3 SAC actor: every Linear layer orthogonal (gain 1), zero biases.

    :param joint_head: ``False``: the mean and log-SD layers are each orthogonal on their own (the rows of each are
        orthonormal, those of one against the other's are not: inner products up to ~0.15 at |A| = 6, width 256);
        ``True``: they are initialised as one orthogonal ``(2 |A|, H)`` matrix split in its rows (the mean's first), as
        the authors' ``StochasticActor``, whose last layer is one ``Linear(H, 2 |A|)`` made orthogonal and then chunked
        into mean and log-SD (``models/core.py`` :144--153): all 2 |A| rows mutually orthonormal (for H >= 2 |A|).
        Either way the layers take the same random draws (one normal sample of 2 |A| H numbers, or two of |A| H), so
        the layers initialised after them are the same.
    """
    heads = [actor.mu, actor.log_std]
    if joint_head and not all(isinstance(head, nn.Linear) for head in heads):
        raise ValueError("joint_orthogonal_head needs linear mean and log-SD layers (no gSDE)")
    actor.latent_pi.apply(orthogonal_init)
    if not joint_head:
        actor.mu.apply(orthogonal_init)
        actor.log_std.apply(orthogonal_init)
        return
    with th.no_grad():
        weight = th.empty(
            sum(head.out_features for head in heads),
            actor.mu.in_features,
            dtype=actor.mu.weight.dtype,
            device=actor.mu.weight.device,
        )
        nn.init.orthogonal_(weight)
        for head, rows in zip(heads, weight.split([head.out_features for head in heads], dim=0), strict=True):
            head.weight.copy_(rows)
            nn.init.zeros_(head.bias)


class DrQActor(Actor):
    """
    SB3's SAC ``Actor`` with a choice of how its log-SD is bounded, in training and when acting.

    :param log_std_squash: ``"clamp"`` (SB3's) or ``"tanh"`` (see :func:`squash_log_std`)
    :param log_std_bounds: (lo, hi) of the log-SD
    :param kwargs: the arguments of SB3's ``Actor``
    """

    def __init__(
        self,
        *args: Any,
        log_std_squash: str = "clamp",
        log_std_bounds: tuple[float, float] = (LOG_STD_MIN, LOG_STD_MAX),
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.log_std_squash = log_std_squash
        self.log_std_bounds = (float(log_std_bounds[0]), float(log_std_bounds[1]))

    def get_action_dist_params(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, dict[str, th.Tensor]]:
        if self.use_sde or (self.log_std_squash, self.log_std_bounds) == ("clamp", (LOG_STD_MIN, LOG_STD_MAX)):
            return super().get_action_dist_params(obs)  # type: ignore[arg-type]
        features = self.extract_features(obs, self.features_extractor)
        latent_pi = self.latent_pi(features)
        mean = self.mu(latent_pi)
        return mean, squash_log_std(self.log_std(latent_pi), self.log_std_squash, self.log_std_bounds), {}  # type: ignore[operator]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {
            **super()._get_constructor_parameters(),
            "log_std_squash": self.log_std_squash,
            "log_std_bounds": self.log_std_bounds,
        }


def check_log_std_options(squash: str, bounds: Any) -> tuple[float, float]:
    """Validate ``log_std_squash`` and ``log_std_bounds``; returns the bounds as floats."""
    if squash not in LOG_STD_SQUASHES:
        raise ValueError(f"log_std_squash must be one of {LOG_STD_SQUASHES}, got {squash!r}")
    try:
        low, high = (float(value) for value in bounds)
    except (TypeError, ValueError):
        raise ValueError(f"log_std_bounds must be a pair (lo, hi) of floats with lo < hi, got {bounds!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ValueError(f"log_std_bounds must be a pair (lo, hi) of finite floats with lo < hi, got {bounds!r}")
    return low, high


def sample_squashed(mean: th.Tensor, log_std: th.Tensor, n_samples: int) -> th.Tensor:
    """``n_samples`` reparameterised tanh-Gaussian samples per row, shape ``(n_samples, *mean.shape)``."""
    noise = th.randn((n_samples, *mean.shape), device=mean.device, dtype=mean.dtype)
    return th.tanh(mean + log_std.exp() * noise)


class DrQPolicy(EncodedPolicyMixin, SACPolicy):
    """
    Policy of DrQ: SB3's SAC actor (tanh-Gaussian) and twin critic with a Polyak target, on one online encoder E
    shared by actor and critic and trained by the critic (the actor reads its features detached; a
    Polyak-averaged target encoder serves the target critic). The base of every SAC-family policy of this package
    (HomomorphicSAC's, DBC's, DeepMDP's, SAC-AE's).

    :param observation_space: Observation space (a flat Box for states, a uint8 channel-first image for pixels)
    :param action_space: Action space (Box)
    :param lr_schedule: Learning rate schedule, used by every network optimiser
    :param net_arch: Hidden layers of actor and critic (default ``[256, 256]``, the DHPG paper's width; DrQ's paper:
        ``[1024, 1024]``)
    :param activation_fn: Activation function
    :param use_sde: not supported
    :param log_std_init: Initial log-SD (gSDE only, which is not supported)
    :param use_expln: gSDE only
    :param clip_mean: Clip of the Gaussian mean of SB3's actor
    :param features_extractor_class: Encoder E (default ``FlattenExtractor``; ``DrQv2Encoder`` in ``CnnPolicy``)
    :param features_extractor_kwargs: Keyword arguments of the encoder
    :param normalize_images: Whether to divide images by 255
    :param optimizer_class: Optimiser class (Adam)
    :param optimizer_kwargs: Extra optimiser keyword arguments
    :param n_critics: Number of Q networks
    :param share_features_extractor: One encoder for actor and critic, trained by the critic (default); ``False``:
        the actor has its own encoder, trained by the actor loss (SB3's meaning)
    :param log_std_squash: how the actors' log-SD output is bounded: ``"clamp"`` (default, SB3's: clamped to
        ``log_std_bounds``) or ``"tanh"`` (the DHPG authors' and SAC-AE's ``lo + 0.5 (hi - lo) (tanh(x) + 1)``: a zero
        output is the midpoint, SD exp(-4) = 0.018 for (-10, 2), where the clamp gives SD 1)
    :param log_std_bounds: (lo, hi) of the actors' log-SD (default SB3's (-20, 2); the authors': (-10, 2))
    :param weight_init: ``"default"`` (PyTorch's initialisation of SB3's actor and critic) or ``"orthogonal"`` (the
        authors' ``utils.weight_init``: orthogonal weights and zero biases for every Linear layer of the actor(s) and
        critic; the pixel encoder is orthogonal either way)
    :param joint_orthogonal_head: with ``weight_init="orthogonal"``: ``False`` (default) each actor's mean and log-SD
        layers are orthogonal each on its own; ``True`` (the authors' ``StochasticActor``, set by the
        ``defaults="authors"`` tables of DrQ and HomomorphicSAC) they are one orthogonal matrix split in its rows
        (:func:`orthogonal_actor_init`), for every actor of the policy (the abstract actor too)
    :param target_actor: a Polyak-averaged copy of the actor, ``actor_target`` (averaged with the critic target),
        built only when ``True`` (set by the algorithm)
    """

    #: the encoder when ``features_extractor_class`` is not given
    default_features_extractor_class: ClassVar[type[BaseFeaturesExtractor]] = FlattenExtractor
    #: the algorithm's name in messages
    algorithm_name: ClassVar[str] = "DrQ"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        use_sde: bool = False,
        log_std_init: float = -3,
        use_expln: bool = False,
        clip_mean: float = 2.0,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        log_std_squash: str = "clamp",
        log_std_bounds: tuple[float, float] = (LOG_STD_MIN, LOG_STD_MAX),
        weight_init: str = "default",
        joint_orthogonal_head: bool = False,
        target_actor: bool = False,
    ) -> None:
        self.log_std_bounds = check_log_std_options(log_std_squash, log_std_bounds)
        self.log_std_squash = log_std_squash
        if weight_init not in WEIGHT_INITS:
            raise ValueError(f"weight_init must be one of {WEIGHT_INITS}, got {weight_init!r}")
        self.weight_init = weight_init
        if not isinstance(joint_orthogonal_head, bool):
            raise ValueError(f"joint_orthogonal_head must be True or False, got {joint_orthogonal_head!r}")
        if joint_orthogonal_head and weight_init != "orthogonal":
            raise ValueError(
                f"joint_orthogonal_head=True initialises the actors' heads orthogonally: it needs "
                f"weight_init='orthogonal', got weight_init={weight_init!r}"
            )
        self.joint_orthogonal_head = joint_orthogonal_head
        if not isinstance(target_actor, bool):
            raise ValueError(f"target_actor must be True or False, got {target_actor!r}")
        self.target_actor = target_actor
        check_observation_space(observation_space, self.algorithm_name)
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"{self.algorithm_name} needs a continuous (Box) action space, got {action_space}")
        if use_sde:
            raise ValueError(f"{self.algorithm_name} does not support gSDE (use_sde=True)")
        encoder_class = features_extractor_class or self.default_features_extractor_class
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            use_sde=False,
            log_std_init=log_std_init,
            use_expln=use_expln,
            clip_mean=clip_mean,
            features_extractor_class=encoder_class,
            features_extractor_kwargs=DrQv2Encoder.policy_features_extractor_kwargs(
                encoder_class, features_extractor_kwargs, normalize_images
            ),
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=default_optimizer_kwargs(optimizer_class, optimizer_kwargs),
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> DrQActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return DrQActor(**actor_kwargs, **self.actor_squash_kwargs()).to(self.device)

    def actor_squash_kwargs(self) -> dict[str, Any]:
        """The log-SD options of every actor of the policy (the abstract actor's too)."""
        return dict(log_std_squash=self.log_std_squash, log_std_bounds=self.log_std_bounds)

    def _build(self, lr_schedule: Schedule) -> None:
        self._build_sac_actor_critic(lr_schedule)
        if self.weight_init == "orthogonal":
            orthogonal_actor_init(self.actor, self.joint_orthogonal_head)
            for module in self.critic.q_networks:
                module.apply(orthogonal_init)
            self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_target: DrQActor | None = None
        if self.target_actor:
            shared = self.share_features_extractor
            self.actor_target = self.make_actor(
                features_extractor=self.critic_target.features_extractor if shared else None
            )
            for name in ("latent_pi", "mu", "log_std", *(() if shared else ("features_extractor",))):
                getattr(self.actor_target, name).load_state_dict(getattr(self.actor, name).state_dict())
            self.actor_target.set_training_mode(False)

    def target_network_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        pairs = super().target_network_pairs()
        if getattr(self, "actor_target", None) is not None:
            pairs = [*pairs, (self.actor, self.actor_target)]
        return pairs

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = {key: value for key, value in super()._get_constructor_parameters().items() if key != "use_sde"}
        return {
            **data,
            "share_features_extractor": self.share_features_extractor,
            "log_std_squash": self.log_std_squash,
            "log_std_bounds": self.log_std_bounds,
            "weight_init": self.weight_init,
            "joint_orthogonal_head": self.joint_orthogonal_head,
            "target_actor": self.target_actor,
        }


MlpPolicy = DrQPolicy


class CnnPolicy(DrQPolicy):
    """DrQ policy for pixel observations: :class:`DrQPolicy` with ``DrQv2Encoder`` (50 features) by default."""

    default_features_extractor_class = DrQv2Encoder
