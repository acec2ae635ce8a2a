"""Policies of DrQ-v2: a critic-trained pixel encoder, actor and critic each with their own trunk."""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.td3.policies import Actor, TD3Policy
from torch import nn

from sb3_hpg.common.policies import EncodedPolicyMixin, check_observation_space, default_optimizer_kwargs
from sb3_hpg.common.torch_layers import DrQv2Encoder, orthogonal_init


def make_trunk(input_dim: int, trunk_dim: int) -> nn.Sequential:
    """DrQ-v2's trunk: Linear -> LayerNorm -> tanh."""
    return nn.Sequential(nn.Linear(input_dim, trunk_dim), nn.LayerNorm(trunk_dim), nn.Tanh())


class DrQV2Actor(Actor):
    """
    SB3's deterministic TD3 actor with an optional trunk between the encoder and the MLP (DrQ-v2's actor:
    ``tanh(mu(trunk(E(o))))``).

    :param trunk_dim: output dimension of the trunk (Linear -> LayerNorm -> tanh); ``None``: no trunk
    :param kwargs: the arguments of SB3's TD3 ``Actor``
    """

    def __init__(self, *args: Any, trunk_dim: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.trunk_dim = trunk_dim
        self.trunk: nn.Module = nn.Identity()
        if trunk_dim is not None:
            self.trunk = make_trunk(self.features_dim, trunk_dim)
            action_dim = get_action_dim(self.action_space)
            self.mu = nn.Sequential(
                *create_mlp(trunk_dim, action_dim, self.net_arch, self.activation_fn, squash_output=True)
            )

    def forward(self, obs: th.Tensor) -> th.Tensor:
        features = self.extract_features(obs, self.features_extractor)
        return self.mu(self.trunk(features))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "trunk_dim": self.trunk_dim}


class DrQV2Critic(ContinuousCritic):
    """
    SB3's twin critic with an optional trunk shared by its Q networks (DrQ-v2's critic:
    ``Q_j(trunk(E(o)), a)``).

    :param trunk_dim: output dimension of the trunk; ``None``: no trunk (the Q networks read the encoder's features)
    :param kwargs: the arguments of SB3's ``ContinuousCritic``
    """

    def __init__(self, *args: Any, features_dim: int, trunk_dim: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, features_dim=features_dim if trunk_dim is None else trunk_dim, **kwargs)
        self.trunk: nn.Module | None = None if trunk_dim is None else make_trunk(features_dim, trunk_dim)

    def _q_input(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        with th.set_grad_enabled(not self.share_features_extractor):
            features = self.extract_features(obs, self.features_extractor)
        if self.trunk is not None:
            features = self.trunk(features)
        return th.cat([features, actions], dim=1)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        q_input = self._q_input(obs, actions)
        return tuple(q_net(q_input) for q_net in self.q_networks)

    def q1_forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.q_networks[0](self._q_input(obs, actions))


class DrQV2Policy(EncodedPolicyMixin, TD3Policy):
    """
    Policy of DrQ-v2 (Yarats et al., 2021): one encoder E shared by actor and critic and trained by the critic alone
    (the actor reads its features detached), a deterministic actor mu and a twin critic with a Polyak target, and
    SB3 TD3's Polyak target actor ``actor_target`` (on the target encoder), which gives the target action only with
    the algorithm's ``target_actor=True``: DrQ-v2 bootstraps from the online actor. With pixels (``DrQv2Encoder``) and
    ``separate_trunks=True`` (the default there) the layout is DrQ-v2's: E is the convolutions alone and the actor
    and the critic each have a trunk (Linear -> LayerNorm -> tanh to ``features_extractor_kwargs["features_dim"]``,
    50), the actor's trained by the actor loss; ``separate_trunks=False`` is the DHPG paper's layout, the trunk inside
    E and shared (what the homomorphism reads). Linear layers start orthogonal with zero biases (DrQ-v2's
    ``weight_init``).

    :param observation_space: Observation space (a flat Box for states, a uint8 channel-first image for pixels)
    :param action_space: Action space (Box)
    :param lr_schedule: Learning rate schedule, used by every optimiser
    :param net_arch: Hidden layers of actor and critic (default ``[1024, 1024]``, DrQ-v2's; the DHPG paper's table:
        ``[256, 256]``)
    :param activation_fn: Activation function
    :param features_extractor_class: Encoder E (default ``FlattenExtractor``; ``DrQv2Encoder`` in ``CnnPolicy``)
    :param features_extractor_kwargs: Keyword arguments of the encoder
    :param normalize_images: Whether to divide images by 255
    :param optimizer_class: Optimiser class (Adam)
    :param optimizer_kwargs: Extra optimiser keyword arguments
    :param n_critics: Number of Q networks
    :param share_features_extractor: One encoder for actor and critic, trained by the critic (default); ``False``:
        the actor has its own encoder, trained by the actor loss (SB3's meaning)
    :param separate_trunks: the actor and the critic each have their own trunk after a ``DrQv2Encoder`` without one
        (DrQ-v2); default: ``True`` for a ``DrQv2Encoder``, else ``False`` (no trunk for state vectors)
    """

    #: the encoder when ``features_extractor_class`` is not given
    default_features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor
    #: the algorithm's name in messages
    algorithm_name: str = "DrQV2"
    #: the default hidden layers of actor and critic
    default_net_arch: tuple[int, ...] = (1024, 1024)
    actor: DrQV2Actor
    critic: DrQV2Critic
    critic_target: DrQV2Critic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = True,
        separate_trunks: bool | None = None,
    ) -> None:
        check_observation_space(observation_space, self.algorithm_name)
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"{self.algorithm_name} needs a continuous (Box) action space, got {action_space}")
        encoder_class = features_extractor_class or self.default_features_extractor_class
        drqv2_encoder = issubclass(encoder_class, DrQv2Encoder)
        if separate_trunks is None:
            separate_trunks = drqv2_encoder
        if separate_trunks and not drqv2_encoder:
            raise ValueError(
                f"separate_trunks=True puts DrQ-v2's trunks after a DrQv2Encoder without its own; got the encoder "
                f"{encoder_class.__name__} (set separate_trunks=False)"
            )
        self.separate_trunks = bool(separate_trunks)
        self.user_features_extractor_kwargs = features_extractor_kwargs
        encoder_kwargs = DrQv2Encoder.policy_features_extractor_kwargs(
            encoder_class, features_extractor_kwargs, normalize_images
        )
        self.trunk_dim: int | None = None
        if self.separate_trunks:
            encoder_kwargs = dict(encoder_kwargs or {})
            self.trunk_dim = int(encoder_kwargs.get("features_dim", 50))
            encoder_kwargs["features_dim"] = None
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=list(self.default_net_arch) if net_arch is None else net_arch,
            activation_fn=activation_fn,
            features_extractor_class=encoder_class,
            features_extractor_kwargs=encoder_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=default_optimizer_kwargs(optimizer_class, optimizer_kwargs),
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> DrQV2Actor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return DrQV2Actor(**actor_kwargs, trunk_dim=self.trunk_dim).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> DrQV2Critic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return DrQV2Critic(**critic_kwargs, trunk_dim=self.trunk_dim).to(self.device)

    def _build(self, lr_schedule: Schedule) -> None:
        # The critic computes its features with gradient (it trains the encoder): never SB3's shared mode.
        self.critic_kwargs["share_features_extractor"] = False
        if self.share_features_extractor:
            encoder, target_encoder = self.make_features_extractor(), self.make_features_extractor()
            self.actor = self.make_actor(features_extractor=encoder)
            self.critic = self.make_critic(features_extractor=encoder)
            self.critic_target = self.make_critic(features_extractor=target_encoder)
            with th.random.fork_rng(devices=[]):  # its initial weights are overwritten: leave the draws as they were
                actor_target = self.make_actor(features_extractor=target_encoder)
        else:
            self.actor, self.critic, self.critic_target = self.make_actor(), self.make_critic(), self.make_critic()
            with th.random.fork_rng(devices=[]):
                actor_target = self.make_actor()
        for module in [self.actor.trunk, self.actor.mu, self.critic.trunk, *self.critic.q_networks]:
            if module is not None:
                module.apply(orthogonal_init)  # DrQ-v2's weight_init (the encoder initialises itself)
        self.critic_target.load_state_dict(self.critic.state_dict())
        # SB3 TD3's target actor (its public surface): a copy of the actor, Polyak-averaged with the targets
        actor_target.load_state_dict(self.actor.state_dict())
        self.actor_target = actor_target
        self.actor.optimizer = self._make_optimizer(self.actor_parameters(), lr_schedule)
        # The critic optimiser steps the critic's encoder: trained by the critic loss (and a subclass's losses).
        self.critic.optimizer = self._make_optimizer(list(self.critic.parameters()), lr_schedule)
        self.critic_target.set_training_mode(False)
        self.actor_target.set_training_mode(False)

    def actor_mean(self, actor_features: th.Tensor) -> th.Tensor:
        """mu(s), the deterministic action, from the actor's input features (fp32, under bf16 autocast too)."""
        return self.actor.mu(self.actor.trunk(actor_features)).float()

    def actor_target_mean(self, actor_target_features: th.Tensor) -> th.Tensor:
        """mu_targ(s), the target actor's action, from its input features (fp32, under bf16 autocast too)."""
        return self.actor_target.mu(self.actor_target.trunk(actor_target_features)).float()

    def target_network_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        return [*super().target_network_pairs(), (self.actor, self.actor_target)]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            features_extractor_kwargs=self.user_features_extractor_kwargs,
            separate_trunks=self.separate_trunks,
            share_features_extractor=self.share_features_extractor,
        )
        return data


MlpPolicy = DrQV2Policy


class CnnPolicy(DrQV2Policy):
    """DrQ-v2 policy for pixel observations: :class:`DrQV2Policy` with ``DrQv2Encoder`` and separate trunks (50)."""

    default_features_extractor_class = DrQv2Encoder
