"""HomomorphicSAC: stochastic Deep Homomorphic Policy Gradient (DHPG) with policy lifting, on DrQ (SAC)."""

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.sac.policies import Actor
from torch.profiler import record_function

from sb3_hpg.common.homomorphism import fraction_outside_image, gradient_norm_ratio
from sb3_hpg.common.off_policy import AbstractSideOptions, CriticLosses, EncodedBatch, HomomorphicOffPolicyMixin
from sb3_hpg.common.type_aliases import TrainLogs
from sb3_hpg.drq.algo import DrQ, SoftTarget, check_ent_coef
from sb3_hpg.sac.policies import (
    CnnPolicy,
    HomomorphicSACPolicy,
    MlpPolicy,
    actor_distribution_from_features,
    sample_squashed,
)

#: HomomorphicSAC's two tables of defaults (``defaults=``): the arguments left at ``None`` come from one of them.
#: ``"paper"``: the paper's table 3 and the authors' stochastic agent, tuned for pixels at 1M frames.
#: ``"states"``: SB3 SAC's settings with K = 10 lifting samples, chosen by measurement on state tasks
#: (``benchmarks/RESULTS.md``, "Issue 22"); ``ent_coef_learning_rate=None`` there means ``learning_rate``.
DEFAULT_TABLES: dict[str, dict[str, Any]] = {
    "paper": {
        "learning_rate": 1e-4,
        "n_steps": 3,
        "ent_coef": "auto_0.01",
        "ent_coef_learning_rate": 0.1,
        "lifting_samples": 100,
        "tau": 0.01,
        "target_update_interval": 2,
        "policy_delay": 2,
    },
    "states": {
        "learning_rate": 3e-4,
        "n_steps": 1,
        "ent_coef": "auto",
        "ent_coef_learning_rate": None,
        "lifting_samples": 10,
        "tau": 0.005,
        "target_update_interval": 1,
        "policy_delay": 1,
    },
}

LIFT_TO = ("both", "abstract")
ABSTRACT_POLICIES = ("separate", "pushforward")
HPG_UPDATES = ("sum", "hpg_only")


class HomomorphicSAC(HomomorphicOffPolicyMixin, DrQ):
    """
    Stochastic Deep Homomorphic Policy Gradient (DHPG, JMLR 2024, section 6, theorem 3, algorithm 1).

    SAC learns, jointly with the policy, an MDP homomorphism h = (f, g) (lax bisimulation and homomorphism
    losses on 1-step transitions, and by default the abstract critic's TD loss) and an abstract critic
    Q_bar(s_bar, a_bar) on the abstract MDP. How the abstract MDP's policy gradient (the stochastic HPG,
    theorem 3) reaches the acting policy pi_up(a | s) is ``abstract_policy``:

    - ``"separate"`` (default, the paper's algorithm 1): a separate abstract policy pi_bar(a_bar | s_bar) is trained by
      an abstract SAC update against Q_bar, and the policy-lifting loss (eq. 27) couples the two policies: it
      matches the mean and SD of g(s, a), a ~ pi_up(. | s), against those of a_bar ~ pi_bar(. | f(s)),
      estimated from ``lifting_samples`` samples per state, with weight ``lifting_coef``.
      ``lift_to="both"`` lets the lifting loss update both policies, so the abstract MDP's gradient reaches
      the policy that acts; ``lift_to="abstract"`` is the authors' released form (only pi_bar moves; the
      acting policy is then plain SAC plus auxiliary losses). ``hpg_update="hpg_only"`` drops the SAC actor
      loss: the acting policy learns only through lifting.
    - ``"pushforward"`` (exact lifting): the abstract policy *is* the pushforward of the acting one through g,
      a_bar = g(s, a) with a ~ pi_up(. | s), so pi_up is a lift of it by construction (the condition
      eq. 27's loss only approximates) and there is no pi_bar network, lifting loss or abstract temperature.
      The HPG reaches pi_up by reparameterisation: its loss gains -Q_bar(f(s), g(s, a)), a ~ pi_up (the
      stochastic analogue of the deterministic DHPG's sum); ``hpg_update="hpg_only"`` keeps only that term
      and the entropy term. The abstract critic's soft target uses a_bar' = g(s', a'), a' ~ pi_up(. | s'),
      with the acting policy's entropy bonus -alpha log pi_up(a' | s'), the same target as the actual critic's
      mapped through h, so that value equivalence Q(s, a) = Q_bar(f(s), g(s, a)) is its fixed point.

    ``"separate"`` with ``lifting_coef=1`` and the abstract critic's gradient into f and g are the defaults because
    they measured best (``benchmarks/RESULTS.md``, cartpole swingup and 3D Mountain Car, states): at the paper's
    weight 100 the lifting gradient (1-20x the SAC gradient) saturates the acting policy, since g's image stays
    narrow and most of pi_bar's samples fall outside it; at weight 1 it is a weak extra term on the acting policy
    that measured ahead of SAC and of the pushforward.

    Entropy: SB3's ``ent_coef`` machinery (``"auto"``: learned temperature alpha with target entropy
    ``target_entropy``, default -|A|) for the acting policy. The abstract actor's entropy term uses
    ``abstract_ent_coef``: ``"shared"`` (default: the same alpha, detached), ``"auto"`` / ``"auto_<init>"``
    (its own learned temperature with target ``abstract_target_entropy``, default -|A_bar|) or a float
    (0 removes the abstract entropy term, the reading of the paper's section 5.3 remark). The abstract
    critic's soft target uses the same coefficient. ``"shared"`` is the default because measuring both on
    3D Mountain Car (5 seeds, ``benchmarks/RESULTS.md``) showed no difference: one temperature to tune and log.

    HomomorphicSAC is :class:`~sb3_hpg.DrQ` plus the abstract side (the same soft TD target, actor-and-temperature
    step and schedules); ``abstract_side=False`` switches the abstract side off and the update is DrQ's bit for bit
    on the same seed and settings (the exact ablation).

    Defaults: two tables (``defaults``, :data:`DEFAULT_TABLES`) fill the arguments left at ``None`` (``learning_rate``,
    ``n_steps``, ``ent_coef``, ``ent_coef_learning_rate``, ``lifting_samples``, ``tau``, ``target_update_interval``,
    ``policy_delay``); an argument given always wins. ``"paper"`` (image observations, by default) is the paper's
    table 3 and the authors' stochastic agent: ``learning_rate=1e-4``, ``n_steps=3``, initial temperature 0.01 with
    learning rate 0.1, K = 100 lifting samples, tau 0.01, actor and targets every 2nd gradient step. ``"states"``
    (vector observations, by default) is SB3 SAC's settings (``learning_rate=3e-4``, 1-step targets, temperature
    ``"auto"`` at the learning rate, tau 0.005, actor and targets every gradient step) with K = 10 lifting samples:
    the paper's table measured far behind SB3's SAC on state tasks (``benchmarks/RESULTS.md``, "Issue 22").
    Both: ``buffer_size=1e6``, ``learning_starts=2000``, ``batch_size=256``, one augmentation (K = M = 1).

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate of every network optimiser (a schedule of the remaining progress is allowed;
        ``None``: the table's, 1e-4 paper / 3e-4 states)
    :param buffer_size: size of the replay buffer
    :param learning_starts: steps of uniformly random actions before learning starts
    :param batch_size: minibatch size of each gradient update
    :param n_steps: n of the n-step return of the actual and abstract critics (1: plain TD; ``None``: the table's,
        3 paper / 1 states)
    :param ent_coef: entropy coefficient alpha of the acting policy (``"auto"``, ``"auto_<init>"`` or a float;
        ``None``: the table's, ``"auto_0.01"`` paper / ``"auto"`` states)
    :param ent_coef_learning_rate: learning rate of the learned temperature(s); ``None``: the table's (0.1 paper,
        ``learning_rate`` states)
    :param abstract_ent_coef: entropy coefficient of the abstract policy (see above)
    :param abstract_target_entropy: target entropy of the abstract policy (``"auto"``: -|A_bar|)
    :param abstract_policy: ``"separate"`` (a pi_bar network and the lifting loss) or ``"pushforward"``
        (pi_bar = pi_up pushed through g; see above)
    :param lift_to: which policies the lifting loss updates: ``"both"`` or ``"abstract"`` (``"separate"`` only)
    :param hpg_update: ``"sum"`` (SAC actor loss + the abstract side for the acting policy) or ``"hpg_only"``
        (the abstract side only: lifting, or with ``"pushforward"`` -Q_bar and the entropy term)
    :param lifting_coef: weight of the lifting loss (``"separate"`` only; the paper uses 100, which measured far
        behind weight 1 here)
    :param lifting_samples: K, samples per state of each policy in the lifting loss (``"separate"`` only;
        ``None``: the table's, 100 paper / 10 states)
    :param defaults: the table of the arguments left at ``None``: ``"paper"``, ``"states"`` or ``"auto"`` (``"paper"``
        for image observations, ``"states"`` otherwise; see above)
    :param kwargs: the options of the abstract side (:class:`~sb3_hpg.common.off_policy.AbstractSideOptions`:
        ``abstract_side``, ``lax_loss_coef``, ``transition_loss_coef``, ``reward_loss_coef``,
        ``lax_transition_weight``, ``single_critic``, ``detach_abstract_critic_inputs``, ``action_spread_coef``,
        ``action_spread_target``, ``diagnostics_interval``) and the arguments of :class:`~sb3_hpg.DrQ` (``tau``,
        ``gamma``, ``train_freq``, ``gradient_steps``, ``policy_delay`` (both actors, the lifting loss and the
        temperatures), ``target_update_interval`` (these three: the table's when not given), ``target_entropy``, ``augment_images``, ``augmentation_pad``,
        ``mixed_precision``, ``policy_kwargs`` (``abstract_state_dim``, ``abstract_action_dim``, ...), ``verbose``,
        ``seed``, ``device``, ...)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy}
    default_tables: ClassVar[dict[str, dict[str, Any]]] = DEFAULT_TABLES
    policy: HomomorphicSACPolicy
    _averages_augmentations = False

    def __init__(
        self,
        policy: str | type[HomomorphicSACPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule | None = None,
        buffer_size: int = 1_000_000,
        learning_starts: int = 2000,
        batch_size: int = 256,
        n_steps: int | None = None,
        ent_coef: str | float | None = None,
        ent_coef_learning_rate: float | Schedule | None = None,
        abstract_ent_coef: str | float = "shared",
        abstract_target_entropy: str | float = "auto",
        abstract_policy: str = "separate",
        lift_to: str = "both",
        hpg_update: str = "sum",
        lifting_coef: float = 1.0,
        lifting_samples: int | None = None,
        defaults: str = "auto",
        **kwargs: Any,
    ):
        env, table = self._default_table(defaults, env, kwargs.get("verbose", 0))
        given = dict(
            learning_rate=learning_rate,
            n_steps=n_steps,
            ent_coef=ent_coef,
            ent_coef_learning_rate=ent_coef_learning_rate,
            lifting_samples=lifting_samples,
        )
        resolved = {name: table[name] if value is None else value for name, value in given.items()}
        learning_rate, n_steps, ent_coef = resolved["learning_rate"], resolved["n_steps"], resolved["ent_coef"]
        ent_coef_learning_rate, lifting_samples = resolved["ent_coef_learning_rate"], resolved["lifting_samples"]
        for name in ("tau", "target_update_interval", "policy_delay"):
            kwargs.setdefault(name, table[name])
        self.defaults = defaults
        if abstract_policy not in ABSTRACT_POLICIES:
            raise ValueError(f"abstract_policy must be one of {ABSTRACT_POLICIES}, got {abstract_policy!r}")
        if abstract_policy == "pushforward" and lift_to != "both":
            raise ValueError(
                "Inconsistent hyper-parameters: lift_to chooses which policies the lifting loss of "
                "abstract_policy='separate' updates; abstract_policy='pushforward' has no lifting loss."
            )
        if abstract_policy == "pushforward" and abstract_ent_coef != "shared":
            raise ValueError(
                "Inconsistent hyper-parameters: abstract_policy='pushforward' has no abstract policy network and "
                f"uses the acting policy's entropy, so abstract_ent_coef must stay 'shared' (got {abstract_ent_coef!r})."
            )
        if lift_to not in LIFT_TO:
            raise ValueError(f"lift_to must be one of {LIFT_TO}, got {lift_to!r}")
        if hpg_update not in HPG_UPDATES:
            raise ValueError(f"hpg_update must be one of {HPG_UPDATES}, got {hpg_update!r}")
        if hpg_update == "hpg_only" and abstract_policy == "separate" and lift_to != "both":
            raise ValueError(
                "Inconsistent hyper-parameters: hpg_update='hpg_only' trains the acting policy only through the "
                "lifting loss, which needs lift_to='both' (with lift_to='abstract' the acting policy would never learn)."
            )
        if lifting_samples < 2:
            raise ValueError(
                f"lifting_samples must be >= 2 (the lifting loss matches standard deviations), got {lifting_samples}"
            )
        if lifting_coef < 0:
            raise ValueError(f"lifting_coef must be >= 0, got {lifting_coef}")
        self._check_abstract_ent_coef(abstract_ent_coef)
        options = AbstractSideOptions.pop_from(kwargs)
        options.check_hpg_update(hpg_update)
        init_setup_model = kwargs.pop("_init_setup_model", True)
        # the algorithm's own options first: DrQ's __init__ checks them against policy_kwargs
        self.abstract_ent_coef = abstract_ent_coef
        self.abstract_target_entropy = abstract_target_entropy
        self.abstract_policy = abstract_policy
        self.lift_to = lift_to
        self.hpg_update = hpg_update
        self.lifting_coef = float(lifting_coef)
        self.lifting_samples = int(lifting_samples)
        self._init_homomorphic(options, batch_size)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            n_steps=n_steps,
            ent_coef=ent_coef,
            ent_coef_learning_rate=ent_coef_learning_rate,
            _init_setup_model=False,
            **kwargs,
        )
        if init_setup_model:
            self._setup_model()

    @staticmethod
    def _check_abstract_ent_coef(value: str | float) -> None:
        """``"shared"``, an ``ent_coef`` (DrQ's parser) or 0 (no abstract entropy term)."""
        if value == "shared" or (not isinstance(value, (str, bool)) and value == 0):
            return
        try:
            check_ent_coef(value)
        except ValueError:
            raise ValueError(
                f"abstract_ent_coef must be 'shared', 'auto', 'auto_<init > 0>' or a float >= 0, got {value!r}"
            ) from None

    def _setup_model(self) -> None:
        super()._setup_model()
        self._pending_g_image: th.Tensor | None = None
        self.log_abstract_ent_coef: th.Tensor | None = None
        self.abstract_ent_coef_optimizer: th.optim.Optimizer | None = None
        if not self.abstract_side:
            return
        abstract_action_dim = self.policy.abstract_action_dim
        if self.abstract_target_entropy == "auto":
            self.abstract_target_entropy = -float(abstract_action_dim)
        self.abstract_target_entropy = float(self.abstract_target_entropy)
        if isinstance(self.abstract_ent_coef, str) and self.abstract_ent_coef.startswith("auto"):
            init_value = float(self.abstract_ent_coef.split("_")[1]) if "_" in self.abstract_ent_coef else 1.0
            self.log_abstract_ent_coef = th.log(th.full((1,), init_value, device=self.device)).requires_grad_(True)
            self.abstract_ent_coef_optimizer = th.optim.Adam(
                [self.log_abstract_ent_coef], lr=self.ent_coef_lr_schedule(1)
            )
        elif self.abstract_ent_coef != "shared":
            self.abstract_ent_coef_tensor = th.tensor(float(self.abstract_ent_coef), device=self.device)

    def _algorithm_policy_kwargs(self) -> dict[str, Any]:
        return dict(super()._algorithm_policy_kwargs(), abstract_policy=self.abstract_policy)

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self._create_homomorphic_aliases()
        self.abstract_actor = self.policy.abstract_actor
        self.abstract_actor_target = self.policy.abstract_actor_target

    # ------------------------------------------------------------------ temperatures

    def _abstract_ent_coef(self) -> th.Tensor:
        if self.abstract_ent_coef == "shared":
            return self._ent_coef()
        if self.log_abstract_ent_coef is not None:
            return th.exp(self.log_abstract_ent_coef.detach())
        return self.abstract_ent_coef_tensor

    def _temperature_optimizers(self) -> list[th.optim.Optimizer]:
        optimizers = super()._temperature_optimizers()
        abstract = getattr(self, "abstract_ent_coef_optimizer", None)
        return optimizers if abstract is None else [*optimizers, abstract]

    def _actor_optimizers(self) -> list[th.optim.Optimizer]:
        """The acting policy's optimiser and, with ``abstract_policy="separate"``, pi_bar's."""
        if self.abstract_actor is None:
            return [self.actor.optimizer]
        return [self.actor.optimizer, self.abstract_actor.optimizer]

    # ------------------------------------------------------------------ training: the abstract side

    def _critic_losses(self, batch: EncodedBatch) -> CriticLosses:
        """The critic loss and the abstract side's losses of one batch (nothing stepped)."""
        critic_loss, q_values, target = self._critic_loss(batch)
        return self._abstract_critic_losses(batch, target, q_values)._replace(critic=critic_loss)

    def _critic_side_losses(
        self, batch: EncodedBatch, target: SoftTarget, q_values: tuple[th.Tensor, ...], logs: TrainLogs
    ) -> th.Tensor | None:
        if not self.abstract_side:
            return None
        losses = self._abstract_critic_losses(batch, target, q_values)
        self._log_critic_losses(losses, logs)
        return losses.homomorphism + losses.abstract_critic

    def _abstract_critic_losses(
        self, batch: EncodedBatch, target: SoftTarget, q_values: tuple[th.Tensor, ...]
    ) -> CriticLosses:
        """
        The homomorphism losses and the abstract SAC critic loss, stepped with the critic's: the abstract soft
        n-step target uses a_bar' ~ pi_bar_targ(. | f(s')) ("separate"), or a_bar' = g(s', a') with the acting
        policy's a' and entropy bonus ("pushforward": the actual target mapped through h).
        """
        with th.no_grad():
            next_abstract_states = self.homomorphism.encode_state(batch.next_features)
            if self.abstract_actor_target is None:
                next_abstract_actions = self.homomorphism.encode_action(batch.next_features, target.next_actions)
                next_abstract_entropy_bonus = -self._ent_coef() * target.next_log_prob
            else:
                next_abstract_actions, next_abstract_log_prob = self._abstract_action_log_prob(
                    self.abstract_actor_target, next_abstract_states
                )
                next_abstract_entropy_bonus = -self._abstract_ent_coef() * next_abstract_log_prob.reshape(-1, 1)
            next_abstract_q = th.cat(self.abstract_critic_target(next_abstract_states, next_abstract_actions), dim=1)
            next_abstract_q = next_abstract_q.min(dim=1, keepdim=True)[0] + next_abstract_entropy_bonus
            target_abstract_q = batch.rewards + (1 - batch.dones) * batch.discounts * next_abstract_q
        homomorphism_losses, homomorphism_loss = self._homomorphism_losses(batch)
        current_abstract_q = self._current_abstract_q_values(homomorphism_losses)
        return CriticLosses(
            abstract_critic=0.5 * self._td_loss(current_abstract_q, target_abstract_q),
            homomorphism=homomorphism_loss,
            homomorphism_parts=homomorphism_losses,
            q_values=q_values[0],
            abstract_q_values=current_abstract_q[0],
        )

    def _after_critic_step(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        if self._diagnostics_due():  # the actor-side diagnostics wait for the next actor update
            self._pending_g_image = self._log_map_diagnostics(batch, logs)

    def _update_actors(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        super()._update_actors(batch, logs)
        if self.abstract_actor is not None:
            logs["abstract_ent_coef"].append(self._abstract_ent_coef().detach())
        self._pending_g_image = None

    @staticmethod
    def _abstract_action_log_prob(abstract_actor: Actor, abstract_states: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """a_bar ~ pi_bar(. | s_bar) (reparameterised) and its log-probability, from the Gaussian in fp32."""
        mean, log_std = actor_distribution_from_features(abstract_actor, abstract_states)
        return abstract_actor.action_dist.log_prob_from_params(mean, log_std)

    def _lifting_loss(self, states: th.Tensor, actor_features: th.Tensor, abstract_states: th.Tensor) -> th.Tensor:
        """
        Policy-lifting loss (eq. 27): squared differences of the mean and of the SD of g(s, a), a ~ pi_up(. | s),
        and of a_bar ~ pi_bar(. | f(s)), each estimated from K = ``lifting_samples`` samples per state, summed over
        abstract action dimensions and averaged over the batch. The K samples go through g only, in one batch.
        With ``lift_to="abstract"`` the acting policy's samples are detached (only pi_bar learns from it).

        :param states: s (detached), the input of g
        :param actor_features: the acting policy's input (detached shared features, or its own encoder's)
        :param abstract_states: f(s) (detached), the input of pi_bar
        """
        return self._lifting_loss_and_samples(states, actor_features, abstract_states)[0]

    def _lifting_loss_and_samples(
        self, states: th.Tensor, actor_features: th.Tensor, abstract_states: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor]:
        """:meth:`_lifting_loss` and the K samples of pi_bar it drew, ``(K, batch, abstract_action_dim)``."""
        mean_error, std_error, abstract_actions = self._lifting_loss_terms(states, actor_features, abstract_states)
        return (mean_error + std_error).sum(dim=1).mean(), abstract_actions

    def _lifting_loss_terms(
        self, states: th.Tensor, actor_features: th.Tensor, abstract_states: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        The lifting loss's two terms, squared errors of the means and of the SDs, ``(batch, abstract_action_dim)``
        each, and the K samples of pi_bar they used (see :meth:`_lifting_loss`).
        """
        n_samples = self.lifting_samples
        mean, log_std = actor_distribution_from_features(self.actor, actor_features)
        actions = sample_squashed(mean, log_std, n_samples)  # (K, B, |A|)
        if self.lift_to == "abstract":
            actions = actions.detach()
        # (K, B, |A_bar|); g is not trained by this loss (no optimiser of g steps on it): no weight gradient
        lifted = self.homomorphism.encode_action_samples(states, actions, train_parameters=False)
        abstract_mean, abstract_log_std = actor_distribution_from_features(self.abstract_actor, abstract_states)
        abstract_actions = sample_squashed(abstract_mean, abstract_log_std, n_samples)
        mean_error = (lifted.mean(dim=0) - abstract_actions.mean(dim=0)).pow(2)
        std_error = (lifted.std(dim=0) - abstract_actions.std(dim=0)).pow(2)
        return mean_error, std_error, abstract_actions

    def _actor_losses(self, batch: EncodedBatch) -> dict[str, th.Tensor]:
        """
        DrQ's SAC loss of the acting policy and temperature loss, plus the abstract side's losses on detached states
        (their gradients never reach the encoder, critics, f or g through an optimiser step): with ``"separate"``,
        the stochastic HPG (abstract SAC) loss of pi_bar and the lifting loss; with ``"pushforward"``, ``hpg_loss``
        = -Q_bar(f(s), g(s, a)), a ~ pi_up, reparameterised. When the diagnostics are pending (g's image over the
        probe actions), they are added as floats-in-tensors under ``"diagnostics/..."`` keys (saturation, pi_bar
        outside g's image, abstract-to-SAC gradient ratio).
        """
        losses = super()._actor_losses(batch)
        if not self.abstract_side:
            return losses
        states, actor_features = losses["_states"], losses["_actor_features"]
        actions_pi, log_prob = losses["_actions"], losses["_log_prob"]
        g_image = self._pending_g_image
        with th.no_grad():
            abstract_states = self.homomorphism.encode_state(states)
        if self.abstract_actor is None:  # pushforward: a_bar = g(s, a), a ~ pi_up
            abstract_actions_pi = self.homomorphism.encode_action(states, actions_pi)
            abstract_q_pi = th.cat(self.abstract_critic(abstract_states, abstract_actions_pi), dim=1)
            losses["hpg_loss"] = -abstract_q_pi.min(dim=1, keepdim=True)[0].mean()
            abstract_side = losses["hpg_loss"]
        else:
            abstract_actions_pi, abstract_log_prob = self._abstract_action_log_prob(
                self.abstract_actor, abstract_states
            )
            abstract_log_prob = abstract_log_prob.reshape(-1, 1)
            abstract_q_pi = th.cat(self.abstract_critic(abstract_states, abstract_actions_pi), dim=1)
            abstract_q_pi = abstract_q_pi.min(dim=1, keepdim=True)[0]
            losses["abstract_actor_loss"] = (self._abstract_ent_coef() * abstract_log_prob - abstract_q_pi).mean()
            with record_function("dhpg/lifting_loss"):
                lifting_loss, abstract_samples = self._lifting_loss_and_samples(states, actor_features, abstract_states)
            losses["lifting_loss"] = lifting_loss
            losses["abstract_entropy"] = -abstract_log_prob.mean().detach()
            abstract_side = self.lifting_coef * lifting_loss
            if g_image is not None:
                losses["diagnostics/abstract_policy_outside_image"] = th.tensor(
                    fraction_outside_image(g_image, abstract_samples.detach())
                )
            if self.abstract_ent_coef_optimizer is not None:
                losses["abstract_ent_coef_loss"] = -(
                    self.log_abstract_ent_coef * (abstract_log_prob.detach() + self.abstract_target_entropy)
                ).mean()
        if g_image is not None:
            ratio, cosine = gradient_norm_ratio(abstract_side, losses["actor_loss"], self.policy.actor_parameters())
            losses["diagnostics/actor_grad_ratio"] = th.tensor(ratio)
            losses["diagnostics/actor_grad_cosine"] = th.tensor(cosine)
            losses["diagnostics/saturated_action_fraction"] = th.tensor(self._saturated_fraction(actions_pi))
        losses["_entropy_term"] = (self._ent_coef() * log_prob).mean()
        return losses

    def _policy_loss(self, losses: dict[str, th.Tensor]) -> th.Tensor:
        """What the actor optimisers minimise, by ``abstract_policy`` and ``hpg_update``."""
        if not self.abstract_side:
            return losses["actor_loss"]
        if self.abstract_actor is None:
            acting = losses["actor_loss"] if self.hpg_update == "sum" else losses["_entropy_term"]
            return acting + losses["hpg_loss"]
        policy_loss = losses["abstract_actor_loss"] + self.lifting_coef * losses["lifting_loss"]
        if self.hpg_update == "sum":
            policy_loss = policy_loss + losses["actor_loss"]
        return policy_loss

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            *self._excluded_homomorphic_save_params(),
            "_pending_g_image",
            "abstract_actor",
            "abstract_actor_target",
            "log_abstract_ent_coef",
            "abstract_ent_coef_optimizer",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        state_dicts = [*state_dicts, *self._homomorphic_state_dicts()]
        if self.abstract_side and self.abstract_policy == "separate":
            state_dicts.append("abstract_actor.optimizer")
        if self.abstract_ent_coef_optimizer is not None:
            state_dicts.append("abstract_ent_coef_optimizer")
            tensors = [*tensors, "log_abstract_ent_coef"]
        return state_dicts, tensors
