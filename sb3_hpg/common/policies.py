"""Policy machinery shared by the DHPG policies (TD3 and SAC flavours)."""

import copy
from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_hpg.common.homomorphism import WEIGHT_INITS, MDPHomomorphism
from sb3_hpg.common.latent_models import SIGMA_FORMS
from sb3_hpg.common.torch_layers import AbstractCritic, orthogonal_init


def unique_parameters(*modules: nn.Module) -> list[nn.Parameter]:
    """Parameters of several modules, each shared parameter listed once, in a deterministic order."""
    return list(dict.fromkeys(param for module in modules for param in module.parameters()))


def default_optimizer_kwargs(
    optimizer_class: type[th.optim.Optimizer], optimizer_kwargs: dict[str, Any] | None
) -> dict[str, Any]:
    """
    The optimiser keyword arguments of every network of the policy: Adam and AdamW run their fused kernel
    (``fused=True``: one kernel per parameter group instead of ~10 operators per tensor; the same update) unless
    the caller chose ``fused`` or ``foreach``. A new dict; the caller's is not modified.
    """
    kwargs = dict(optimizer_kwargs or {})
    if optimizer_class in (th.optim.Adam, th.optim.AdamW) and not {"fused", "foreach"} & kwargs.keys():
        kwargs["fused"] = True
    return kwargs


def check_observation_space(observation_space: spaces.Space, algorithm: str) -> None:
    """Reject observation spaces the DHPG policies do not support, naming the problem."""
    if isinstance(observation_space, spaces.Dict):
        raise ValueError(
            f"{algorithm} does not support Dict observation spaces ({observation_space}): use a single image "
            "('CnnPolicy') or a flat state vector ('MlpPolicy'), e.g. with gymnasium's FlattenObservation wrapper."
        )
    if not isinstance(observation_space, spaces.Box):
        raise ValueError(f"{algorithm} needs a Box observation space, got {observation_space}")


class EncodedPolicyMixin:
    """
    What every policy of this package adds to its SB3 base policy so that the algorithm runs each encoder once
    per batch: the feature helpers, the Q heads on extracted features, the actor's parameters without a shared
    encoder, and the target-network bookkeeping (each parameter Polyak-averaged once).

    Encoder layout (``share_features_extractor=True``, the default): one online encoder E shared by actor
    and critic and trained by the critic (and the algorithm's representation losses); the actor reads its
    features detached (DrQ-v2 / SAC-AE convention); a Polyak-averaged target encoder serves both target
    networks. ``share_features_extractor=False`` keeps SB3's meaning: the actor has its own encoder, trained by
    the actor loss.
    """

    # Provided by the SB3 base policy
    actor: Any
    critic: Any
    critic_target: Any
    observation_space: spaces.Space
    action_space: spaces.Box
    optimizer_class: type[th.optim.Optimizer]
    optimizer_kwargs: dict[str, Any]
    share_features_extractor: bool
    device: th.device

    def _make_optimizer(self, parameters: list[nn.Parameter], lr_schedule: Schedule) -> th.optim.Optimizer:
        return self.optimizer_class(parameters, lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _build_sac_actor_critic(self, lr_schedule: Schedule) -> None:
        """
        SAC's actor, critic and critic target with this package's encoder layout (see the class docstring), and the
        actor and critic optimisers (the critic's steps the online encoder). For SB3 ``SACPolicy`` subclasses.
        """
        make_actor, make_critic = self.make_actor, self.make_critic  # type: ignore[attr-defined]
        # The critic computes its features with gradient (it trains the encoder): never SB3's shared mode.
        self.critic_kwargs["share_features_extractor"] = False  # type: ignore[attr-defined]
        if self.share_features_extractor:
            encoder = self.make_features_extractor()  # type: ignore[attr-defined]
            self.actor = make_actor(features_extractor=encoder)
            self.critic = make_critic(features_extractor=encoder)
        else:
            self.actor, self.critic = make_actor(), make_critic()
        self.critic_target = make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.set_training_mode(False)
        self.actor.optimizer = self._make_optimizer(self.actor_parameters(), lr_schedule)
        # The critic optimiser steps the critic's encoder: trained by the critic and the algorithm's encoder losses.
        self.critic.optimizer = self._make_optimizer(list(self.critic.parameters()), lr_schedule)

    # ------------------------------------------------------------------ features

    def critic_features(self, observations: th.Tensor) -> th.Tensor:
        """s = E(o) through the critic's (online) encoder, with gradient (fp32, under bf16 autocast too)."""
        return self.critic.extract_features(observations, self.critic.features_extractor).float()

    def critic_target_features(self, observations: th.Tensor) -> th.Tensor:
        """s = E_targ(o) through the target encoder (call under ``th.no_grad()``)."""
        return self.critic_target.extract_features(observations, self.critic_target.features_extractor).float()

    def actor_features(self, observations: th.Tensor, critic_features: th.Tensor) -> th.Tensor:
        """The actor's input: the critic's features detached (shared encoder) or its own encoder's output."""
        if self.share_features_extractor:
            return critic_features.detach()
        return self.actor.extract_features(observations, self.actor.features_extractor).float()

    def actor_target_features(self, observations: th.Tensor, critic_target_features: th.Tensor) -> th.Tensor:
        """The target actor's input (shared target encoder, or the target actor's own encoder)."""
        if self.share_features_extractor:
            return critic_target_features
        return self.actor_target.extract_features(observations, self.actor_target.features_extractor).float()  # type: ignore[attr-defined]

    @staticmethod
    def q_values(critic: nn.Module, features: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        """All Q heads of an SB3 ``ContinuousCritic`` on already extracted features (through the critic's own
        ``trunk`` first if it has one: DrQ-v2's layout)."""
        trunk = getattr(critic, "trunk", None)
        if trunk is not None:
            features = trunk(features)
        q_input = th.cat([features, actions.to(features.dtype)], dim=1)
        return tuple(q_net(q_input).float() for q_net in critic.q_networks)  # fp32 under bf16 autocast too

    # ------------------------------------------------------------------ bookkeeping

    def actor_parameters(self) -> list[nn.Parameter]:
        """What the actor optimiser steps: the actor without the shared (critic-trained) encoder."""
        if self.share_features_extractor:
            shared = set(self.actor.features_extractor.parameters())
            return [param for param in self.actor.parameters() if param not in shared]
        return list(self.actor.parameters())

    def target_network_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        """(online, target) module pairs that Polyak averaging keeps in step; subclasses extend it."""
        return [(self.critic, self.critic_target)]

    def target_update_parameters(self) -> tuple[list[nn.Parameter], list[nn.Parameter]]:
        """
        Online and target parameters for ``polyak_update``, each parameter once: a shared encoder (or the
        Q networks shared by ``single_critic=True``) is averaged once per update, not once per owner
        (SB3's shared TD3 encoder is averaged twice, i.e. with 2 * tau).
        """
        pairs = self.target_network_pairs()
        online = unique_parameters(*(online for online, _ in pairs))
        target = unique_parameters(*(target for _, target in pairs))
        if len(online) != len(target) or any(o.shape != t.shape for o, t in zip(online, target, strict=True)):
            raise RuntimeError("The online and target networks do not have the same structure")
        return online, target


class HomomorphicPolicyMixin(EncodedPolicyMixin):
    """
    The parts every DHPG policy adds: the MDP homomorphism (f, g, tau_bar, R_bar) with its optimiser and the
    abstract critic Q_bar with its target (encoder layout: ``EncodedPolicyMixin``).
    """

    homomorphism: MDPHomomorphism
    abstract_critic: AbstractCritic
    abstract_critic_target: AbstractCritic

    def _init_homomorphic_kwargs(
        self,
        abstract_state_dim: int,
        abstract_action_dim: int | None,
        homomorphism_net_arch: list[int] | None,
        abstract_critic_net_arch: list[int] | None,
        single_critic: bool,
        true_homomorphism: dict[str, list[int]] | None = None,
        abstract_side: bool = True,
        transition_sigma: str = "log_tanh",
        weight_init: str = "default",
    ) -> None:
        if transition_sigma not in SIGMA_FORMS:
            raise ValueError(f"transition_sigma must be one of {SIGMA_FORMS}, got {transition_sigma!r}")
        if weight_init not in WEIGHT_INITS:
            raise ValueError(f"weight_init must be one of {WEIGHT_INITS}, got {weight_init!r}")
        self.transition_sigma = transition_sigma
        self.weight_init = weight_init
        self.abstract_side = bool(abstract_side)
        action_dim = get_action_dim(self.action_space)
        self.true_homomorphism = (
            None if true_homomorphism is None else {k: list(v) for k, v in true_homomorphism.items()}
        )
        if self.true_homomorphism is not None:
            # the ground-truth projections fix the abstract dimensions
            abstract_state_dim = len(self.true_homomorphism.get("state_indices", []))
            abstract_action_dim = len(self.true_homomorphism.get("action_indices", []))
        self.abstract_state_dim = int(abstract_state_dim)
        self.abstract_action_dim = action_dim if abstract_action_dim is None else int(abstract_action_dim)
        if self.abstract_state_dim < 1 or self.abstract_action_dim < 1:
            raise ValueError(
                f"abstract_state_dim and abstract_action_dim must be >= 1, got {abstract_state_dim}, {abstract_action_dim}"
            )
        self.homomorphism_net_arch = [256] if homomorphism_net_arch is None else list(homomorphism_net_arch)
        self.abstract_critic_net_arch = None if abstract_critic_net_arch is None else list(abstract_critic_net_arch)
        self.single_critic = bool(single_critic)

    def _homomorphic_constructor_parameters(self) -> dict[str, Any]:
        return dict(
            abstract_state_dim=self.abstract_state_dim,
            abstract_action_dim=self.abstract_action_dim,
            homomorphism_net_arch=self.homomorphism_net_arch,
            abstract_critic_net_arch=self.abstract_critic_net_arch,
            single_critic=self.single_critic,
            true_homomorphism=self.true_homomorphism,
            abstract_side=self.abstract_side,
            transition_sigma=self.transition_sigma,
            weight_init=self.weight_init,
        )

    def _build_abstract_side(self, lr_schedule: Schedule) -> bool:
        """
        Build the abstract MDP's networks (after the actual actor and critic exist), or, with
        ``abstract_side=False``, set them to ``None``; returns ``abstract_side``.
        """
        if not self.abstract_side:
            self.homomorphism = self.abstract_critic = self.abstract_critic_target = None  # type: ignore[assignment]
            return False
        self._build_abstract_mdp(
            lr_schedule,
            features_dim=self.critic.features_extractor.features_dim,
            critic_net_arch=self.critic_kwargs["net_arch"],  # type: ignore[attr-defined]
            n_critics=self.critic_kwargs["n_critics"],  # type: ignore[attr-defined]
        )
        return True

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)  # type: ignore[misc]
        for module in self._abstract_modules():
            module.train(mode)

    def _abstract_modules(self) -> list[nn.Module]:
        """The online networks of the abstract side (none with ``abstract_side=False``)."""
        if not self.abstract_side:
            return []
        return [self.homomorphism, self.abstract_critic]

    def _build_abstract_mdp(
        self, lr_schedule: Schedule, features_dim: int, critic_net_arch: list[int], n_critics: int
    ) -> None:
        """Create the homomorphism, the abstract critic and its target (after the actual critic exists)."""
        action_dim = get_action_dim(self.action_space)
        activation_fn = self.activation_fn  # type: ignore[attr-defined]
        self.homomorphism = MDPHomomorphism(
            state_dim=features_dim,
            action_dim=action_dim,
            abstract_state_dim=self.abstract_state_dim,
            abstract_action_dim=self.abstract_action_dim,
            net_arch=self.homomorphism_net_arch,
            activation_fn=activation_fn,
            true_homomorphism=self.true_homomorphism,
            transition_sigma=self.transition_sigma,
            weight_init=self.weight_init,
        ).to(self.device)
        self.homomorphism.optimizer = self._make_optimizer(list(self.homomorphism.parameters()), lr_schedule)

        if self.single_critic:
            if (features_dim, action_dim) != (self.abstract_state_dim, self.abstract_action_dim):
                raise ValueError(
                    "single_critic=True makes the actual critic Q(s, a) also serve as the abstract critic "
                    "Q_bar(s_bar, a_bar), so the abstract dimensions must equal the actual ones: "
                    f"abstract_state_dim={self.abstract_state_dim} vs state (features) dim {features_dim}, "
                    f"abstract_action_dim={self.abstract_action_dim} vs action dim {action_dim}."
                )
            # Same Q networks as the actual critic (and its target): trained by the summed critic losses.
            self.abstract_critic = AbstractCritic(
                self.abstract_state_dim, self.abstract_action_dim, [], q_networks=list(self.critic.q_networks)
            )
            self.abstract_critic_target = AbstractCritic(
                self.abstract_state_dim, self.abstract_action_dim, [], q_networks=list(self.critic_target.q_networks)
            )
            self.abstract_critic.optimizer = None  # type: ignore[assignment]
        else:
            net_arch = critic_net_arch if self.abstract_critic_net_arch is None else self.abstract_critic_net_arch
            self.abstract_critic = AbstractCritic(
                self.abstract_state_dim, self.abstract_action_dim, net_arch, activation_fn, n_critics=n_critics
            ).to(self.device)
            if self.weight_init == "orthogonal":
                self.abstract_critic.apply(orthogonal_init)
            self.abstract_critic_target = copy.deepcopy(self.abstract_critic)
            self.abstract_critic.optimizer = self._make_optimizer(list(self.abstract_critic.parameters()), lr_schedule)
        self.abstract_critic_target.train(False)

    def target_network_pairs(self) -> list[tuple[nn.Module, nn.Module]]:
        if not self.abstract_side:
            return super().target_network_pairs()
        return [*super().target_network_pairs(), (self.abstract_critic, self.abstract_critic_target)]
