"""Policies of HomomorphicSAC (stochastic DHPG with policy lifting): DrQ's policy plus the abstract MDP."""

import copy
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import Actor
from torch import nn

from sb3_hpg.common.policies import HomomorphicPolicyMixin
from sb3_hpg.common.torch_layers import DrQv2Encoder
from sb3_hpg.drq.policies import (
    DrQActor,
    DrQPolicy,
    actor_distribution_from_features,
    orthogonal_actor_init,
    sample_squashed,
)

__all__ = ["CnnPolicy", "HomomorphicSACPolicy", "MlpPolicy", "actor_distribution_from_features", "sample_squashed"]


class HomomorphicSACPolicy(HomomorphicPolicyMixin, DrQPolicy):
    """
    Policy of HomomorphicSAC: DrQ's policy (SB3's SAC actor pi_up_theta(a | s), the acting, lifted policy, and twin
    critic Q_psi with target, on one critic-trained encoder) plus the MDP homomorphism h = (f, g) with abstract
    transition and reward models, the stochastic abstract actor pi_bar_theta_bar(a_bar | s_bar) (tanh-Gaussian,
    with a Polyak target; ``abstract_policy="separate"``) and the twin abstract critic Q_bar (with target).

    :param observation_space: Observation space
    :param action_space: Action space (Box)
    :param lr_schedule: Learning rate schedule, used by every network optimiser
    :param abstract_state_dim: Dimension of s_bar = f(s) (paper: 50)
    :param abstract_action_dim: Dimension of a_bar = g(s, a); default the action dimension. The stochastic
        HPG theorem needs no bijectivity, so a smaller one ("action collapse") is allowed.
    :param homomorphism_net_arch: Hidden layers of f, g, tau_bar and R_bar (default ``[256]``: one hidden layer of
        256, as the paper's text; the authors' code uses two. One layer keeps the lifting pass, g on batch x K =
        25,600 samples, ~20x cheaper)
    :param abstract_critic_net_arch: Hidden layers of Q_bar (default: the critic's)
    :param abstract_actor_net_arch: Hidden layers of pi_bar (default: the actor's)
    :param true_homomorphism: A known ground-truth homomorphism instead of learned f and g:
        ``dict(state_indices=[...], action_indices=[...])`` (coordinate projections; the paper's "DHPG + true
        (f, g)", e.g. ``dict(state_indices=[0, 2], action_indices=[0])`` for ``MountainCar3D-v0``)
    :param single_critic: The actual critic also serves as the abstract critic (needs equal dimensions)
    :param abstract_policy: ``"pushforward"``: no pi_bar network, the abstract policy is pi_up pushed through g;
        ``"separate"``: a pi_bar network (with target) coupled to pi_up by the lifting loss (set by the algorithm)
    :param abstract_side: ``False``: no abstract network is built (the algorithm's exact ablation; set by it)
    :param transition_sigma: the SD form of tau_bar: ``"log_tanh"`` (default) or ``"sigmoid"`` (the authors')
    :param weight_init: ``"default"`` or ``"orthogonal"`` (the authors': every Linear layer of the actors, critics and
        abstract networks orthogonal with zero biases)
    :param kwargs: the arguments of :class:`~sb3_hpg.drq.policies.DrQPolicy` (``net_arch``, ``activation_fn``,
        ``features_extractor_class``, ``share_features_extractor``, ``log_std_squash`` and ``log_std_bounds`` (of both
        actors), ``joint_orthogonal_head`` (of both actors), ``target_actor``, ...)
    """

    algorithm_name = "HomomorphicSAC"
    abstract_actor: Actor | None
    abstract_actor_target: Actor | None

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        *args: Any,
        abstract_state_dim: int = 50,
        abstract_action_dim: int | None = None,
        homomorphism_net_arch: list[int] | None = None,
        abstract_critic_net_arch: list[int] | None = None,
        abstract_actor_net_arch: list[int] | None = None,
        single_critic: bool = False,
        true_homomorphism: dict[str, list[int]] | None = None,
        abstract_policy: str = "separate",
        abstract_side: bool = True,
        transition_sigma: str = "log_tanh",
        weight_init: str = "default",
        **kwargs: Any,
    ) -> None:
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"HomomorphicSAC needs a continuous (Box) action space, got {action_space}")
        if kwargs.get("use_sde"):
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
            abstract_side,
            transition_sigma=transition_sigma,
            weight_init=weight_init,
        )
        self.abstract_actor_net_arch = None if abstract_actor_net_arch is None else list(abstract_actor_net_arch)
        if abstract_policy not in ("separate", "pushforward"):
            raise ValueError(f"abstract_policy must be 'separate' or 'pushforward', got {abstract_policy!r}")
        self.abstract_policy = abstract_policy
        super().__init__(observation_space, action_space, lr_schedule, *args, weight_init=weight_init, **kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        self.abstract_actor = self.abstract_actor_target = None
        if not self._build_abstract_side(lr_schedule) or self.abstract_policy == "pushforward":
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
        self.abstract_actor = DrQActor(**abstract_actor_kwargs, **self.actor_squash_kwargs()).to(self.device)
        if self.weight_init == "orthogonal":
            orthogonal_actor_init(self.abstract_actor, self.joint_orthogonal_head)
        self.abstract_actor_target = copy.deepcopy(self.abstract_actor)
        self.abstract_actor.optimizer = self._make_optimizer(list(self.abstract_actor.parameters()), lr_schedule)
        self.abstract_actor_target.set_training_mode(False)

    def target_network_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        if self.abstract_actor is None:
            return super().target_network_pairs()
        return [*super().target_network_pairs(), (self.abstract_actor, self.abstract_actor_target)]

    def _abstract_modules(self) -> list[nn.Module]:
        modules = super()._abstract_modules()
        return modules if self.abstract_actor is None else [*modules, self.abstract_actor]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._homomorphic_constructor_parameters())
        data.update(abstract_actor_net_arch=self.abstract_actor_net_arch, abstract_policy=self.abstract_policy)
        return data


MlpPolicy = HomomorphicSACPolicy


class CnnPolicy(HomomorphicSACPolicy):
    """
    HomomorphicSAC policy for pixel observations: ``DrQv2Encoder`` (50 features) shared by actor and critic,
    trained by the critic and homomorphism losses. Same parameters as :class:`HomomorphicSACPolicy`, with
    ``features_extractor_class=DrQv2Encoder`` as the default.
    """

    default_features_extractor_class = DrQv2Encoder
