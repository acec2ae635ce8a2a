"""DrQ (Kostrikov, Yarats and Fergus, 2020): SAC with a critic-trained encoder and image augmentation."""

import math
import numbers
from typing import Any, ClassVar, NamedTuple

import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import FloatSchedule, polyak_update, update_learning_rate
from torch.profiler import record_function

from sb3_hpg.common.augmentation import random_shift
from sb3_hpg.common.off_policy import EncodedBatch, EncodedOffPolicyMixin, check_interval
from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples, TrainLogs
from sb3_hpg.drq.policies import CnnPolicy, DrQPolicy, MlpPolicy, actor_distribution_from_features


def check_ent_coef(value: Any) -> None:
    """``ent_coef`` must be ``"auto"``, ``"auto_<init>"`` with a finite init > 0, or a finite float > 0."""
    message = f"ent_coef must be 'auto', 'auto_<initial value > 0>' or a float > 0, got {value!r}"
    if isinstance(value, str):
        if value == "auto":
            return
        try:
            initial = float(value[5:]) if value.startswith("auto_") else math.nan
        except ValueError:
            initial = math.nan
        if not (math.isfinite(initial) and initial > 0):
            raise ValueError(message)
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (math.isfinite(value) and value > 0):
        raise ValueError(message)


#: the values ``temperature_loss`` takes
TEMPERATURE_LOSSES = ("log_alpha", "alpha")

#: DrQ's tables of defaults (``defaults=``): the arguments left at ``None`` come from one of them.
#: ``"drq"``: DrQ's published settings (its paper's table 1 and code), this class's behaviour before the tables.
#: ``"authors"``: the DHPG authors' SAC agent as released (``agents/sac.py`` with ``cfgs/agent/sac.yaml`` and
#: ``cfgs/config.yaml``), see the class docstring.
DEFAULT_TABLES: dict[str, dict[str, Any]] = {
    "drq": {
        "learning_rate": 1e-3,
        "buffer_size": 100_000,
        "learning_starts": 1000,
        "batch_size": 512,
        "n_steps": 1,
        "ent_coef": "auto_0.1",
        "ent_coef_learning_rate": None,
        "augment_images": None,
        "target_actor": False,
        "critic_loss_scale": 0.5,
        "temperature_loss": "log_alpha",
        "ent_coef_betas": (0.9, 0.999),
        "target_encoder": True,
        "delayed_updates_at_first_step": False,
    },
    "authors": {
        "learning_rate": 1e-4,
        "buffer_size": 1_000_000,
        "learning_starts": 2000,
        "batch_size": 256,
        "n_steps": 3,
        "ent_coef": "auto_0.01",
        "ent_coef_learning_rate": 0.1,
        "augment_images": False,
        "target_actor": False,
        "critic_loss_scale": 1.0,
        "temperature_loss": "alpha",
        "ent_coef_betas": (0.5, 0.999),
        "target_encoder": False,
        "delayed_updates_at_first_step": True,
        "policy_kwargs": {
            "net_arch": [256, 256],
            "log_std_squash": "tanh",
            "log_std_bounds": (-10.0, 2.0),
            "weight_init": "orthogonal",
            "joint_orthogonal_head": True,
        },
    },
}


def check_ent_coef_betas(value: Any) -> tuple[float, float]:
    """``ent_coef_betas``: Adam's (beta1, beta2) of the temperature optimiser, each in [0, 1)."""
    try:
        beta1, beta2 = (float(beta) for beta in value)
    except (TypeError, ValueError):
        raise ValueError(f"ent_coef_betas must be a pair (beta1, beta2) of floats in [0, 1), got {value!r}") from None
    if not (0.0 <= beta1 < 1.0 and 0.0 <= beta2 < 1.0):
        raise ValueError(f"ent_coef_betas must be a pair (beta1, beta2) of floats in [0, 1), got {value!r}")
    return beta1, beta2


def check_drq_options(
    target_actor: Any,
    critic_loss_scale: Any,
    temperature_loss: Any,
    target_encoder: Any,
    delayed_updates_at_first_step: Any = False,
) -> None:
    """Validate DrQ's switches (bad values raise a ``ValueError`` naming the option and its allowed values)."""
    for name, value in (
        ("target_actor", target_actor),
        ("target_encoder", target_encoder),
        ("delayed_updates_at_first_step", delayed_updates_at_first_step),
    ):
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be True or False, got {value!r}")
    if (
        isinstance(critic_loss_scale, bool)
        or not isinstance(critic_loss_scale, numbers.Real)
        or not (math.isfinite(critic_loss_scale) and critic_loss_scale > 0)
    ):
        raise ValueError(f"critic_loss_scale must be a finite float > 0, got {critic_loss_scale!r}")
    if temperature_loss not in TEMPERATURE_LOSSES:
        raise ValueError(f"temperature_loss must be one of {TEMPERATURE_LOSSES}, got {temperature_loss!r}")


class SoftTarget(NamedTuple):
    """
    The soft n-step TD target of a batch and the next action it bootstrapped from.

    :param q_values: r + gamma^k (1 - done) (min_j Q_targ_j(s', a') - alpha log pi(a' | s')), ``(batch, 1)``
    :param next_actions: a' ~ pi(. | s')
    :param next_log_prob: log pi(a' | s'), ``(batch, 1)``
    """

    q_values: th.Tensor
    next_actions: th.Tensor
    next_log_prob: th.Tensor


class DrQ(EncodedOffPolicyMixin, SAC):
    """
    DrQ (Kostrikov, Yarats and Fergus, "Image Augmentation Is All You Need: Regularizing Deep Reinforcement Learning
    from Pixels", ICLR 2021): SAC on pixels with random-shift augmentation (pad 4, replicated border) of every image
    of the batch, one encoder shared by actor and critic and trained by the critic alone (the actor reads its
    features detached), a Polyak-averaged target critic (encoder included), and the soft TD target and Q averaged
    over K and M augmentations (``target_augmentations``, ``q_augmentations``).

    The SAC core of this package: HomomorphicSAC, DBC, DeepMDP and SAC-AE are DrQ plus their losses (one soft TD
    target, one actor-and-temperature step). Each gradient step: sample (1-step and n-step fields), augment, encode
    (o_t with gradient, o_{t+k} through the target encoder); the soft n-step TD loss of the twin critic,
    ``0.5 * sum_j mse(Q_j(s, a), y)`` with ``y = r + gamma^k (1 - done) (min_j Q_targ_j(s', a') - alpha log pi(a'|s'))``
    and a' ~ pi(. | E_targ(o')), plus the subclass's losses, one backward and one step of the critic (and encoder)
    and the subclass's optimisers; every ``policy_delay`` gradient steps the actor and the temperature; every
    ``target_update_interval`` gradient steps Polyak averaging of the target critic and target encoder. Both
    intervals count gradient steps across ``train()`` calls (SB3's SAC counts ``target_update_interval`` inside one
    call, so with ``gradient_steps=1`` it updates its targets every step whatever the setting).

    Defaults are DrQ's published ones (its paper's table 1 and code) where this package has the part: learning rate
    1e-3 (temperature too), batch 512, initial temperature 0.1, target entropy -|A|, actor and targets every 2
    updates, tau 0.01, 1-step targets, K = M = 2 (on images), 1000 random steps, replay 1e5. DrQ's networks (hidden
    ``[1024, 1024]``) are ``policy_kwargs=dict(net_arch=[1024, 1024])``; the policy default is the DHPG paper's
    ``[256, 256]``. The zoo file ``zoo_hyperparams/drq.yml`` uses the DHPG paper's shared table instead (as the paper
    did); README lists the differences.

    Defaults: two tables (``defaults``, :data:`DEFAULT_TABLES`) fill the arguments left at ``None``; an argument given
    always wins. ``"drq"`` (default) is the above. ``"authors"`` is the DHPG authors' SAC agent as released
    (``agents/sac.py``, ``cfgs/agent/sac.yaml``, ``cfgs/config.yaml``), reproduced update for update
    (``benchmarks/check_authors_reference.py --algo drq``): learning rate 1e-4, batch 256, replay 1e6, 2000 random
    steps, 3-step returns, initial temperature 0.01 with learning rate 0.1, actor and targets every 2nd update,
    tau 0.01, ``critic_loss_scale=1`` (``sum_j mse``), ``temperature_loss="alpha"`` with ``ent_coef_betas=(0.5, 0.999)``,
    ``target_encoder=False``, no augmentation (their SAC reads states; on pixels this is their encoder path of
    ``agents/stochastic_hpg.py`` with ``use_aug: false``), ``policy_kwargs`` ``net_arch=[256, 256]``,
    ``log_std_squash="tanh"``, ``log_std_bounds=(-10, 2)``, ``weight_init="orthogonal"`` with
    ``joint_orthogonal_head=True`` (their actor's last layer is one orthogonal ``Linear(256, 2 |A|)``), and
    ``delayed_updates_at_first_step=True`` (their training calls the update from step 2000 on, ``num_seed_frames``
    4000 over ``action_repeat`` 2, and steps the actor, the temperature and the target when ``step % 2 == 0``: at
    the first update, then every 2nd). Their SAC agent has no target actor (their stochastic DHPG has one:
    ``HomomorphicSAC(defaults="authors")`` sets ``target_actor=True`` and ``ent_coef_betas=(0.9, 0.999)``, their
    ``stochastic_hpg.py``'s Adam defaults).

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate of every network optimiser (a schedule of the remaining progress is allowed;
        ``None``: the table's)
    :param buffer_size: size of the replay buffer (``None``: the table's)
    :param learning_starts: steps of uniformly random actions before learning starts (SB3's warm-up: uniform actions,
        no noise unless ``action_noise`` is given; ``None``: the table's)
    :param batch_size: minibatch size of each gradient update (``None``: the table's)
    :param tau: soft update coefficient of the target critic and the target encoder
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (int or ``(n, "step" | "episode")``)
    :param gradient_steps: gradient steps after each rollout (-1: as many as environment steps)
    :param action_noise: optional extra action noise (SAC explores through its stochastic policy)
    :param replay_buffer_class: a replay buffer returning 1-step and n-step fields
        (default :class:`NStepFrameStackReplayBuffer`, storing each frame once)
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (``n_steps``/``gamma`` come from the algorithm)
    :param optimize_memory_usage: accepted as in SB3, without effect on the default buffer (it stores each frame once)
    :param n_steps: n of the n-step return of the critic (1: plain TD, DrQ's; ``None``: the table's)
    :param ent_coef: entropy coefficient alpha (``"auto"``, ``"auto_<init>"`` or a float > 0; ``None``: the table's)
    :param ent_coef_learning_rate: learning rate of the learned temperature; ``None``: the table's (``"drq"``:
        ``learning_rate``)
    :param target_update_interval: the targets are Polyak-averaged every this many gradient steps
    :param policy_delay: the actor and the temperature are updated every this many gradient steps
    :param delayed_updates_at_first_step: ``False`` (SB3's schedule): the actor and temperature at gradient steps
        ``policy_delay``, 2 ``policy_delay``, ..., the targets likewise every ``target_update_interval``; ``True`` (the
        authors': ``step % 2 == 0`` from their even first step 2000): at steps 1, 1 + ``policy_delay``, ... (and
        1, 1 + ``target_update_interval``, ...); ``None``: the table's (``"drq"``: ``False``, ``"authors"``: ``True``)
    :param target_entropy: target entropy (``"auto"``: -|A|)
    :param target_augmentations: K, the TD target is the mean of the targets of K augmentations of o' (images only;
        default: 2 with augmentation, as DrQ, else 1)
    :param q_augmentations: M, the critic loss is the mean of the losses of M augmentations of o (images only;
        default: 2 with augmentation, as DrQ, else 1)
    :param augment_images: DrQ random-shift augmentation; ``None``: the table's (``"drq"``: on for image
        observations; ``"authors"``: off)
    :param augmentation_pad: maximal shift in pixels
    :param target_actor: ``False`` (DrQ's, SAC's): the TD target's a' ~ pi(. | s'); ``True``: a' from a Polyak-averaged
        copy of the actor, ``actor_target`` (averaged with the critic target every ``target_update_interval``; in
        HomomorphicSAC also the lifting loss's actual samples with ``lift_to="abstract"``); ``None``: the table's
    :param critic_loss_scale: the TD loss of the twin critic is ``critic_loss_scale * sum_j mse(Q_j, y)``: 0.5 (DrQ's,
        SB3's) or 1 (the authors'); it sets the weight of the TD loss against the losses stepped with it (the
        subclasses' encoder and abstract-side losses); ``None``: the table's
    :param temperature_loss: ``"log_alpha"`` (SB3's ``-log(alpha) (log pi + target_entropy)``) or ``"alpha"`` (the
        authors' ``alpha (-log pi - target_entropy)``: the same sign, its gradient in log alpha scaled by alpha);
        ``None``: the table's
    :param ent_coef_betas: Adam's betas of the temperature optimiser(s) ((0.9, 0.999); the authors' SAC: (0.5, 0.999));
        ``None``: the table's
    :param target_encoder: ``True`` (DrQ's): the TD target reads a Polyak-averaged target encoder; ``False`` (the
        authors', DrQ-v2's): the next observations go through the online encoder without gradient; ``None``: the
        table's
    :param defaults: the table of the arguments left at ``None``: ``"drq"`` or ``"authors"`` (see above)
    :param mixed_precision: ``None`` (fp32) or ``"bf16"``: the forward passes of each gradient step under bf16
        autocast, weights, losses and optimiser state in fp32 (needs bf16 hardware)
    :param use_sde: not supported
    :param sde_sample_freq: not supported
    :param use_sde_at_warmup: not supported
    :param check_finite: stop with a ``NonFiniteError`` naming the first non-finite reward, observation or action
        of the env (at the env step) and the first non-finite loss (at the gradient step); ``False``: train on
    :param stats_window_size: window size of the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments of the policy
    :param verbose: verbosity level: 0 none, 1 info, 2 debug
    :param seed: seed of the pseudo random generators
    :param device: device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy}
    default_tables: ClassVar[dict[str, dict[str, Any]]] = DEFAULT_TABLES
    policy: DrQPolicy
    #: whether K, M > 1 are allowed (the subclasses' own losses read one augmentation)
    _averages_augmentations: ClassVar[bool] = True

    def __init__(
        self,
        policy: str | type[DrQPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule | None = None,
        buffer_size: int | None = None,
        learning_starts: int | None = None,
        batch_size: int | None = None,
        tau: float = 0.01,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int | None = None,
        ent_coef: str | float | None = None,
        ent_coef_learning_rate: float | Schedule | None = None,
        target_update_interval: int = 2,
        policy_delay: int = 2,
        delayed_updates_at_first_step: bool | None = None,
        target_entropy: str | float = "auto",
        target_augmentations: int | None = None,
        q_augmentations: int | None = None,
        augment_images: bool | None = None,
        augmentation_pad: int = 4,
        mixed_precision: str | None = None,
        check_finite: bool = True,
        target_actor: bool | None = None,
        critic_loss_scale: float | None = None,
        temperature_loss: str | None = None,
        ent_coef_betas: tuple[float, float] | None = None,
        target_encoder: bool | None = None,
        defaults: str = "drq",
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        use_sde_at_warmup: bool = False,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if not isinstance(defaults, str) or defaults not in DEFAULT_TABLES:
            raise ValueError(f"defaults must be one of {tuple(DEFAULT_TABLES)}, got {defaults!r}")
        table = DEFAULT_TABLES[defaults]
        given = dict(
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            n_steps=n_steps,
            ent_coef=ent_coef,
            ent_coef_learning_rate=ent_coef_learning_rate,
            augment_images=augment_images,
            target_actor=target_actor,
            critic_loss_scale=critic_loss_scale,
            temperature_loss=temperature_loss,
            ent_coef_betas=ent_coef_betas,
            target_encoder=target_encoder,
            delayed_updates_at_first_step=delayed_updates_at_first_step,
        )
        resolved = {key: table[key] if value is None else value for key, value in given.items()}
        learning_rate, buffer_size = resolved["learning_rate"], resolved["buffer_size"]
        learning_starts, batch_size, n_steps = resolved["learning_starts"], resolved["batch_size"], resolved["n_steps"]
        ent_coef, ent_coef_learning_rate = resolved["ent_coef"], resolved["ent_coef_learning_rate"]
        augment_images, target_encoder = resolved["augment_images"], resolved["target_encoder"]
        if "policy_kwargs" in table:
            policy_kwargs = {**table["policy_kwargs"], **(policy_kwargs or {})}
        if "defaults" not in self.__dict__:  # a subclass with its own tables has set its own
            self.defaults = defaults
        check_drq_options(
            resolved["target_actor"],
            resolved["critic_loss_scale"],
            resolved["temperature_loss"],
            target_encoder,
            resolved["delayed_updates_at_first_step"],
        )
        self.target_actor = resolved["target_actor"]
        self.delayed_updates_at_first_step = resolved["delayed_updates_at_first_step"]
        self.critic_loss_scale = float(resolved["critic_loss_scale"])
        self.temperature_loss = resolved["temperature_loss"]
        self.ent_coef_betas = check_ent_coef_betas(resolved["ent_coef_betas"])
        #: the authors' tables also follow their agents' order of random draws (DrQ itself draws as theirs): a
        #: reference run can then take the same draws; no other table changes its order
        self._authors_draw_order = self.defaults == "authors"
        name = type(self).__name__
        env = self._check_env_spaces(env, verbose, name)
        if use_sde or use_sde_at_warmup:
            raise ValueError(f"{name} does not support gSDE (use_sde=True)")
        check_ent_coef(ent_coef)
        self.policy_delay = check_interval("policy_delay", policy_delay)
        target_update_interval = check_interval("target_update_interval", target_update_interval)
        self.target_augmentations = (
            None if target_augmentations is None else check_interval("target_augmentations", target_augmentations)
        )
        self.q_augmentations = None if q_augmentations is None else check_interval("q_augmentations", q_augmentations)
        if not self._averages_augmentations and {self.target_augmentations, self.q_augmentations} - {None, 1}:
            raise ValueError(
                f"{name} reads one augmentation of each observation (its own losses use it): target_augmentations and "
                f"q_augmentations must be 1, got {self.target_augmentations} and {self.q_augmentations}"
            )
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            ent_coef=ent_coef,
            target_update_interval=target_update_interval,
            target_entropy=target_entropy,
            use_sde=False,
            sde_sample_freq=sde_sample_freq,
            use_sde_at_warmup=False,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=None if policy_kwargs is None else dict(policy_kwargs),  # SB3's SAC adds use_sde to it
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        # SB3's SAC writes use_sde into policy_kwargs; it is an algorithm option handed to the policy at build time
        # (_algorithm_policy_kwargs), so the stored policy_kwargs stay the user's.
        self.policy_kwargs = {key: value for key, value in self.policy_kwargs.items() if key != "use_sde"}
        self.ent_coef_learning_rate = ent_coef_learning_rate
        self._init_encoded(
            n_steps=n_steps,
            batch_size=batch_size,
            tau=tau,
            augment_images=augment_images,
            augmentation_pad=augmentation_pad,
            mixed_precision=mixed_precision,
            target_encoder=target_encoder,
            check_finite=check_finite,
        )
        if _init_setup_model:
            self._setup_model()

    def _algorithm_policy_kwargs(self) -> dict[str, Any]:
        return {**super()._algorithm_policy_kwargs(), "use_sde": False, "target_actor": self.target_actor}

    def _setup_model(self) -> None:
        super()._setup_model()
        default = 2 if self.augment_images and self._averages_augmentations else 1
        if self.target_augmentations is None:
            self.target_augmentations = default
        if self.q_augmentations is None:
            self.q_augmentations = default
        if (self.target_augmentations, self.q_augmentations) != (1, 1) and not self.augment_images:
            raise ValueError(
                f"target_augmentations={self.target_augmentations} and q_augmentations={self.q_augmentations} average "
                "over augmentations of image observations: they need augment_images (images), else set both to 1"
            )
        lr = self.learning_rate if self.ent_coef_learning_rate is None else self.ent_coef_learning_rate
        self.ent_coef_lr_schedule = lr if callable(lr) else FloatSchedule(lr)
        if self.ent_coef_optimizer is not None and tuple(self.ent_coef_betas) != (0.9, 0.999):
            self.ent_coef_optimizer = th.optim.Adam([self.log_ent_coef], lr=1.0, betas=tuple(self.ent_coef_betas))
        for optimizer in self._temperature_optimizers():
            update_learning_rate(optimizer, self.ent_coef_lr_schedule(1))

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.actor_target = self.policy.actor_target

    # ------------------------------------------------------------------ temperature

    def _ent_coef(self) -> th.Tensor:
        """The current temperature alpha, without gradient."""
        if self.ent_coef_optimizer is not None:
            return th.exp(self.log_ent_coef.detach())
        return self.ent_coef_tensor

    def _temperature_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.ent_coef_optimizer] if self.ent_coef_optimizer is not None else []

    def _actor_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.actor.optimizer]

    def _update_learning_rates(self) -> None:
        self._update_learning_rate([self.critic.optimizer, *self._actor_optimizers(), *self._critic_side_optimizers()])
        for optimizer in self._temperature_optimizers():
            update_learning_rate(optimizer, self.ent_coef_lr_schedule(self._current_progress_remaining))

    # ------------------------------------------------------------------ one gradient step

    def _gradient_step(self, data: HomomorphicReplayBufferSamples, logs: TrainLogs) -> None:
        self._n_updates += 1
        batch = self._encode_batch(data)
        with record_function("drq/critic_losses"), self._autocast():
            self._before_critic_loss(batch, logs)
            critic_loss, q_values, target = self._critic_loss(batch, data)
            extra_loss = self._critic_side_losses(batch, target, q_values, logs)
        self._step_critics(critic_loss if extra_loss is None else critic_loss + extra_loss)
        logs["critic_loss"].append(critic_loss.detach())
        logs["q_value"].append(q_values[0].detach().mean())
        self._after_critic_step(batch, logs)
        if self._delayed_update_due(self.policy_delay):
            with record_function("drq/actor_update"):
                self._update_actors(batch, logs)
        if self._delayed_update_due(self.target_update_interval):
            self._polyak_update_targets()
            polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

    def _delayed_update_due(self, interval: int) -> bool:
        """Whether this gradient step updates the actor and temperature / the targets, every ``interval`` steps: at
        steps interval, 2 interval, ... (SB3) or, with ``delayed_updates_at_first_step``, at steps 1, 1 + interval,
        ... (the authors'). A model saved before the option existed loads with ``False``, the schedule it ran."""
        offset = 1 if getattr(self, "delayed_updates_at_first_step", False) else 0
        return (self._n_updates - offset) % interval == 0

    def _critic_loss(
        self, batch: EncodedBatch, data: HomomorphicReplayBufferSamples | None = None
    ) -> tuple[th.Tensor, tuple[th.Tensor, ...], SoftTarget]:
        """
        The soft TD loss of the twin critic, ``0.5 * sum_j mse(Q_j(s, a), y)`` (mean over M augmentations of o_t when
        ``q_augmentations > 1``), its Q values and its target (nothing stepped).

        :param data: the raw batch, for the extra augmentations of K, M > 1
        """
        target = self._soft_td_target(batch, data)
        q_values = self.policy.q_values(self.critic, batch.features, batch.actions)
        critic_loss = self.critic_loss_scale * self._td_loss(q_values, target.q_values)
        if self.q_augmentations > 1:
            assert data is not None, "q_augmentations > 1 needs the raw batch"
            critic_loss = self._mean_over_q_augmentations(critic_loss, data, target.q_values)
        return critic_loss, q_values, target

    def _soft_td_target(self, batch: EncodedBatch, data: HomomorphicReplayBufferSamples | None = None) -> SoftTarget:
        """
        The soft n-step TD target (no gradient), with a' ~ pi(. | s') sampled from the target encoder's features of
        o_{t+k} (no target actor: SAC has none); with K > 1 the mean of the targets of K augmentations of o_{t+k}.
        """
        with th.no_grad():
            target = self._one_soft_td_target(batch.next_observations, batch.next_features, batch)
            if self.target_augmentations == 1:
                return target
            assert data is not None, "target_augmentations > 1 needs the raw batch"
            total = target.q_values
            for _ in range(self.target_augmentations - 1):
                next_observations = self._in_convolution_layout(
                    random_shift(data.next_observations, self.augmentation_pad)
                )
                next_features = self.policy.critic_target_features(next_observations)
                total = total + self._one_soft_td_target(next_observations, next_features, batch).q_values
            return target._replace(q_values=total / self.target_augmentations)

    def _one_soft_td_target(
        self, next_observations: th.Tensor, next_features: th.Tensor, batch: EncodedBatch
    ) -> SoftTarget:
        policy = self.policy
        if self.actor_target is not None:  # target_actor=True: a' from the Polyak-averaged actor
            actor = self.actor_target
            next_actor_features = policy.actor_target_features(next_observations, next_features)
        else:
            actor = self.actor
            next_actor_features = policy.actor_features(next_observations, next_features)
        mean, log_std = actor_distribution_from_features(actor, next_actor_features)
        next_actions, next_log_prob = actor.action_dist.log_prob_from_params(mean, log_std)
        next_log_prob = next_log_prob.reshape(-1, 1)
        next_q = th.cat(policy.q_values(self.critic_target, next_features, next_actions), dim=1)
        next_q = next_q.min(dim=1, keepdim=True)[0] - self._ent_coef() * next_log_prob
        target_q_values = batch.rewards + (1 - batch.dones) * batch.discounts * next_q
        return SoftTarget(target_q_values, next_actions, next_log_prob)

    def _mean_over_q_augmentations(
        self, critic_loss: th.Tensor, data: HomomorphicReplayBufferSamples, target_q_values: th.Tensor
    ) -> th.Tensor:
        """The critic loss averaged over M augmentations of o_t (the first is the batch's)."""
        total = critic_loss
        for _ in range(self.q_augmentations - 1):
            observations = self._in_convolution_layout(random_shift(data.observations, self.augmentation_pad))
            features = self.policy.critic_features(observations)
            total = total + self.critic_loss_scale * self._td_loss(
                self.policy.q_values(self.critic, features, data.actions), target_q_values
            )
        return total / self.q_augmentations

    def _critic_side_losses(
        self, batch: EncodedBatch, target: SoftTarget, q_values: tuple[th.Tensor, ...], logs: TrainLogs
    ) -> th.Tensor | None:
        """The losses a subclass steps together with the critic's (its models' optimisers:
        ``_critic_side_optimizers``); ``None``: none."""
        return None

    def _before_critic_loss(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """Called before the critic loss of each gradient step (subclasses: losses that draw before the TD target)."""

    def _after_critic_step(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """Called after the critic step of each gradient step (subclasses: diagnostics)."""

    def _actor_losses(self, batch: EncodedBatch) -> dict[str, th.Tensor]:
        """
        The SAC loss of the actor, ``mean(alpha log pi(a|s) - min_j Q_j(s, a))`` with a ~ pi reparameterised on
        detached features, and the temperature loss. Keys starting with ``_`` are intermediate values for
        subclasses (not logged).
        """
        states = batch.features.detach()
        actor_features = self.policy.actor_features(batch.observations, batch.features)
        mean, log_std = actor_distribution_from_features(self.actor, actor_features)
        actions_pi, log_prob = self.actor.action_dist.log_prob_from_params(mean, log_std)
        log_prob = log_prob.reshape(-1, 1)
        q_pi = th.cat(self.policy.q_values(self.critic, states, actions_pi), dim=1).min(dim=1, keepdim=True)[0]
        losses = dict(actor_loss=(self._ent_coef() * log_prob - q_pi).mean(), entropy=-log_prob.mean().detach())
        if self.ent_coef_optimizer is not None:
            if self.temperature_loss == "alpha":  # the authors': the gradient in log alpha is scaled by alpha
                losses["ent_coef_loss"] = (self.log_ent_coef.exp() * (-log_prob.detach() - self.target_entropy)).mean()
            else:
                losses["ent_coef_loss"] = -(self.log_ent_coef * (log_prob.detach() + self.target_entropy)).mean()
        losses.update(_states=states, _actor_features=actor_features, _actions=actions_pi, _log_prob=log_prob)
        return losses

    def _policy_loss(self, losses: dict[str, th.Tensor]) -> th.Tensor:
        """What the actor optimisers minimise."""
        return losses["actor_loss"]

    def _update_actors(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """One step of the actor(s) and of the temperature(s) on one batch."""
        with self._autocast(), self._critics_frozen():
            losses = self._actor_losses(batch)
        temperature_loss = sum(losses[key] for key in ["ent_coef_loss", "abstract_ent_coef_loss"] if key in losses)
        optimizers = [*self._actor_optimizers(), *self._temperature_optimizers()]
        for optimizer in optimizers:
            optimizer.zero_grad(set_to_none=True)
        (self._policy_loss(losses) + temperature_loss).backward()
        for optimizer in optimizers:
            optimizer.step()
        for key, value in losses.items():
            if not key.startswith("_"):
                logs[key.removeprefix("diagnostics/")].append(value.detach())
        logs["ent_coef"].append(self._ent_coef().detach())

    def _reads_one_step_next_features(self) -> bool:
        return False  # DrQ's losses read o_t and o_{t+n} only (subclasses with model losses say otherwise)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *self._excluded_encoded_save_params(), "actor_target"]
