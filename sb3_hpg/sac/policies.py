"""Policies of HomomorphicSAC (stochastic DHPG with policy lifting)."""

import copy
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, Actor, SACPolicy
from torch import nn

from sb3_hpg.common.policies import HomomorphicPolicyMixin, check_observation_space, default_optimizer_kwargs
from sb3_hpg.common.torch_layers import DrQv2Encoder


def actor_distribution_from_features(actor: Actor, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Mean and log-SD of the (pre-tanh) Gaussian of an SB3 SAC ``Actor`` on already extracted features."""
    latent_pi = actor.latent_pi(features)
    mean, log_std = actor.mu(latent_pi).float(), actor.log_std(latent_pi).float()  # type: ignore[operator]
    return mean, th.clamp(log_std, LOG_STD_MIN, LOG_STD_MAX)


def sample_squashed(mean: th.Tensor, log_std: th.Tensor, n_samples: int) -> th.Tensor:
    """``n_samples`` reparameterised tanh-Gaussian samples per row, shape ``(n_samples, *mean.shape)``."""
    noise = th.randn((n_samples, *mean.shape), device=mean.device, dtype=mean.dtype)
    return th.tanh(mean + log_std.exp() * noise)


class HomomorphicSACPolicy(HomomorphicPolicyMixin, SACPolicy):
    """
    Policy of HomomorphicSAC: SB3's SAC actor pi_up_theta(a | s) (the acting, lifted policy) and twin critic
    Q_psi with target; the MDP homomorphism h = (f, g) with abstract transition and reward models; the
    stochastic abstract actor pi_bar_theta_bar(a_bar | s_bar) (tanh-Gaussian, with a Polyak target) and the
    twin abstract critic Q_bar (with target). The two policies are coupled by the lifting loss.

    :param observation_space: Observation space
    :param action_space: Action space (Box)
    :param lr_schedule: Learning rate schedule, used by every network optimiser
    :param net_arch: Hidden layers of actor and critic (default ``[256, 256]``)
    :param activation_fn: Activation function
    :param log_std_init: Initial log-SD (only used with gSDE, which is not supported)
    :param clip_mean: Clip of the Gaussian mean of SB3's actor
    :param features_extractor_class: Encoder E (``FlattenExtractor`` for states, ``DrQv2Encoder`` for pixels)
    :param features_extractor_kwargs: Keyword arguments of the encoder
    :param normalize_images: Whether to divide images by 255
    :param optimizer_class: Optimiser class (Adam)
    :param optimizer_kwargs: Extra optimiser keyword arguments
    :param n_critics: Number of Q networks of the actual and the abstract critic
    :param share_features_extractor: One online encoder for actor and critic, trained by the critic and
        homomorphism losses, the actor reading detached features (default); ``False``: the actor has its
        own encoder trained by the actor loss (SB3's meaning)
    :param abstract_state_dim: Dimension of s_bar = f(s) (paper: 50)
    :param abstract_action_dim: Dimension of a_bar = g(s, a); default the action dimension. The stochastic
        HPG theorem needs no bijectivity, so a smaller one ("action collapse") is allowed.
    :param homomorphism_net_arch: Hidden layers of f, g, tau_bar and R_bar (default ``[256]``: one hidden layer of
        256, as the paper's text; the authors' code uses two. One layer keeps the lifting pass of HomomorphicSAC,
        g on batch x K = 25,600 samples, ~20x cheaper)
    :param abstract_critic_net_arch: Hidden layers of Q_bar (default: the critic's)
    :param abstract_actor_net_arch: Hidden layers of pi_bar (default: the actor's)
    :param true_homomorphism: A known ground-truth homomorphism instead of learned f and g:
        ``dict(state_indices=[...], action_indices=[...])`` (coordinate projections; the paper's "DHPG + true
        (f, g)", e.g. ``dict(state_indices=[0, 2], action_indices=[0])`` for ``MountainCar3D-v0``)
    :param single_critic: The actual critic also serves as the abstract critic (needs equal dimensions)
    :param abstract_policy: ``"pushforward"``: no pi_bar network, the abstract policy is pi_up pushed through g;
        ``"separate"``: a pi_bar network (with target) coupled to pi_up by the lifting loss (set by the algorithm)
    """

    abstract_actor: Actor | None
    abstract_actor_target: Actor | None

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
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        abstract_state_dim: int = 50,
        abstract_action_dim: int | None = None,
        homomorphism_net_arch: list[int] | None = None,
        abstract_critic_net_arch: list[int] | None = None,
        abstract_actor_net_arch: list[int] | None = None,
        single_critic: bool = False,
        true_homomorphism: dict[str, list[int]] | None = None,
        abstract_policy: str = "separate",
    ):
        check_observation_space(observation_space, "HomomorphicSAC")
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"HomomorphicSAC needs a continuous (Box) action space, got {action_space}")
        if use_sde:
            raise ValueError(
                "HomomorphicSAC does not support gSDE (use_sde=True): the lifting loss samples the actor's Gaussian"
            )
        self.action_space = action_space
        self._init_homomorphic_kwargs(
            abstract_state_dim,
            abstract_action_dim,
            homomorphism_net_arch,
            abstract_critic_net_arch,
            single_critic,
            true_homomorphism,
        )
        self.abstract_actor_net_arch = None if abstract_actor_net_arch is None else list(abstract_actor_net_arch)
        if abstract_policy not in ("separate", "pushforward"):
            raise ValueError(f"abstract_policy must be 'separate' or 'pushforward', got {abstract_policy!r}")
        self.abstract_policy = abstract_policy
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
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=DrQv2Encoder.policy_features_extractor_kwargs(
                features_extractor_class, features_extractor_kwargs, normalize_images
            ),
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=default_optimizer_kwargs(optimizer_class, optimizer_kwargs),
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )

    def _build(self, lr_schedule: Schedule) -> None:
        self._build_sac_actor_critic(lr_schedule)
        self._build_abstract_mdp(
            lr_schedule,
            features_dim=self.critic.features_extractor.features_dim,
            critic_net_arch=self.critic_kwargs["net_arch"],
            n_critics=self.critic_kwargs["n_critics"],
        )
        self.critic_target.set_training_mode(False)
        self.abstract_actor = self.abstract_actor_target = None
        if self.abstract_policy == "pushforward":
            return
        abstract_state_space = spaces.Box(-np.inf, np.inf, (self.abstract_state_dim,), np.float32)
        abstract_action_space = spaces.Box(-1.0, 1.0, (self.abstract_action_dim,), np.float32)
        abstract_actor_kwargs = dict(
            self.actor_kwargs,
            observation_space=abstract_state_space,
            action_space=abstract_action_space,
            net_arch=self.actor_kwargs["net_arch"]
            if self.abstract_actor_net_arch is None
            else self.abstract_actor_net_arch,
            features_extractor=FlattenExtractor(abstract_state_space),
            features_dim=self.abstract_state_dim,
            normalize_images=False,
        )
        self.abstract_actor = Actor(**abstract_actor_kwargs).to(self.device)
        self.abstract_actor_target = copy.deepcopy(self.abstract_actor)
        self.abstract_actor.optimizer = self._make_optimizer(list(self.abstract_actor.parameters()), lr_schedule)

        self.abstract_actor_target.set_training_mode(False)

    def target_network_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        if self.abstract_actor is None:
            return super().target_network_pairs()
        return [*super().target_network_pairs(), (self.abstract_actor, self.abstract_actor_target)]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._homomorphic_constructor_parameters())
        data.update(
            share_features_extractor=self.share_features_extractor,
            abstract_actor_net_arch=self.abstract_actor_net_arch,
            abstract_policy=self.abstract_policy,
        )
        return data

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        self.homomorphism.train(mode)
        self.abstract_critic.train(mode)
        if self.abstract_actor is not None:
            self.abstract_actor.set_training_mode(mode)


MlpPolicy = HomomorphicSACPolicy


class CnnPolicy(HomomorphicSACPolicy):
    """
    HomomorphicSAC policy for pixel observations: ``DrQv2Encoder`` (50 features) shared by actor and critic,
    trained by the critic and homomorphism losses. Same parameters as :class:`HomomorphicSACPolicy`, with
    ``features_extractor_class=DrQv2Encoder`` as the default.
    """

    def __init__(
        self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = DrQv2Encoder, **kwargs: Any
    ) -> None:
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)
