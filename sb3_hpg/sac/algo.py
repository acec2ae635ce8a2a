"""HomomorphicSAC: stochastic Deep Homomorphic Policy Gradient (DHPG) with policy lifting, on DrQ (SAC)."""

import inspect
from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.sac.policies import Actor
from torch.profiler import record_function

from sb3_hpg.common.homomorphism import HomomorphismLosses, fraction_outside_image, gradient_norm_ratio
from sb3_hpg.common.off_policy import (
    AbstractSideOptions,
    CriticLosses,
    EncodedBatch,
    HomomorphicOffPolicyMixin,
    check_keyword_arguments,
)
from sb3_hpg.common.type_aliases import TrainLogs
from sb3_hpg.drq.algo import DrQ, SoftTarget, check_ent_coef
from sb3_hpg.sac.policies import (
    CnnPolicy,
    HomomorphicSACPolicy,
    MlpPolicy,
    actor_distribution_from_features,
    sample_squashed,
)

#: HomomorphicSAC's tables of defaults (``defaults=``): the arguments left at ``None`` come from one of them.
#: ``"paper"``: the paper's table 3 (the schedule, temperature and K = 100 of the authors' configs, tuned for pixels
#: at 1M frames) on this package's update -- not the authors' agent, which is ``"authors"``.
#: ``"states"``: SB3 SAC's settings with K = 10 lifting samples, chosen by measurement on state tasks
#: (``benchmarks/RESULTS.md``, "The defaults a user meets first, chosen on one task and checked on two others");
#: ``ent_coef_learning_rate=None`` there means ``learning_rate``.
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
        "lift_to": "both",
        "lifting_coef": 1.0,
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
        "lift_to": "both",
        "lifting_coef": 1.0,
    },
    # the authors' stochastic DHPG as released (agents/stochastic_hpg.py, cfgs/agent/stochastichpg.yaml,
    # cfgs/config.yaml): see the class docstring
    "authors": {
        "learning_rate": 1e-4,
        "n_steps": 3,
        "ent_coef": "auto_0.01",
        "ent_coef_learning_rate": 0.1,
        "lifting_samples": 100,
        "tau": 0.01,
        "target_update_interval": 2,
        "policy_delay": 2,
        "lift_to": "abstract",
        "lifting_coef": 100.0,
        "lifting_reduction": "mean",
        "abstract_actor_update": "after",
        "target_actor": True,
        "critic_loss_scale": 1.0,
        "temperature_loss": "alpha",
        "ent_coef_betas": (0.9, 0.999),
        "target_encoder": False,
        "augment_images": False,
        "abstract_critic_update": "after",
        "detach_abstract_critic_inputs": True,
        "lax_distance": "authors",
        "model_targets": "n_step",
        "lax_transition_weight": "discount",
        "delayed_updates_at_first_step": True,
        "policy_kwargs": {
            "net_arch": [256, 256],
            "homomorphism_net_arch": [256, 256],
            "abstract_state_dim": 50,
            "log_std_squash": "tanh",
            "log_std_bounds": (-10.0, 2.0),
            "weight_init": "orthogonal",
            "joint_orthogonal_head": True,
            "transition_sigma": "sigmoid",
        },
    },
}

LIFT_TO = ("both", "abstract")
ABSTRACT_POLICIES = ("separate", "pushforward")
HPG_UPDATES = ("sum", "hpg_only")
LIFTING_REDUCTIONS = ("sum", "mean")
ABSTRACT_ACTOR_UPDATES = ("joint", "after")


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
    narrow and most of pi_bar's samples fall outside it; at weight 1 it is a weak extra term on the acting policy.
    Against the exact ablation (``abstract_side=False``, same schedule and fresh seeds) no table of this class has
    shown a gain from the abstract side (``benchmarks/RESULTS.md``, the summary).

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
    table 3 (the authors' configs' settings, on this package's update): ``learning_rate=1e-4``, ``n_steps=3``, initial temperature 0.01 with
    learning rate 0.1, K = 100 lifting samples, tau 0.01, actor and targets every 2nd gradient step. ``"states"``
    (vector observations, by default) is SB3 SAC's settings (``learning_rate=3e-4``, 1-step targets, temperature
    ``"auto"`` at the learning rate, tau 0.005, actor and targets every gradient step) with K = 10 lifting samples:
    the paper's table measured far behind SB3's SAC on state tasks (``benchmarks/RESULTS.md``, "The defaults a user
    meets first, chosen on one task and checked on two others").
    Both: ``buffer_size=1e6``, ``learning_starts=2000``, ``batch_size=256``, one augmentation (K = M = 1).

    ``"authors"`` is the authors' stochastic DHPG **as released** (``agents/stochastic_hpg.py`` with
    ``cfgs/agent/stochastichpg.yaml`` and ``cfgs/config.yaml``), reproduced update for update
    (``benchmarks/check_authors_reference.py --algo hpg_sac``): the paper table's values above plus
    ``lift_to="abstract"`` (their default ``hpg_update_type: double``: the lifting loss moves pi_bar only, so the
    acting policy is SAC plus auxiliary losses: SPEC section 6 lists it as a defect; ``lift_to="both"`` with this
    table is the paper's algorithm 1, its actual samples then from the online actor), ``lifting_coef=100`` with
    ``lifting_reduction="mean"``, ``abstract_actor_update="after"``, ``target_actor=True``, ``critic_loss_scale=1``,
    ``temperature_loss="alpha"`` (Adam betas (0.9, 0.999), their Adam defaults), ``target_encoder=False``,
    ``augment_images=False`` (their default yaml; ``stochastichpg_aug.yaml`` sets ``use_aug: true``: pass
    ``augment_images=True``), ``abstract_critic_update="after"``, ``detach_abstract_critic_inputs=True``,
    ``lax_distance="authors"``, ``model_targets="n_step"``, ``lax_transition_weight="discount"``,
    ``delayed_updates_at_first_step=True`` (their training calls the update from step 2000 on and steps both actors,
    the temperature and the targets when ``step % 2 == 0``: at the first update, then every 2nd), and
    ``policy_kwargs`` ``net_arch=[256, 256]``, ``homomorphism_net_arch=[256, 256]``, ``abstract_state_dim=50``,
    ``log_std_squash="tanh"``, ``log_std_bounds=(-10, 2)``, ``weight_init="orthogonal"`` with
    ``joint_orthogonal_head=True`` (each actor's last layer one orthogonal ``Linear(256, 2 |A|)``, as theirs),
    ``transition_sigma="sigmoid"``. Under this table the random draws follow their order (the homomorphism losses
    before the TD target, the K lifting samples batch-major), so that a reference run takes the same draws.
    ``abstract_side=False`` with it is ``DrQ(defaults="authors", target_actor=True, ent_coef_betas=(0.9, 0.999))``
    bit for bit (their SAC agent, ``DrQ``'s ``"authors"``, has no target actor and Adam beta1 0.5 for alpha).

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
    :param lift_to: which policies the lifting loss updates: ``"both"`` or ``"abstract"`` (``"separate"`` only;
        ``None``: the table's, ``"both"`` paper and states, ``"abstract"`` authors)
    :param lifting_reduction: the lifting loss over abstract action dimensions: ``"sum"`` (default) or ``"mean"`` (the
        authors': ``F.mse_loss`` of the means plus of the SDs, so their weight 100 is 100 / |A_bar| of ours with
        ``"sum"``); ``None``: the table's
    :param abstract_actor_update: ``"joint"`` (default): one backward and one step of both actors and temperatures;
        ``"after"`` (the authors'): pi_bar's loss and the lifting loss are computed and stepped after the acting
        policy's and the temperature's step (pi_bar's entropy term uses the stepped alpha; with ``lift_to="both"``
        the acting policy takes a second Adam step on the lifting loss; the actor-gradient diagnostics are not
        logged); ``None``: the table's
    :param hpg_update: ``"sum"`` (SAC actor loss + the abstract side for the acting policy) or ``"hpg_only"``
        (the abstract side only: lifting, or with ``"pushforward"`` -Q_bar and the entropy term)
    :param lifting_coef: weight of the lifting loss (``"separate"`` only; the paper uses 100, which measured far
        behind weight 1 here; ``None``: the table's, 1 paper and states, 100 authors)
    :param lifting_samples: K, samples per state of each policy in the lifting loss (``"separate"`` only;
        ``None``: the table's, 100 paper / 10 states)
    :param defaults: the table of the arguments left at ``None``: ``"paper"``, ``"states"``, ``"authors"`` or ``"auto"``
        (``"paper"`` for image observations, ``"states"`` otherwise; see above). A table's other entries (DrQ's options,
        the abstract side's, ``policy_kwargs``) fill what is not given
    :param kwargs: the options of the abstract side (:class:`~sb3_hpg.common.off_policy.AbstractSideOptions`:
        ``abstract_side``, ``lax_loss_coef``, ``transition_loss_coef``, ``reward_loss_coef``,
        ``lax_transition_weight``, ``single_critic``, ``detach_abstract_critic_inputs``, ``action_spread_coef``,
        ``action_spread_target``, ``diagnostics_interval``, ``abstract_critic_update`` (``"after"``: implemented here,
        not with ``single_critic``), ``lax_distance``, ``model_targets``) and the arguments of :class:`~sb3_hpg.DrQ` (``tau``,
        ``gamma``, ``train_freq``, ``gradient_steps``, ``target_actor``, ``critic_loss_scale``, ``temperature_loss``,
        ``ent_coef_betas`` (the abstract temperature's too), ``target_encoder``, ``policy_delay`` (both actors, the lifting loss and the
        temperatures), ``target_update_interval`` (these three: the table's when not given),
        ``delayed_updates_at_first_step``, ``target_entropy``, ``augment_images``, ``augmentation_pad``,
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
        lift_to: str | None = None,
        hpg_update: str = "sum",
        lifting_coef: float | None = None,
        lifting_samples: int | None = None,
        lifting_reduction: str | None = None,
        abstract_actor_update: str | None = None,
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
            lift_to=lift_to,
            lifting_coef=lifting_coef,
            lifting_reduction=lifting_reduction,
            abstract_actor_update=abstract_actor_update,
        )
        table = {**{"lifting_reduction": "sum", "abstract_actor_update": "joint"}, **table}
        resolved = {name: table[name] if value is None else value for name, value in given.items()}
        learning_rate, n_steps, ent_coef = resolved["learning_rate"], resolved["n_steps"], resolved["ent_coef"]
        ent_coef_learning_rate, lifting_samples = resolved["ent_coef_learning_rate"], resolved["lifting_samples"]
        lift_to, lifting_coef = resolved["lift_to"], resolved["lifting_coef"]
        lifting_reduction, abstract_actor_update = resolved["lifting_reduction"], resolved["abstract_actor_update"]
        # the rest of the table (DrQ's options, the abstract side's, policy_kwargs) where not given
        self._fill_from_table({name: value for name, value in table.items() if name not in given}, kwargs)
        self.defaults = defaults
        if lifting_reduction not in LIFTING_REDUCTIONS:
            raise ValueError(f"lifting_reduction must be one of {LIFTING_REDUCTIONS}, got {lifting_reduction!r}")
        if abstract_actor_update not in ABSTRACT_ACTOR_UPDATES:
            raise ValueError(
                f"abstract_actor_update must be one of {ABSTRACT_ACTOR_UPDATES}, got {abstract_actor_update!r}"
            )
        if abstract_actor_update == "after" and abstract_policy != "separate":
            raise ValueError(
                "Inconsistent hyper-parameters: abstract_actor_update='after' steps the abstract policy network after "
                "the acting policy; abstract_policy='pushforward' has none (use abstract_actor_update='joint')."
            )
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
        if options.abstract_critic_update == "after" and options.single_critic and options.abstract_side:
            raise ValueError(
                "Inconsistent hyper-parameters: abstract_critic_update='after' steps the abstract critic on its own; "
                "with single_critic=True it is the actual critic (use abstract_critic_update='joint')."
            )
        init_setup_model = kwargs.pop("_init_setup_model", True)
        check_keyword_arguments(type(self).__name__, kwargs, inspect.signature(DrQ.__init__).parameters)
        # the algorithm's own options first: DrQ's __init__ checks them against policy_kwargs
        self.abstract_ent_coef = abstract_ent_coef
        self.abstract_target_entropy = abstract_target_entropy
        self.abstract_policy = abstract_policy
        self.lift_to = lift_to
        self.hpg_update = hpg_update
        self.lifting_coef = float(lifting_coef)
        self.lifting_samples = int(lifting_samples)
        self.lifting_reduction = lifting_reduction
        self.abstract_actor_update = abstract_actor_update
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
        self._pending_homomorphism: tuple[HomomorphismLosses, th.Tensor] | None = None
        self._critic_step_cache: tuple[SoftTarget, th.Tensor] | None = None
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
                [self.log_abstract_ent_coef], lr=self.ent_coef_lr_schedule(1), betas=tuple(self.ent_coef_betas)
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

    def _before_critic_loss(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        # the authors' order of draws: the homomorphism losses (permutation, reward-model sample) before the TD target
        if self.abstract_side and self._authors_draw_order:
            self._pending_homomorphism = self._homomorphism_losses(batch)

    def _take_homomorphism_losses(self, batch: EncodedBatch) -> tuple[HomomorphismLosses, th.Tensor]:
        pending, self._pending_homomorphism = self._pending_homomorphism, None
        return self._homomorphism_losses(batch) if pending is None else pending

    def _critic_side_losses(
        self, batch: EncodedBatch, target: SoftTarget, q_values: tuple[th.Tensor, ...], logs: TrainLogs
    ) -> th.Tensor | None:
        if not self.abstract_side:
            return None
        if self.abstract_critic_update == "after":  # the abstract critic steps on its own after this step
            parts, total = self._take_homomorphism_losses(batch)
            self._log_homomorphism_losses(parts, total, logs)
            self._critic_step_cache = (target, q_values[0].detach())
            return total
        losses = self._abstract_critic_losses(batch, target, q_values)
        self._log_critic_losses(losses, logs)
        return losses.homomorphism + losses.abstract_critic

    def _abstract_td_target(
        self, batch: EncodedBatch, target: SoftTarget, next_abstract_states: th.Tensor
    ) -> th.Tensor:
        """
        The abstract soft n-step target (call without gradient): a_bar' ~ pi_bar_targ(. | f(s')) ("separate"), or
        a_bar' = g(s', a') with the acting policy's a' and entropy bonus ("pushforward": the actual target mapped
        through h).
        """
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
        return batch.rewards + (1 - batch.dones) * batch.discounts * next_abstract_q

    def _abstract_critic_losses(
        self, batch: EncodedBatch, target: SoftTarget, q_values: tuple[th.Tensor, ...]
    ) -> CriticLosses:
        """
        The homomorphism losses and the abstract SAC critic loss, stepped with the critic's
        (``abstract_critic_update="joint"``; the target: :meth:`_abstract_td_target`).
        """
        with th.no_grad():
            next_abstract_states = self.homomorphism.encode_state(batch.next_features)
            target_abstract_q = self._abstract_td_target(batch, target, next_abstract_states)
        homomorphism_losses, homomorphism_loss = self._take_homomorphism_losses(batch)
        current_abstract_q = self._current_abstract_q_values(homomorphism_losses)
        return CriticLosses(
            abstract_critic=self.critic_loss_scale * self._td_loss(current_abstract_q, target_abstract_q),
            homomorphism=homomorphism_loss,
            homomorphism_parts=homomorphism_losses,
            q_values=q_values[0],
            abstract_q_values=current_abstract_q[0],
        )

    def _abstract_critic_step(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """
        ``abstract_critic_update="after"`` (the authors'): one step of Q_bar alone, after the critic-and-homomorphism
        step, on f(s), g(s, a) and f(s') of the stepped f and g, detached (s, s' the features of this batch).
        """
        assert self._critic_step_cache is not None, "the critic step comes first"
        target, q_values = self._critic_step_cache
        self._critic_step_cache = None
        with record_function("dhpg/abstract_critic_step"), self._autocast():
            with th.no_grad():
                states = batch.features.detach()
                abstract_states, abstract_actions = self.homomorphism(states, batch.actions)
                next_abstract_states = self.homomorphism.encode_state(batch.next_features)
                target_abstract_q = self._abstract_td_target(batch, target, next_abstract_states)
            current_abstract_q = self.abstract_critic(abstract_states, abstract_actions)
            loss = self.critic_loss_scale * self._td_loss(current_abstract_q, target_abstract_q)
        optimizer = self.abstract_critic.optimizer
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        error, normalised_error = self._value_equivalence(q_values, current_abstract_q[0].detach())
        logs["abstract_critic_loss"].append(loss.detach())
        logs["value_equivalence_abs_error"].append(error)
        logs["value_equivalence_error"].append(normalised_error)

    def _critic_side_optimizers(self) -> list[th.optim.Optimizer]:
        optimizers = self._homomorphic_optimizers()
        if self.abstract_side and self.abstract_critic_update == "after":  # stepped on its own
            optimizers = [opt for opt in optimizers if opt is not self.abstract_critic.optimizer]
        return optimizers

    def _update_learning_rates(self) -> None:
        super()._update_learning_rates()
        if self.abstract_side and self.abstract_critic_update == "after":
            self._update_learning_rate([self.abstract_critic.optimizer])

    def _after_critic_step(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        if self._diagnostics_due():  # the actor-side diagnostics wait for the next actor update
            self._pending_g_image = self._log_map_diagnostics(batch, logs)
        if self.abstract_side and self.abstract_critic_update == "after":
            self._abstract_critic_step(batch, logs)

    def _update_actors(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        if self.abstract_side and self.abstract_actor_update == "after":
            self._update_actors_in_turn(batch, logs)
        else:
            super()._update_actors(batch, logs)
        if self.abstract_actor is not None:
            logs["abstract_ent_coef"].append(self._abstract_ent_coef().detach())
        self._pending_g_image = None

    def _update_actors_in_turn(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """
        ``abstract_actor_update="after"`` (the authors'): one step of the acting policy and its temperature (DrQ's
        losses), then one step of pi_bar (and of its temperature, and with ``lift_to="both"`` a second step of the
        acting policy) on the abstract SAC loss plus the lifting loss, computed after the first step: pi_bar's
        entropy term uses the stepped alpha.
        """
        with self._autocast(), self._critics_frozen():
            losses = DrQ._actor_losses(self, batch)
        acting = [self.actor.optimizer, *DrQ._temperature_optimizers(self)]
        for optimizer in acting:
            optimizer.zero_grad(set_to_none=True)
        (losses["actor_loss"] + losses.get("ent_coef_loss", 0.0)).backward()
        for optimizer in acting:
            optimizer.step()
        with self._autocast(), self._critics_frozen():
            abstract = self._abstract_side_losses(batch, losses, gradient_diagnostics=False)
        second = [self.abstract_actor.optimizer]
        if self.abstract_ent_coef_optimizer is not None:
            second.append(self.abstract_ent_coef_optimizer)
        if self.lift_to == "both":
            second.append(self.actor.optimizer)
        for optimizer in second:
            optimizer.zero_grad(set_to_none=True)
        loss = abstract["abstract_actor_loss"] + self.lifting_coef * abstract["lifting_loss"]
        (loss + abstract.get("abstract_ent_coef_loss", 0.0)).backward()
        for optimizer in second:
            optimizer.step()
        for key, value in {**losses, **abstract}.items():
            if not key.startswith("_"):
                logs[key.removeprefix("diagnostics/")].append(value.detach())
        logs["ent_coef"].append(self._ent_coef().detach())

    @staticmethod
    def _abstract_action_log_prob(abstract_actor: Actor, abstract_states: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """a_bar ~ pi_bar(. | s_bar) (reparameterised) and its log-probability, from the Gaussian in fp32."""
        mean, log_std = actor_distribution_from_features(abstract_actor, abstract_states)
        return abstract_actor.action_dist.log_prob_from_params(mean, log_std)

    def _lifting_loss(self, states: th.Tensor, actor_features: th.Tensor, abstract_states: th.Tensor) -> th.Tensor:
        """
        Policy-lifting loss (eq. 27): squared differences of the mean and of the SD of g(s, a), a ~ pi_up(. | s),
        and of a_bar ~ pi_bar(. | f(s)), each estimated from K = ``lifting_samples`` samples per state, summed
        (``lifting_reduction="sum"``) or averaged (``"mean"``, the authors') over abstract action dimensions and
        averaged over the batch. The K samples go through g only, in one batch. With ``lift_to="abstract"`` the
        acting policy's samples are detached (only pi_bar learns from it), and drawn from the target actor with
        ``target_actor=True`` (the authors').

        :param states: s (detached), the input of g
        :param actor_features: the acting policy's input (detached shared features, or its own encoder's)
        :param abstract_states: f(s) (detached), the input of pi_bar
        """
        return self._lifting_loss_and_samples(states, actor_features, abstract_states)[0]

    def _lifting_loss_and_samples(
        self,
        states: th.Tensor,
        actor_features: th.Tensor,
        abstract_states: th.Tensor,
        observations: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """:meth:`_lifting_loss` and the K samples of pi_bar it drew, ``(K, batch, abstract_action_dim)``."""
        mean_error, std_error, abstract_actions = self._lifting_loss_terms(
            states, actor_features, abstract_states, observations
        )
        if self.lifting_reduction == "mean":
            return mean_error.mean() + std_error.mean(), abstract_actions
        return (mean_error + std_error).sum(dim=1).mean(), abstract_actions

    def _sample_squashed(self, mean: th.Tensor, log_std: th.Tensor, n_samples: int) -> th.Tensor:
        """K tanh-Gaussian samples per row, ``(K, batch, dim)``; the authors' order of draws (batch-major, their
        repeated observations) under their table, else :func:`sample_squashed`'s."""
        if not self._authors_draw_order:
            return sample_squashed(mean, log_std, n_samples)
        noise = th.randn((mean.shape[0], n_samples, *mean.shape[1:]), device=mean.device, dtype=mean.dtype)
        return th.tanh(mean + log_std.exp() * noise.transpose(0, 1))

    def _lifting_loss_terms(
        self,
        states: th.Tensor,
        actor_features: th.Tensor,
        abstract_states: th.Tensor,
        observations: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        The lifting loss's two terms, squared errors of the means and of the SDs, ``(batch, abstract_action_dim)``
        each, and the K samples of pi_bar they used (see :meth:`_lifting_loss`).
        """
        n_samples = self.lifting_samples
        # lift_to="abstract": the acting side of the loss is a constant (only pi_bar learns): no graph for it
        with th.set_grad_enabled(th.is_grad_enabled() and self.lift_to != "abstract"):
            if self.lift_to == "abstract" and self.actor_target is not None:
                features = self.policy.actor_target_features(observations, actor_features)
                mean, log_std = actor_distribution_from_features(self.actor_target, features)
            else:
                mean, log_std = actor_distribution_from_features(self.actor, actor_features)
            actions = self._sample_squashed(mean, log_std, n_samples)  # (K, B, |A|)
            # (K, B, |A_bar|); g is not trained by this loss (no optimiser of g steps on it): no weight gradient
            lifted = self.homomorphism.encode_action_samples(states, actions, train_parameters=False)
        abstract_mean, abstract_log_std = actor_distribution_from_features(self.abstract_actor, abstract_states)
        abstract_actions = self._sample_squashed(abstract_mean, abstract_log_std, n_samples)
        mean_error = (lifted.mean(dim=0) - abstract_actions.mean(dim=0)).pow(2)
        std_error = (lifted.std(dim=0) - abstract_actions.std(dim=0)).pow(2)
        return mean_error, std_error, abstract_actions

    def _actor_losses(self, batch: EncodedBatch) -> dict[str, th.Tensor]:
        """
        DrQ's SAC loss of the acting policy and temperature loss, plus the abstract side's losses on detached states
        (:meth:`_abstract_side_losses`).
        """
        losses = super()._actor_losses(batch)
        if not self.abstract_side:
            return losses
        losses.update(self._abstract_side_losses(batch, losses))
        return losses

    def _abstract_side_losses(
        self, batch: EncodedBatch, losses: dict[str, th.Tensor], gradient_diagnostics: bool = True
    ) -> dict[str, th.Tensor]:
        """
        The abstract side's losses on detached states (their gradients never reach the encoder, critics, f or g
        through an optimiser step): with ``"separate"``,
        the stochastic HPG (abstract SAC) loss of pi_bar and the lifting loss; with ``"pushforward"``, ``hpg_loss``
        = -Q_bar(f(s), g(s, a)), a ~ pi_up, reparameterised. When the diagnostics are pending (g's image over the
        probe actions), they are added as floats-in-tensors under ``"diagnostics/..."`` keys (saturation, pi_bar
        outside g's image, abstract-to-SAC gradient ratio: not with ``gradient_diagnostics=False``).

        :param losses: DrQ's actor losses of this batch (with the intermediate ``_states``, ... values)
        """
        states, actor_features = losses["_states"], losses["_actor_features"]
        actions_pi, log_prob = losses["_actions"], losses["_log_prob"]
        out: dict[str, th.Tensor] = {}
        g_image = self._pending_g_image
        with th.no_grad():
            abstract_states = self.homomorphism.encode_state(states)
        if self.abstract_actor is None:  # pushforward: a_bar = g(s, a), a ~ pi_up
            abstract_actions_pi = self.homomorphism.encode_action(states, actions_pi)
            abstract_q_pi = th.cat(self.abstract_critic(abstract_states, abstract_actions_pi), dim=1)
            out["hpg_loss"] = -abstract_q_pi.min(dim=1, keepdim=True)[0].mean()
            abstract_side = out["hpg_loss"]
        else:
            abstract_actions_pi, abstract_log_prob = self._abstract_action_log_prob(
                self.abstract_actor, abstract_states
            )
            abstract_log_prob = abstract_log_prob.reshape(-1, 1)
            abstract_q_pi = th.cat(self.abstract_critic(abstract_states, abstract_actions_pi), dim=1)
            abstract_q_pi = abstract_q_pi.min(dim=1, keepdim=True)[0]
            out["abstract_actor_loss"] = (self._abstract_ent_coef() * abstract_log_prob - abstract_q_pi).mean()
            with record_function("dhpg/lifting_loss"):
                lifting_loss, abstract_samples = self._lifting_loss_and_samples(
                    states, actor_features, abstract_states, batch.observations
                )
            out["lifting_loss"] = lifting_loss
            out["abstract_entropy"] = -abstract_log_prob.mean().detach()
            abstract_side = self.lifting_coef * lifting_loss
            if g_image is not None:
                out["diagnostics/abstract_policy_outside_image"] = th.tensor(
                    fraction_outside_image(g_image, abstract_samples.detach())
                )
            if self.abstract_ent_coef_optimizer is not None:
                out["abstract_ent_coef_loss"] = -(
                    self.log_abstract_ent_coef * (abstract_log_prob.detach() + self.abstract_target_entropy)
                ).mean()
        if g_image is not None:
            if gradient_diagnostics:
                ratio, cosine = gradient_norm_ratio(abstract_side, losses["actor_loss"], self.policy.actor_parameters())
                out["diagnostics/actor_grad_ratio"] = th.tensor(ratio)
                out["diagnostics/actor_grad_cosine"] = th.tensor(cosine)
            out["diagnostics/saturated_action_fraction"] = th.tensor(self._saturated_fraction(actions_pi))
        out["_entropy_term"] = (self._ent_coef() * log_prob).mean()
        return out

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
            "_pending_homomorphism",
            "_critic_step_cache",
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
