"""DrQ-v2 (Yarats, Fergus, Lazaric and Pinto, 2021): DDPG-style learning from pixels with augmentation."""

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise, VectorizedActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import get_parameters_by_name, polyak_update
from torch.profiler import record_function

from sb3_hpg.common.noise import LinearNormalActionNoise
from sb3_hpg.common.off_policy import EncodedBatch, EncodedOffPolicyMixin, check_interval
from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples, TrainLogs
from sb3_hpg.drqv2.policies import CnnPolicy, DrQV2Policy, MlpPolicy

#: DrQ-v2's TruncatedNormal keeps its samples this far inside [-1, 1]
_ACTION_BOUND_EPS = 1e-6


def clipped_noisy_action(mean: th.Tensor, std: float, noise_clip: float) -> th.Tensor:
    """
    DrQ-v2's ``TruncatedNormal(mean, std).sample(clip=noise_clip)``: ``mean + clip(std * eps, ±noise_clip)`` with
    eps ~ N(0, 1) drawn from torch's global RNG, clamped to [-1 + 1e-6, 1 - 1e-6] with a straight-through gradient
    (the gradient of the unclamped sum reaches ``mean``).
    """
    noise = th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_()
    noise = (noise * std).clamp(-noise_clip, noise_clip)
    action = mean + noise
    clamped = action.clamp(-1.0 + _ACTION_BOUND_EPS, 1.0 - _ACTION_BOUND_EPS)
    return action - action.detach() + clamped.detach()


class DrQV2(EncodedOffPolicyMixin, TD3):
    """
    DrQ-v2 (Yarats, Fergus, Lazaric and Pinto, "Mastering Visual Continuous Control: Improved Data-Augmented
    Reinforcement Learning", 2021), after its paper and its public code (facebookresearch/drqv2, ``DrQV2Agent``).

    Each gradient step: sample (n-step fields), random shift (pad 4) of o_t and o_{t+n}, s = E(o_t) with gradient,
    s' = E(o_{t+n}) without (the online encoder, as DrQ-v2; ``target_encoder=True``: a Polyak target encoder);
    critic: ``sum_j mse(Q_j(s, a), r + gamma^n min_j Q_targ_j(s', a'))`` with ``a' = mu(s') + clip(sigma eps, ±c)``
    from the online actor (``target_actor=True``: the target actor), one step of the critic and the encoder; every ``policy_delay`` steps the
    actor, ``-min_j Q_j(s, mu(s) + clip(sigma eps, ±c))`` on detached features (the gradient reaches the actor only);
    every ``target_update_interval`` steps Polyak averaging of the target critic and the target actor. sigma is the exploration SD of the
    moment (``LinearNormalActionNoise``: linear(1.0 -> 0.1) over ``exploration_noise_steps``), c =
    ``target_noise_clip``. Both intervals count gradient steps across ``train()`` calls.

    Defaults are DrQ-v2's published ones (``cfgs/config.yaml``, the easy / medium task schedule of its paper):
    learning rate 1e-4, batch 256, n-step 3, tau 0.01, one update every 2 env steps (``train_freq=2``, DrQ-v2's
    ``update_every_steps``) with the actor and the target every update, noise clip 0.3, exploration
    linear(1.0, 0.1, 100000), 2000 uniform random steps (4000 seed frames at action repeat 2), replay 1e6, hidden
    ``[1024, 1024]`` and trunks of 50 (the policy's defaults). The zoo file ``zoo_hyperparams/drqv2.yml`` uses the
    DHPG paper's shared table instead (as the paper ran its baselines); the file's header lists where it differs
    from these defaults.

    :param policy: The policy model to use (``CnnPolicy`` for pixels, ``MlpPolicy`` for states)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate of every Adam optimiser (a schedule of the remaining progress is allowed)
    :param buffer_size: size of the replay buffer
    :param learning_starts: steps of uniformly random actions before learning starts
    :param batch_size: minibatch size of each gradient update
    :param tau: soft update coefficient of the target critic (and target encoder)
    :param gamma: discount factor
    :param train_freq: update the model every ``train_freq`` steps (DrQ-v2's ``update_every_steps``)
    :param gradient_steps: gradient steps after each rollout (-1: as many as environment steps)
    :param action_noise: exploration noise; ``None`` gives :class:`LinearNormalActionNoise` with
        ``exploration_noise_initial`` -> ``exploration_noise_final`` over ``exploration_noise_steps`` steps
    :param replay_buffer_class: a replay buffer returning 1-step and n-step fields
        (default :class:`NStepFrameStackReplayBuffer`, storing each frame once)
    :param replay_buffer_kwargs: keyword arguments of the replay buffer (``n_steps``/``gamma`` come from the algorithm)
    :param optimize_memory_usage: accepted as in SB3, without effect on the default buffer (it stores each frame once)
    :param n_steps: n of the n-step return (1: plain TD)
    :param policy_delay: the actor is updated every this many gradient steps (DrQ-v2: 1)
    :param target_update_interval: the target critic is Polyak-averaged every this many gradient steps (DrQ-v2: 1)
    :param target_policy_noise: SD of the noise of the target and actor-loss actions; ``None`` (DrQ-v2): the
        exploration SD of the moment
    :param target_noise_clip: clip of that noise (DrQ-v2's ``stddev_clip``)
    :param exploration_noise_initial: initial SD of the default exploration noise
    :param exploration_noise_final: final SD of the default exploration noise
    :param exploration_noise_steps: length of the linear SD schedule, in steps of each environment
    :param augment_images: DrQ random-shift augmentation; default on for image observations
    :param augmentation_pad: maximal shift in pixels
    :param target_encoder: ``False`` (DrQ-v2): next observations through the online encoder without gradient;
        ``True``: through a Polyak-averaged target encoder (SAC-AE / DrQ style, HomomorphicTD3's default)
    :param target_actor: ``False`` (DrQ-v2): the target action a' = mu(s') + noise comes from the online actor;
        ``True`` (SB3 TD3, the authors' DHPG): from the Polyak target actor ``actor_target`` (clamped to [-1, 1]).
        ``actor_target`` exists either way (SB3 TD3's surface): averaged on the target schedule, saved and loaded
    :param actor_loss_noise: ``True`` (DrQ-v2): the actor loss reads mu(s) + clip(sigma eps, ±c); ``False`` (SB3
        TD3, the authors): the noiseless mu(s)
    :param uniform_warmup: ``True`` (DrQ-v2, the authors): uniform random actions with no noise added until
        ``learning_starts``; ``False`` (SB3): SB3 adds the exploration noise to the uniform sample (and clips)
    :param delayed_updates_at_first_step: ``False`` (SB3): the actor and the targets are updated at gradient steps
        ``policy_delay``, 2 ``policy_delay``, ...; ``True`` (the authors: ``step % 2 == 0`` from an even first step):
        at steps 1, 1 + ``policy_delay``, ... (and likewise for ``target_update_interval``)
    :param store_unclipped_actions: ``False`` (SB3, default): the replay stores the exploration action clipped to
        [-1, 1], as the env receives it; ``True`` (DrQ-v2's and the authors' deterministic agents, whose replay keeps
        ``mu(s) + noise`` as drawn): the env still receives the clipped action, the replay the unclipped one, so the
        critic also learns Q at actions outside the box (where the env acts as on the box's edge). Warm-up actions
        are in the box either way
    :param mixed_precision: ``None`` (fp32) or ``"bf16"`` (forward passes under bf16 autocast; needs bf16 hardware)
    :param check_finite: stop with a ``NonFiniteError`` naming the first non-finite reward, observation or action
        of the env (at the env step) and the first non-finite loss (at the gradient step); ``False``: train on
    :param stats_window_size: window size of the rollout logging
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: additional arguments of the policy (``net_arch``, ``separate_trunks``, ...)
    :param verbose: verbosity level: 0 none, 1 info, 2 debug
    :param seed: seed of the pseudo random generators
    :param device: device (cpu, cuda, ...) on which the code should be run
    :param _init_setup_model: whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy}
    policy: DrQV2Policy
    #: within a gradient step: (the batch, mu(s')) and the critic's Q(s, a) before its step (None between steps)
    _next_mean_actions_cache: tuple[EncodedBatch, th.Tensor | None] | None = None
    _critic_step_q_values: th.Tensor | None = None

    def __init__(
        self,
        policy: str | type[DrQV2Policy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 2000,
        batch_size: int = 256,
        tau: float = 0.01,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 2,
        gradient_steps: int = 1,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 3,
        policy_delay: int = 1,
        target_update_interval: int = 1,
        target_policy_noise: float | None = None,
        target_noise_clip: float = 0.3,
        exploration_noise_initial: float = 1.0,
        exploration_noise_final: float = 0.1,
        exploration_noise_steps: int = 100_000,
        augment_images: bool | None = None,
        augmentation_pad: int = 4,
        target_encoder: bool = False,
        target_actor: bool = False,
        actor_loss_noise: bool = True,
        uniform_warmup: bool = True,
        delayed_updates_at_first_step: bool = False,
        store_unclipped_actions: bool = False,
        mixed_precision: str | None = None,
        check_finite: bool = True,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        env = self._check_env_spaces(env, verbose, type(self).__name__)
        for name, value in (
            ("exploration_noise_initial", exploration_noise_initial),
            ("exploration_noise_final", exploration_noise_final),
        ):
            if not value >= 0:
                raise ValueError(f"{name} (an SD of the exploration noise) must be >= 0, got {value!r}")
        policy_delay = check_interval("policy_delay", policy_delay)
        self.target_update_interval = check_interval("target_update_interval", target_update_interval)
        if (target_policy_noise is not None and target_policy_noise < 0) or target_noise_clip < 0:
            raise ValueError("target_policy_noise (or None) and target_noise_clip must be >= 0")
        for name, value in [
            ("target_actor", target_actor),
            ("actor_loss_noise", actor_loss_noise),
            ("uniform_warmup", uniform_warmup),
            ("delayed_updates_at_first_step", delayed_updates_at_first_step),
            ("store_unclipped_actions", store_unclipped_actions),
            ("target_encoder", target_encoder),
        ]:
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {value!r}")
        self.target_actor = bool(target_actor)
        self.actor_loss_noise = bool(actor_loss_noise)
        self.uniform_warmup = bool(uniform_warmup)
        self.delayed_updates_at_first_step = bool(delayed_updates_at_first_step)
        self.store_unclipped_actions = bool(store_unclipped_actions)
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
            policy_delay=policy_delay,
            target_policy_noise=0.0 if target_policy_noise is None else target_policy_noise,
            target_noise_clip=target_noise_clip,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self.target_policy_noise = target_policy_noise  # type: ignore[assignment]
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
        if self.action_noise is None and getattr(self, "action_space", None) is not None:
            assert isinstance(self.action_space, spaces.Box)
            self.action_noise = LinearNormalActionNoise(
                mean=np.zeros(self.action_space.shape, dtype=np.float32),
                initial_sigma=exploration_noise_initial,
                final_sigma=exploration_noise_final,
                schedule_steps=exploration_noise_steps,
            )
        if _init_setup_model:
            self._setup_model()

    def _setup_sb3_model(self) -> None:
        # TD3's _setup_model (the target actor is the policy's, Polyak-averaged with the other targets)
        OffPolicyAlgorithm._setup_model(self)
        self._create_aliases()
        self.actor_batch_norm_stats = get_parameters_by_name(self.actor, ["running_"])
        self.actor_batch_norm_stats_target = get_parameters_by_name(self.actor_target, ["running_"])
        self.critic_batch_norm_stats = get_parameters_by_name(self.critic, ["running_"])
        self.critic_batch_norm_stats_target = get_parameters_by_name(self.critic_target, ["running_"])
        if self.target_policy_noise is None and self._exploration_noise_std() is None:
            raise ValueError(
                "target_policy_noise=None uses the SD of the exploration noise, but the action_noise "
                f"{self.action_noise!r} has none that DrQV2 can read (use LinearNormalActionNoise or NormalActionNoise, "
                "or set target_policy_noise)"
            )

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """
        SB3's, except during the warm-up with ``uniform_warmup=True`` (DrQ-v2, the authors): uniform random actions
        with no noise added (SB3 adds the exploration noise to its uniform sample and clips, which at SD 1 puts ~45%
        of the components at the bounds). The noise is still called once per step, so that its schedule counts the
        warm-up steps as DrQ-v2's does. After the warm-up with ``store_unclipped_actions``: the env's action clipped,
        the replay's not.
        """
        if self.uniform_warmup and self.num_timesteps < learning_starts:
            if action_noise is not None:
                action_noise()
            return super()._sample_action(learning_starts, None, n_envs)
        if not self.store_unclipped_actions or self.num_timesteps < learning_starts:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        # store_unclipped_actions: SB3's draw, with the clip applied to the env's action only
        assert self._last_obs is not None, "self._last_obs was not set"
        unscaled_action, _ = self.predict(self._last_obs, deterministic=False)
        buffer_action = self.policy.scale_action(unscaled_action)
        if action_noise is not None:
            buffer_action = buffer_action + action_noise()
        return self.policy.unscale_action(np.clip(buffer_action, -1, 1)), buffer_action

    def _reads_one_step_next_features(self) -> bool:
        return False  # DrQ-v2's losses read o_t and o_{t+n} only

    def _draws_unread_one_step_shift(self) -> bool:
        return False  # DrQ-v2 draws the shifts of o_t and o_{t+n} only

    def _delayed_update_due(self, interval: int) -> bool:
        """Whether this gradient step updates the actor / the targets, every ``interval`` steps: at steps interval,
        2 interval, ... (SB3) or, with ``delayed_updates_at_first_step``, at steps 1, 1 + interval, ... (the authors)."""
        offset = 1 if self.delayed_updates_at_first_step else 0
        return (self._n_updates - offset) % interval == 0

    def _update_learning_rates(self) -> None:
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer, *self._critic_side_optimizers()])

    def _record_train_end(self) -> None:
        noise_std = self._exploration_noise_std()
        if noise_std is not None:
            self.logger.record("train/exploration_noise_std", noise_std)

    def _exploration_noise_std(self) -> float | None:
        """The SD of the exploration noise of the moment (mean over action dimensions)."""
        noise = self.action_noise
        if isinstance(noise, VectorizedActionNoise):
            noise = noise.noises[0]
        if isinstance(noise, LinearNormalActionNoise):
            return float(np.mean(noise.sigma))
        sigma = getattr(noise, "_sigma", None)
        return None if sigma is None else float(np.mean(sigma))

    def _noise_std(self) -> float:
        """sigma of the target and actor-loss actions: ``target_policy_noise``, or the exploration SD (DrQ-v2)."""
        if self.target_policy_noise is not None:
            return float(self.target_policy_noise)
        std = self._exploration_noise_std()
        assert std is not None
        return std

    # ------------------------------------------------------------------ one gradient step

    def _gradient_step(self, data: HomomorphicReplayBufferSamples, logs: TrainLogs) -> None:
        self._n_updates += 1
        batch = self._encode_batch(data)
        self._next_mean_actions_cache = (batch, None)  # mu(s') is computed once in the critic phase
        try:
            with record_function("drqv2/critic_losses"), self._autocast():
                if self._critic_side_losses_first():
                    extra_loss = self._critic_side_losses(batch, None, None, logs)
                    critic_loss, q_values, next_actions = self._critic_loss(batch)
                else:
                    critic_loss, q_values, next_actions = self._critic_loss(batch)
                    extra_loss = self._critic_side_losses(batch, next_actions, q_values, logs)
            self._step_critics(critic_loss if extra_loss is None else critic_loss + extra_loss)
            logs["critic_loss"].append(critic_loss.detach())
            logs["q_value"].append(q_values[0].detach().mean())
            self._critic_step_q_values = q_values[0].detach()
            self._after_critic_step(batch, logs)
        finally:  # the actor steps next (mu(s') of the online actor would change); nothing kept between steps
            self._critic_step_q_values = None
            self._next_mean_actions_cache = None
        if self._delayed_update_due(self.policy_delay):
            with record_function("drqv2/actor_update"):
                self._update_actor(batch, logs)
        if self._delayed_update_due(self.target_update_interval):
            self._polyak_update_targets()
            polyak_update(self.critic_batch_norm_stats, self.critic_batch_norm_stats_target, 1.0)
            polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target, 1.0)

    def _critic_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, tuple[th.Tensor, ...], th.Tensor]:
        """
        The clipped double-Q TD loss ``sum_j mse(Q_j(s, a), r + gamma^k (1 - done) min_j Q_targ_j(s', a'))`` with
        a' = pi(s') + clipped noise from the online actor, its Q values and a' (nothing stepped).
        """
        with th.no_grad():
            next_actions = self._noisy_target_action(self._next_mean_actions(batch))
            next_q = th.cat(self.policy.q_values(self.critic_target, batch.next_features, next_actions), dim=1)
            next_q = next_q.min(dim=1, keepdim=True)[0]
            target_q_values = batch.rewards + (1 - batch.dones) * batch.discounts * next_q
        q_values = self.policy.q_values(self.critic, batch.features, batch.actions)
        return self._td_loss(q_values, target_q_values), q_values, next_actions

    def _noisy_target_action(self, mean: th.Tensor) -> th.Tensor:
        """
        ``mean + clip(sigma eps, ±c)`` (one draw of eps from torch's global RNG) inside the action bounds: DrQ-v2's
        clamp to [-1 + 1e-6, 1 - 1e-6] (online actor), or SB3 TD3's and the authors' clamp to [-1, 1]
        (``target_actor=True``).
        """
        if not self.target_actor:
            return clipped_noisy_action(mean, self._noise_std(), self.target_noise_clip)
        noise = th.empty(mean.shape, dtype=mean.dtype, device=mean.device).normal_()
        return (mean + (noise * self._noise_std()).clamp(-self.target_noise_clip, self.target_noise_clip)).clamp(-1, 1)

    def _next_mean_actions(self, batch: EncodedBatch) -> th.Tensor:
        """
        mu(s') of the target action: the online actor's (DrQ-v2) or, with ``target_actor``, the target actor's.
        Computed once per gradient step (the critic's target and the abstract side's read the same mu(s'): no actor is
        stepped between them); the cache is dropped before the actor update.
        """
        cached = self._next_mean_actions_cache
        if cached is not None and cached[0] is batch and cached[1] is not None:
            return cached[1]
        if self.target_actor:
            features = self.policy.actor_target_features(batch.next_observations, batch.next_features)
            mean = self.policy.actor_target_mean(features)
        else:
            mean = self.policy.actor_mean(self.policy.actor_features(batch.next_observations, batch.next_features))
        if cached is not None and cached[0] is batch:  # inside the critic phase of this batch's gradient step
            self._next_mean_actions_cache = (batch, mean)
        return mean

    def _critic_side_losses(
        self,
        batch: EncodedBatch,
        next_actions: th.Tensor | None,
        q_values: tuple[th.Tensor, ...] | None,
        logs: TrainLogs,
    ) -> th.Tensor | None:
        """
        The losses a subclass steps together with the critic's (``_critic_side_optimizers``); ``None``: none.
        ``next_actions`` and ``q_values`` are ``None`` where ``_critic_side_losses_first()``.
        """
        return None

    def _critic_side_losses_first(self) -> bool:
        """Whether the side losses are computed (their random draws made) before the critic's TD loss."""
        return False

    def _after_critic_step(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """Called after the critic step of each gradient step (subclasses: diagnostics)."""

    def _actor_losses(self, batch: EncodedBatch) -> dict[str, th.Tensor]:
        """
        DrQ-v2's actor loss ``-min_j Q_j(s, a)``, a = mu(s) + clipped noise, on detached features. Keys starting
        with ``_`` are intermediate values for subclasses.
        """
        states = batch.features.detach()
        actor_features = self.policy.actor_features(batch.observations, batch.features)
        actions_pi = self.policy.actor_mean(actor_features)
        if self.actor_loss_noise:
            actions_pi = clipped_noisy_action(actions_pi, self._noise_std(), self.target_noise_clip)
        q_pi = th.cat(self.policy.q_values(self.critic, states, actions_pi), dim=1).min(dim=1, keepdim=True)[0]
        return {"actor_loss": -q_pi.mean(), "_states": states, "_actions": actions_pi}

    def _step_actor(self, loss: th.Tensor) -> None:
        self.actor.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.actor.optimizer.step()

    def _update_actor(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """One step of the actor (the encoder and the critic are not stepped)."""
        with self._autocast(), self._critics_frozen():
            losses = self._actor_losses(batch)
        self._step_actor(losses["actor_loss"])
        logs["actor_loss"].append(losses["actor_loss"].detach())

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *self._excluded_encoded_save_params()]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer"], []
