"""HomomorphicTD3: deterministic Deep Homomorphic Policy Gradient (DHPG) on DrQV2 (TD3 family)."""

import inspect
from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv
from torch.profiler import record_function

from sb3_hpg.common.homomorphism import gradient_norm_ratio
from sb3_hpg.common.off_policy import (
    AbstractSideOptions,
    CriticLosses,
    EncodedBatch,
    HomomorphicOffPolicyMixin,
    check_keyword_arguments,
)
from sb3_hpg.common.type_aliases import TrainLogs
from sb3_hpg.drqv2.algo import DrQV2
from sb3_hpg.td3.policies import CnnPolicy, HomomorphicTD3Policy, MlpPolicy

#: HomomorphicTD3's three tables of defaults (``defaults=``): the keyword arguments not given come from one of them.
#: ``"paper"``: the paper's table 3 (DrQ-v2's settings: the schedule and noise of the authors' configs, tuned for
#: pixels at 1M frames) on this package's update -- not the authors' agent, which is ``"authors"``. ``"states"``: SB3 TD3's settings, chosen by measurement on state tasks (``benchmarks/RESULTS.md``,
#: "HomomorphicTD3's state table, chosen on three tasks and checked on two others"); its constant exploration SD 0.1
#: is SB3's docs' N(0, 0.1) (and DrQ-v2's final SD).
#: ``target_policy_noise=None`` (paper) means the current exploration SD.
#: ``"authors"``: the authors' released deterministic agent (``agents/hpg.py`` with ``cfgs/agent/hpg.yaml`` and
#: ``cfgs/config.yaml``, the default ``use_aug: false``; ``augment_images=True`` gives ``hpg_aug.yaml``), update for
#: update (``benchmarks/check_authors_reference.py``): a single critic, a Polyak target actor for a' and a_bar', the
#: noiseless actor-loss action, a_bar'-space target noise, the abstract critic as its own step after the critic
#: step, their lax distance and tau_bar's sigmoid SD, n-step model targets weighted by gamma^n, orthogonal
#: initialisation, no target encoder, 50-d abstract actions (``matching_dims: false``), hidden layers of 256 (two)
#: everywhere, and the actor and targets stepped from the first update.
DEFAULT_TABLES: dict[str, dict[str, Any]] = {
    "paper": {
        "learning_rate": 1e-4,
        "n_steps": 3,
        "tau": 0.01,
        "target_policy_noise": None,
        "target_noise_clip": 0.3,
        "exploration_noise_initial": 1.0,
        "exploration_noise_final": 0.1,
        "target_encoder": True,
        "uniform_warmup": True,
    },
    "states": {
        "learning_rate": 1e-3,
        "n_steps": 1,
        "tau": 0.005,
        "target_policy_noise": 0.2,
        "target_noise_clip": 0.5,
        "exploration_noise_initial": 0.1,
        "exploration_noise_final": 0.1,
        "target_encoder": True,
        "uniform_warmup": False,  # SB3 TD3's warm-up (the drop-in): the noise is added to the uniform sample
    },
    "authors": {
        "learning_rate": 1e-4,
        "buffer_size": 1_000_000,
        "learning_starts": 2000,
        "batch_size": 256,
        "tau": 0.01,
        "gamma": 0.99,
        "n_steps": 3,
        "target_policy_noise": None,
        "target_noise_clip": 0.3,
        "exploration_noise_initial": 1.0,
        "exploration_noise_final": 0.1,
        "exploration_noise_steps": 100_000,
        "augment_images": False,
        "target_encoder": False,
        "target_actor": True,
        "actor_loss_noise": False,
        "uniform_warmup": True,
        "delayed_updates_at_first_step": True,
        "abstract_target_noise": "abstract",
        "abstract_critic_update": "after",
        "detach_abstract_critic_inputs": True,
        "lax_distance": "authors",
        "model_targets": "n_step",
        "lax_transition_weight": "discount",
        "policy_kwargs": {
            "net_arch": [256, 256],
            "n_critics": 1,
            "abstract_state_dim": 50,
            "abstract_action_dim": 50,
            "homomorphism_net_arch": [256, 256],
            "transition_sigma": "sigmoid",
            "weight_init": "orthogonal",
        },
    },
}

HPG_UPDATES = ("sum", "independent", "hpg_only")
#: where the noise of the abstract target action goes (``abstract_target_noise``)
ABSTRACT_TARGET_NOISES = ("action", "abstract")


class HomomorphicTD3(HomomorphicOffPolicyMixin, DrQV2):
    """
    Deterministic Deep Homomorphic Policy Gradient (DHPG): Panangaden, Rezaei-Shoshtari, Zhao, Meger and Precup,
    "Policy Gradient Methods in the Presence of Symmetries and State Abstractions" (JMLR 25, 2024), which extends
    Rezaei-Shoshtari, Zhao, Panangaden, Meger and Precup, "Continuous MDP Homomorphisms and Homomorphic Policy
    Gradient" (NeurIPS 2022).

    DrQ-v2 (TD3-style twin critic) learns, jointly with the policy, an MDP homomorphism h = (f, g) by the lax bisimulation and
    homomorphism losses (1-step transitions), trains an abstract critic Q_bar on the abstract MDP
    (n-step targets), and updates the actor with the deterministic policy gradient plus the homomorphic
    policy gradient: ``L = -min_j Q_j(s, a) - min_j Q_bar_j(f(s), g(s, a))``, a = pi(s) + clipped noise (DrQ-v2's
    actor-loss action).

    HomomorphicTD3 is :class:`~sb3_hpg.DrQV2` plus the abstract side (the same critic target, actor-loss action and
    schedules); ``abstract_side=False`` switches the abstract side off and the update is DrQV2's bit for bit on the
    same seed and settings (the exact ablation).

    Per gradient step: sample 1-step and n-step fields; DrQ random shift on every image; s = E(o_t) once with
    gradient, next states once through the target encoder; critic TD loss + homomorphism losses + abstract
    critic loss, one backward, one step of the critic (and encoder), homomorphism and abstract-critic
    optimisers; every ``policy_delay`` gradient steps the actor on detached features; every
    ``target_update_interval`` gradient steps Polyak averaging of all targets (encoder included). The target
    action a' = pi(s') + clipped noise comes from the online actor (DrQ-v2; ``target_actor=True``: from the Polyak
    target actor), shared by the actual and the abstract target (a_bar' = g(s', a')).

    Defaults: tables (``defaults``, :data:`DEFAULT_TABLES`) fill the keyword arguments not given
    (``learning_rate``, ``n_steps``, ``tau``, ``target_policy_noise``, ``target_noise_clip``,
    ``exploration_noise_initial``, ``exploration_noise_final``); an argument given always wins. ``"paper"`` (image
    observations, by default) is the paper's table 3 and the authors' agent: ``learning_rate=1e-4``, ``n_steps=3``,
    tau 0.01, target noise = the exploration SD clipped at 0.3, exploration SD linear(1.0 -> 0.1) over 1e5 steps
    (the authors' configs, as DrQ-v2; the paper's table says 1e6). ``"states"`` (vector observations, by default)
    is SB3 TD3's settings: ``learning_rate=1e-3``, 1-step targets, tau 0.005, target noise N(0, 0.2) clipped at 0.5,
    a constant exploration SD 0.1: the paper's table measured behind them on state tasks (``benchmarks/RESULTS.md``,
    "HomomorphicTD3's state table, chosen on three tasks and checked on two others"). Both, where they differ from
    DrQV2's: one gradient step per env step (``train_freq=1``), the actor and the targets every 2
    (``policy_delay=2``, ``target_update_interval=2``), hidden layers of 256, a Polyak target encoder
    (``target_encoder=True``). Walker tasks use ``n_steps=1`` and ``batch_size=512`` in the paper.

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param train_freq: update the model every ``train_freq`` steps (int or ``(n, "step" | "episode")``)
    :param policy_delay: the actor is updated every this many gradient steps
    :param target_update_interval: the targets are Polyak-averaged every this many gradient steps
    :param target_encoder: next observations through a Polyak-averaged target encoder (``False``: the online one
        without gradient, DrQ-v2)
    :param hpg_update: how DPG and HPG update the actor (paper appendix F.3): ``"sum"`` (one step on the summed
        loss, default), ``"independent"`` (a DPG step, then an HPG step), ``"hpg_only"`` (HPG only)
    :param abstract_target_noise: where the clipped noise of the abstract target action goes: ``"action"``
        (default): a_bar' = g(s', a') of the noisy a' that the critic's target reads (one target action for both
        critics); ``"abstract"`` (the authors', ``agents/hpg.py`` :284-286): a_bar' = clamp(g(s', mu'(s')) +
        clip(sigma eps, ±c), -1, 1), a fresh draw in a_bar-space, mu' the actor of the target action. ``"action"``
        needs ``abstract_critic_update="joint"`` (a ``ValueError`` otherwise)
    :param defaults: the table of the keyword arguments not given: ``"paper"``, ``"states"``, ``"authors"`` (the
        authors' released agent, above) or ``"auto"`` (``"paper"`` for image observations, ``"states"`` otherwise;
        see above)
    :param kwargs: the options of the abstract side (:class:`~sb3_hpg.common.off_policy.AbstractSideOptions`:
        ``abstract_side``, ``lax_loss_coef``, ``transition_loss_coef``, ``reward_loss_coef``,
        ``lax_transition_weight``, ``single_critic``, ``detach_abstract_critic_inputs``, ``action_spread_coef``,
        ``action_spread_target``, ``diagnostics_interval``) and the arguments of :class:`~sb3_hpg.DrQV2`
        (``learning_rate``, ``buffer_size``, ``learning_starts``, ``batch_size``, ``tau``, ``gamma``, ``n_steps``,
        ``target_policy_noise``, ``target_noise_clip``, ``exploration_noise_*``, ``augment_images``,
        ``mixed_precision``, ``policy_kwargs`` (``abstract_state_dim``, ``abstract_action_dim``,
        ``homomorphism_net_arch``, ``net_arch``, ...), ``verbose``, ``seed``, ``device``, ...)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy}
    default_tables: ClassVar[dict[str, dict[str, Any]]] = DEFAULT_TABLES
    policy: HomomorphicTD3Policy

    def __init__(
        self,
        policy: str | type[HomomorphicTD3Policy],
        env: GymEnv | str,
        train_freq: int | tuple[int, str] = 1,
        policy_delay: int = 2,
        target_update_interval: int = 2,
        target_encoder: bool | None = None,
        hpg_update: str = "sum",
        abstract_target_noise: str | None = None,
        defaults: str = "auto",
        **kwargs: Any,
    ):
        env, table = self._default_table(defaults, env, kwargs.get("verbose", 0))
        given = {"target_encoder": target_encoder, "abstract_target_noise": abstract_target_noise}
        kwargs.update({name: value for name, value in given.items() if value is not None})
        self._fill_from_table(table, kwargs)
        target_encoder = kwargs.pop("target_encoder")
        abstract_target_noise = kwargs.pop("abstract_target_noise", "action")
        self.defaults = defaults
        if hpg_update not in HPG_UPDATES:
            raise ValueError(f"hpg_update must be one of {HPG_UPDATES}, got {hpg_update!r}")
        if abstract_target_noise not in ABSTRACT_TARGET_NOISES:
            raise ValueError(
                f"abstract_target_noise must be one of {ABSTRACT_TARGET_NOISES}, got {abstract_target_noise!r}"
            )
        self.abstract_target_noise = abstract_target_noise
        options = AbstractSideOptions.pop_from(kwargs)
        options.check_hpg_update(hpg_update)
        if abstract_target_noise == "action" and options.abstract_critic_update == "after":
            raise ValueError(
                "abstract_target_noise='action' maps the critic step's noisy a' through g, so it needs the abstract "
                "critic in that step (abstract_critic_update='joint'); with abstract_critic_update='after' (the "
                "authors' separate step) use abstract_target_noise='abstract'"
            )
        init_setup_model = kwargs.pop("_init_setup_model", True)
        check_keyword_arguments(type(self).__name__, kwargs, inspect.signature(DrQV2.__init__).parameters)
        self.hpg_update = hpg_update
        self._init_homomorphic(options, kwargs.get("batch_size", 256))
        self._pending_diagnostics = False  # the actor-side diagnostics wait for the next actor update
        super().__init__(
            policy,
            env,
            train_freq=train_freq,
            policy_delay=policy_delay,
            target_update_interval=target_update_interval,
            target_encoder=target_encoder,
            _init_setup_model=False,
            **kwargs,
        )
        if init_setup_model:
            self._setup_model()

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self._create_homomorphic_aliases()

    def _critic_losses(self, batch: EncodedBatch) -> CriticLosses:
        """The critic loss and the abstract side's losses of one batch (nothing stepped)."""
        critic_loss, q_values, next_actions = self._critic_loss(batch)
        return self._abstract_critic_losses(batch, next_actions, q_values)._replace(critic=critic_loss)

    def _critic_side_losses_first(self) -> bool:
        # the authors' order of the random draws: the homomorphism losses' (permutation, reward sample), then a''s
        return self.abstract_side and self.abstract_critic_update == "after"

    def _critic_side_losses(
        self,
        batch: EncodedBatch,
        next_actions: th.Tensor | None,
        q_values: tuple[th.Tensor, ...] | None,
        logs: TrainLogs,
    ) -> th.Tensor | None:
        if not self.abstract_side:
            return None
        if self.abstract_critic_update == "after":  # the abstract critic steps on its own, after this step
            parts, homomorphism_loss = self._homomorphism_losses(batch)
            self._log_homomorphism_losses(parts, homomorphism_loss, logs)
            return homomorphism_loss
        assert next_actions is not None and q_values is not None
        losses = self._abstract_critic_losses(batch, next_actions, q_values)
        self._log_critic_losses(losses, logs)
        return losses.homomorphism + losses.abstract_critic

    def _abstract_td_target(self, batch: EncodedBatch, next_actions: th.Tensor | None) -> th.Tensor:
        """
        ``r + gamma^k (1 - done) min_j Q_bar_targ_j(f(s'), a_bar')`` (no gradient), a_bar' = g(s', a') with the
        critic's noisy a' (``abstract_target_noise="action"``), or clamp(g(s', mu'(s')) + clip(sigma eps, ±c), ±1)
        with mu' the target action's actor and a fresh draw of eps (``"abstract"``, the authors').
        """
        with th.no_grad():
            next_states = batch.next_features
            next_abstract_states = self.homomorphism.encode_state(next_states)
            if self.abstract_target_noise == "abstract":
                mean = self.homomorphism.encode_action(next_states, self._next_mean_actions(batch))
                noise = th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_()
                noise = (noise * self._noise_std()).clamp(-self.target_noise_clip, self.target_noise_clip)
                next_abstract_actions = (mean + noise).clamp(-1.0, 1.0)
            else:
                assert next_actions is not None
                next_abstract_actions = self.homomorphism.encode_action(next_states, next_actions)
            next_abstract_q = th.cat(self.abstract_critic_target(next_abstract_states, next_abstract_actions), dim=1)
            next_abstract_q = next_abstract_q.min(dim=1, keepdim=True)[0]
            return batch.rewards + (1 - batch.dones) * batch.discounts * next_abstract_q

    def _abstract_critic_losses(
        self, batch: EncodedBatch, next_actions: th.Tensor, q_values: tuple[th.Tensor, ...]
    ) -> CriticLosses:
        """Homomorphism losses and the abstract critic's TD loss (``abstract_critic_update="joint"``)."""
        target_abstract_q = self._abstract_td_target(batch, next_actions)
        homomorphism_losses, homomorphism_loss = self._homomorphism_losses(batch)
        current_abstract_q = self._current_abstract_q_values(homomorphism_losses)
        return CriticLosses(
            abstract_critic=self._td_loss(current_abstract_q, target_abstract_q),
            homomorphism=homomorphism_loss,
            homomorphism_parts=homomorphism_losses,
            q_values=q_values[0],
            abstract_q_values=current_abstract_q[0],
        )

    def _step_abstract_critic(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """
        ``abstract_critic_update="after"`` (the authors' ``update_abstract_critic``): the abstract critic's TD loss on
        f(s), g(s, a) of the f and g just stepped (detached: Q_bar alone learns), its own backward and step. The
        value-equivalence error logged is between the critic's Q(s, a) and this loss's Q_bar(f(s), g(s, a)), both
        before their steps (as HomomorphicSAC's): no extra forward pass.
        """
        with th.no_grad(), self._autocast():
            states = batch.features.detach()
            abstract_states, abstract_actions = self.homomorphism(states, batch.actions)
        with self._autocast():
            target_abstract_q = self._abstract_td_target(batch, None)
            current_abstract_q = self.abstract_critic(abstract_states, abstract_actions)
            loss = self._td_loss(current_abstract_q, target_abstract_q)
        optimizer = self.abstract_critic.optimizer
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        assert self._critic_step_q_values is not None, "the critic step comes first"
        error, normalised_error = self._value_equivalence(self._critic_step_q_values, current_abstract_q[0].detach())
        logs["abstract_critic_loss"].append(loss.detach())
        logs["value_equivalence_abs_error"].append(error)
        logs["value_equivalence_error"].append(normalised_error)

    def _after_critic_step(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        if self.abstract_side and self.abstract_critic_update == "after":
            with record_function("hpg_td3/abstract_critic_step"):
                self._step_abstract_critic(batch, logs)
        if self._diagnostics_due():
            self._log_map_diagnostics(batch, logs)
            self._pending_diagnostics = True

    def _actor_losses(self, batch: EncodedBatch) -> dict[str, th.Tensor]:
        """
        DrQ-v2's DPG loss ``-min_j Q_j(s, a)`` and the HPG loss ``-min_j Q_bar_j(f(s), g(s, a))`` with the same
        a = pi(s) + clipped noise, on detached states: their gradient reaches the actor's parameters (and g's .grad,
        never stepped by it; the critics' Q-networks are frozen there: ``_critics_frozen``).
        """
        losses = super()._actor_losses(batch)
        if not self.abstract_side:
            return losses
        states, actions_pi = losses["_states"], losses["_actions"]
        with th.no_grad():
            abstract_states = self.homomorphism.encode_state(states)
        abstract_actions_pi = self.homomorphism.encode_action(states, actions_pi)
        abstract_q_pi = th.cat(self.abstract_critic(abstract_states, abstract_actions_pi), dim=1)
        losses["hpg_loss"] = -abstract_q_pi.min(dim=1, keepdim=True)[0].mean()
        return losses

    def _update_actor(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """
        DPG + HPG actor update(s) (paper appendix F.3 variants); the encoder and critics are not stepped. With
        diagnostics pending, also log the saturation of the actions and the HPG-to-DPG gradient ratio on the actor.
        """
        if not self.abstract_side:
            super()._update_actor(batch, logs)
            return
        with self._autocast(), self._critics_frozen():
            losses = self._actor_losses(batch)
        dpg_loss, hpg_loss = losses["actor_loss"], losses["hpg_loss"]
        if self._pending_diagnostics:
            ratio, cosine = gradient_norm_ratio(hpg_loss, dpg_loss, self.policy.actor_parameters())
            logs["actor_grad_ratio"].append(ratio)
            logs["actor_grad_cosine"].append(cosine)
            logs["saturated_action_fraction"].append(self._saturated_fraction(losses["_actions"]))
            self._pending_diagnostics = False
        if self.hpg_update == "sum":
            actor_loss = dpg_loss + hpg_loss
            self._step_actor(actor_loss)
        elif self.hpg_update == "hpg_only":
            actor_loss = hpg_loss
            self._step_actor(actor_loss)
        else:  # independent: a DPG step, then an HPG step with the updated actor
            self._step_actor(dpg_loss)
            with self._autocast(), self._critics_frozen():
                hpg_loss = self._actor_losses(batch)["hpg_loss"]
            self._step_actor(hpg_loss)
            actor_loss = dpg_loss + hpg_loss
        logs["actor_loss"].append(actor_loss.detach())
        logs["dpg_loss"].append(dpg_loss.detach())
        logs["hpg_loss"].append(hpg_loss.detach())

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + self._excluded_homomorphic_save_params()

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        return state_dicts + self._homomorphic_state_dicts(), tensors
