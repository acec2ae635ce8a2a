"""Policies of HomomorphicTD3 (deterministic DHPG)."""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_hpg.common.policies import HomomorphicPolicyMixin, check_observation_space, default_optimizer_kwargs
from sb3_hpg.common.torch_layers import DrQv2Encoder


class HomomorphicTD3Policy(HomomorphicPolicyMixin, TD3Policy):
    """
    Policy of HomomorphicTD3: SB3's TD3 actor pi_theta and twin critic Q_psi (with targets), plus the MDP
    homomorphism h = (f, g) with its abstract transition and reward models, and the twin abstract
    critic Q_bar (with target). The deterministic abstract policy is not a separate network: it is
    pi_bar(f(s)) = g(s, pi(s)) (paper section 6).

    :param observation_space: Observation space
    :param action_space: Action space (Box)
    :param lr_schedule: Learning rate schedule, used by every optimiser
    :param net_arch: Hidden layers of actor and critic (default ``[256, 256]``; a dict with ``pi``/``qf`` keys
        gives them different ones)
    :param activation_fn: Activation function
    :param features_extractor_class: Encoder E (``FlattenExtractor`` for states, ``DrQv2Encoder`` for pixels)
    :param features_extractor_kwargs: Keyword arguments of the encoder
    :param normalize_images: Whether to divide images by 255
    :param optimizer_class: Optimiser class (Adam)
    :param optimizer_kwargs: Extra optimiser keyword arguments
    :param n_critics: Number of Q networks of the actual and the abstract critic
    :param share_features_extractor: One online encoder for actor and critic, trained by the critic and
        homomorphism losses, the actor reading detached features (default). ``False``: the actor has its own
        encoder trained by the actor loss (SB3's meaning).
    :param abstract_state_dim: Dimension of s_bar = f(s) (paper: 50)
    :param abstract_action_dim: Dimension of a_bar = g(s, a); default the action dimension, as the
        deterministic HPG theorem needs g locally bijective (paper theorem 4)
    :param homomorphism_net_arch: Hidden layers of f, g, tau_bar and R_bar (default ``[256]``: one hidden layer of
        256, as the paper's text; the authors' code uses two. One layer keeps the lifting pass of HomomorphicSAC,
        g on batch x K = 25,600 samples, ~20x cheaper)
    :param abstract_critic_net_arch: Hidden layers of Q_bar (default: the critic's)
    :param true_homomorphism: A known ground-truth homomorphism instead of learned f and g:
        ``dict(state_indices=[...], action_indices=[...])`` (coordinate projections; the paper's "DHPG + true
        (f, g)", e.g. ``dict(state_indices=[0, 2], action_indices=[0])`` for ``MountainCar3D-v0``)
    :param single_critic: The actual critic also serves as the abstract critic (paper appendix F.3);
        needs ``abstract_state_dim`` = features dim and ``abstract_action_dim`` = action dim
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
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
        single_critic: bool = False,
        true_homomorphism: dict[str, list[int]] | None = None,
    ):
        check_observation_space(observation_space, "HomomorphicTD3")
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"HomomorphicTD3 needs a continuous (Box) action space, got {action_space}")
        self.action_space = action_space
        self._init_homomorphic_kwargs(
            abstract_state_dim,
            abstract_action_dim,
            homomorphism_net_arch,
            abstract_critic_net_arch,
            single_critic,
            true_homomorphism,
        )
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[256, 256] if net_arch is None else net_arch,
            activation_fn=activation_fn,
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
        # The critic computes its features with gradient (it trains the encoder): never SB3's shared mode.
        self.critic_kwargs["share_features_extractor"] = False
        if self.share_features_extractor:
            encoder, target_encoder = self.make_features_extractor(), self.make_features_extractor()
            self.actor = self.make_actor(features_extractor=encoder)
            self.critic = self.make_critic(features_extractor=encoder)
            self.actor_target = self.make_actor(features_extractor=target_encoder)
            self.critic_target = self.make_critic(features_extractor=target_encoder)
        else:
            self.actor, self.actor_target = self.make_actor(), self.make_actor()
            self.critic, self.critic_target = self.make_critic(), self.make_critic()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())

        self.actor.optimizer = self._make_optimizer(self.actor_parameters(), lr_schedule)
        # The critic optimiser steps the critic's encoder: trained by the critic and homomorphism losses.
        self.critic.optimizer = self._make_optimizer(list(self.critic.parameters()), lr_schedule)

        self._build_abstract_mdp(
            lr_schedule,
            features_dim=self.critic.features_extractor.features_dim,
            critic_net_arch=self.critic_kwargs["net_arch"],
            n_critics=self.critic_kwargs["n_critics"],
        )
        self.actor_target.set_training_mode(False)
        self.critic_target.set_training_mode(False)

    def target_network_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        return [*super().target_network_pairs(), (self.actor, self.actor_target)]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._homomorphic_constructor_parameters())
        return data

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        self.homomorphism.train(mode)
        self.abstract_critic.train(mode)


MlpPolicy = HomomorphicTD3Policy


class CnnPolicy(HomomorphicTD3Policy):
    """
    HomomorphicTD3 policy for pixel observations: ``DrQv2Encoder`` (50 features) shared by actor and critic,
    trained by the critic and homomorphism losses. Same parameters as :class:`HomomorphicTD3Policy`, with
    ``features_extractor_class=DrQv2Encoder`` as the default.
    """

    def __init__(
        self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = DrQv2Encoder, **kwargs: Any
    ) -> None:
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)
