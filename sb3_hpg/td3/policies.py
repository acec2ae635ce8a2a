"""Policies of HomomorphicTD3 (deterministic DHPG): DrQ-v2's policy plus the abstract MDP."""

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule

from sb3_hpg.common.policies import HomomorphicPolicyMixin
from sb3_hpg.common.torch_layers import DrQv2Encoder
from sb3_hpg.drqv2.policies import DrQV2Policy


class HomomorphicTD3Policy(HomomorphicPolicyMixin, DrQV2Policy):
    """
    Policy of HomomorphicTD3: DrQ-v2's policy (deterministic actor pi_theta and twin critic Q_psi with a target,
    on one critic-trained encoder whose trunk is shared: the homomorphism reads its 50-d state s) plus the MDP
    homomorphism h = (f, g) with its abstract transition and reward models and the twin abstract critic Q_bar
    (with target). The deterministic abstract policy is not a separate network: it is pi_bar(f(s)) = g(s, pi(s))
    (paper section 6).

    :param observation_space: Observation space
    :param action_space: Action space (Box)
    :param lr_schedule: Learning rate schedule, used by every optimiser
    :param abstract_state_dim: Dimension of s_bar = f(s) (paper: 50)
    :param abstract_action_dim: Dimension of a_bar = g(s, a); default the action dimension, as the
        deterministic HPG theorem needs g locally bijective (paper theorem 4)
    :param homomorphism_net_arch: Hidden layers of f, g, tau_bar and R_bar (default ``[256]``: one hidden layer of
        256, as the paper's text; the authors' code uses two)
    :param abstract_critic_net_arch: Hidden layers of Q_bar (default: the critic's)
    :param true_homomorphism: A known ground-truth homomorphism instead of learned f and g:
        ``dict(state_indices=[...], action_indices=[...])`` (coordinate projections; the paper's "DHPG + true
        (f, g)", e.g. ``dict(state_indices=[0, 2], action_indices=[0])`` for ``MountainCar3D-v0``)
    :param single_critic: The actual critic also serves as the abstract critic (paper appendix F.3);
        needs ``abstract_state_dim`` = features dim and ``abstract_action_dim`` = action dim
    :param abstract_side: ``False``: no abstract network is built (the algorithm's exact ablation; set by it)
    :param transition_sigma: the SD form of tau_bar: ``"log_tanh"`` (default) or ``"sigmoid"`` (the authors'
        ``1e-4 + (10 - 1e-4) sigmoid``)
    :param weight_init: initialisation of f, g, tau_bar, R_bar and Q_bar: ``"default"`` (PyTorch's) or
        ``"orthogonal"`` (the authors' ``weight_init``; the actor and critic are orthogonal either way, as DrQ-v2)
    :param kwargs: the arguments of :class:`~sb3_hpg.drqv2.policies.DrQV2Policy` (``net_arch``, default
        ``[256, 256]`` here, the DHPG paper's; ``features_extractor_class``, ``share_features_extractor``, ...);
        ``separate_trunks`` must stay ``False`` (f and g read the shared trunk's state)
    """

    algorithm_name = "HomomorphicTD3"
    default_net_arch = (256, 256)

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
        single_critic: bool = False,
        true_homomorphism: dict[str, list[int]] | None = None,
        abstract_side: bool = True,
        transition_sigma: str = "log_tanh",
        weight_init: str = "default",
        separate_trunks: bool = False,
        **kwargs: Any,
    ) -> None:
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"HomomorphicTD3 needs a continuous (Box) action space, got {action_space}")
        if separate_trunks:
            raise ValueError(
                "HomomorphicTD3 reads one latent state s = E(o) in the actor, the critic and the homomorphism: "
                "separate_trunks must be False (DrQV2 has the separate-trunk layout)"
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
        super().__init__(observation_space, action_space, lr_schedule, *args, separate_trunks=False, **kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        self._build_abstract_side(lr_schedule)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._homomorphic_constructor_parameters())
        return data


MlpPolicy = HomomorphicTD3Policy


class CnnPolicy(HomomorphicTD3Policy):
    """
    HomomorphicTD3 policy for pixel observations: ``DrQv2Encoder`` (50 features, its trunk shared by actor, critic
    and homomorphism) trained by the critic and homomorphism losses. Same parameters as
    :class:`HomomorphicTD3Policy`, with ``features_extractor_class=DrQv2Encoder`` as the default.
    """

    default_features_extractor_class = DrQv2Encoder
