"""dm_control suite tasks as gymnasium envs, with state or pixel observations (paper app. E conventions)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hpg_envs.common import (
    FrameStack,
    check_action_repeat,
    check_episode_steps,
    check_frame_stack,
    check_seed,
    configure_rendering,
    dm_control_seed,
    frame_stack_metadata,
    import_dm_control_suite,
    make_camera,
    pixel_observation_space,
    validate_action,
    validate_camera_id,
    validate_image_size,
    validate_render_quality,
)

#: dm_control marks "no limit" action bounds with huge numbers (lqr: ±1e10); such dimensions are not rescaled.
UNBOUNDED_ACTION_THRESHOLD = 1e9
#: Domains whose *model* is drawn from the seed at ``suite.load`` (lqr: stiffness and damping): reseeding
#: reloads them. Every other suite task draws only from ``task.random`` in ``initialize_episode``, so
#: reseeding that ``RandomState`` in place reproduces ``suite.load(..., task_kwargs={"random": seed})``
#: (``tests/test_envs_dmc.py`` checks both against raw dm_control).
RELOAD_ON_SEED_DOMAINS = frozenset({"lqr"})
#: Default camera per domain (paper app. E: camera 0, quadruped camera 2).
DEFAULT_CAMERA_IDS: dict[str, int] = {"quadruped": 2}


def valid_dmc_tasks() -> dict[str, tuple[str, ...]]:
    """``{domain: (task, ...)}`` of the installed dm_control suite."""
    suite = import_dm_control_suite()
    tasks: dict[str, tuple[str, ...]] = {}
    for domain, task in suite.ALL_TASKS:
        tasks[domain] = (*tasks.get(domain, ()), task)
    return tasks


def check_dmc_task(domain: str, task: str) -> None:
    """Raise ``ValueError`` listing the valid choices unless (domain, task) is a dm_control suite task.

    :param domain: dm_control domain name
    :param task: dm_control task name
    """
    tasks = valid_dmc_tasks()
    if domain not in tasks:
        raise ValueError(f"unknown dm_control domain {domain!r}; valid domains: {sorted(tasks)}")
    if task not in tasks[domain]:
        raise ValueError(f"unknown task {task!r} for dm_control domain {domain!r}; valid tasks: {list(tasks[domain])}")


class DMCEnv(gym.Env[np.ndarray, np.ndarray]):
    """A dm_control suite task (``suite.load(domain, task, task_kwargs={"random": seed})``) as a gymnasium env.

    - Actions live in ``[-1, 1]^n`` and are rescaled affinely to the task's action spec; actions outside
      ``[-1, 1]`` are clipped, actions of the wrong shape or with NaN/inf raise ``ValueError``. Dimensions
      whose dm_control bounds mean "unbounded" (``|bound| >= 1e9``, only ``lqr``) are passed on unscaled.
    - Each agent step repeats the action ``action_repeat`` times (rewards summed, stopping early if the
      dm_control episode ends) and renders once, after the last repeat.
    - State observations: the observation dict flattened in its key order, float32.
      Pixel observations: ``(3 * frame_stack, height, width)`` uint8, channel-first, oldest frame first;
      after ``reset`` every slot holds the first frame.
    - The dm_control time limit gives ``truncated=True, terminated=False``; an earlier end with
      ``discount == 0`` is a termination. The limit is ``ceil(step_limit / action_repeat)`` agent steps
      (``max_episode_steps``; 500 for every suite task at the default action repeat 2, none for ``lqr``).
      The dm_control time limit (seconds) is the task kwarg ``time_limit`` (``task_kwargs={"time_limit": 10}``;
      ``environment_kwargs={"time_limit": 10}`` is accepted as well and passed on as that task kwarg).
      ``gymnasium.make(id, max_episode_steps=n)`` shortens the episodes to ``n`` agent steps (at most the
      dm_control limit; see :meth:`limit_episode_steps`).
    - ``reset(seed=s)`` gives the episodes of ``suite.load(..., task_kwargs={"random": s})``: it reseeds the
      task's ``RandomState`` in place (lqr, whose model depends on the seed, is reloaded); ``reset()``
      continues the current random stream. Before the first seeded reset the task is seeded from OS entropy.
      Every seed gymnasium accepts (an int >= 0) works (seeds >= 2**32, which ``RandomState`` does not take,
      are passed as their 32-bit words); a refused seed raises before anything changes.
    - ``info["internal_state"]``: the physics state (``physics.get_state()``: qpos, qvel, act).

    :param domain: dm_control domain, e.g. ``"cartpole"``
    :param task: dm_control task, e.g. ``"swingup"``
    :param pixels: pixel observations instead of the state vector
    :param action_repeat: control steps per agent step
    :param height: image height (pixel observations and ``render()``)
    :param width: image width (pixel observations and ``render()``)
    :param camera_id: camera index or name; ``None``: 0, or 2 for quadruped
    :param frame_stack: frames per pixel observation (1 for stacking outside, e.g. ``VecFrameStack``)
    :param render_quality: ``"standard"`` (the model's look), ``"fast"`` (512² shadow map) or
        ``"fastest"`` (no shadows, no multisampling, darker lighting on several tasks); see ``envs/README.md``
        for frames/s and what each changes
    :param render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns an ``(height, width, 3)`` frame)
    :param task_kwargs: extra ``task_kwargs`` for ``suite.load`` (``"random"`` is set by ``reset(seed=...)``)
    :param environment_kwargs: ``environment_kwargs`` for ``suite.load`` (e.g. ``{"n_sub_steps": 2}``); its
        ``"time_limit"`` (seconds) is moved to ``task_kwargs``, where dm_control takes it
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        domain: str,
        task: str,
        pixels: bool = False,
        action_repeat: int = 2,
        height: int = 84,
        width: int = 84,
        camera_id: int | str | None = None,
        frame_stack: int = 3,
        render_quality: str = "standard",
        render_mode: str | None = None,
        task_kwargs: dict[str, Any] | None = None,
        environment_kwargs: dict[str, Any] | None = None,
    ) -> None:
        check_dmc_task(domain, task)
        check_action_repeat(action_repeat)
        validate_image_size(height, width)
        validate_render_quality(render_quality)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        check_frame_stack(frame_stack)
        if task_kwargs is not None and "random" in task_kwargs:
            raise ValueError("task_kwargs must not contain 'random': seed the env with reset(seed=...)")
        task_kwargs, environment_kwargs = _move_time_limit(task_kwargs, environment_kwargs)
        time_limit = (task_kwargs or {}).get("time_limit", 1.0)
        if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float, np.integer, np.floating)):
            raise ValueError(f"time_limit must be a number of seconds > 0 (inf: no limit), got {time_limit!r}")
        if not time_limit > 0:
            raise ValueError(f"time_limit must be a number of seconds > 0 (inf: no limit), got {time_limit!r}")
        self.domain = domain
        self.task = task
        self.pixels = bool(pixels)
        self.action_repeat = int(action_repeat)
        self.height = int(height)
        self.width = int(width)
        self.camera_id: int | str = DEFAULT_CAMERA_IDS.get(domain, 0) if camera_id is None else camera_id
        self.render_quality = render_quality
        self.render_mode = render_mode

        self._task_kwargs = dict(task_kwargs or {})
        self._environment_kwargs = environment_kwargs
        self._camera: Any = None  # created at the first render (creates the OpenGL context)
        self._dm_env: Any = None
        self._load(random=None)
        validate_camera_id(self.physics.model, self.camera_id)

        action_spec = self._dm_env.action_spec()
        low = np.asarray(action_spec.minimum, dtype=np.float64) * np.ones(action_spec.shape)
        high = np.asarray(action_spec.maximum, dtype=np.float64) * np.ones(action_spec.shape)
        self._rescaled = (np.abs(low) < UNBOUNDED_ACTION_THRESHOLD) & (np.abs(high) < UNBOUNDED_ACTION_THRESHOLD)
        self._action_low = low
        self._action_high = high
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=action_spec.shape, dtype=np.float32)

        self._frames: FrameStack | None = None
        if self.pixels:
            self._frames = FrameStack(frame_stack, self.height, self.width)
            self.observation_space = pixel_observation_space(frame_stack, self.height, self.width)
        else:
            size = sum(int(np.prod(spec.shape)) for spec in self._dm_env.observation_spec().values())
            self.observation_space = spaces.Box(low=-np.inf, high=np.inf, shape=(size,), dtype=np.float32)

        control_timestep = float(self._dm_env.control_timestep())
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / (control_timestep * self.action_repeat))}
        if self.pixels:
            self.metadata.update(frame_stack_metadata(frame_stack))
        step_limit = float(getattr(self._dm_env, "_step_limit", math.inf))
        #: Agent steps of the dm_control time limit (``None``: none).
        self._dm_episode_steps: int | None = (
            None if math.isinf(step_limit) else math.ceil(step_limit / self.action_repeat)
        )
        #: Agent steps before truncation (``None``: no limit).
        self.max_episode_steps: int | None = self._dm_episode_steps
        self._steps = 0
        self._episode_over = True
        self._has_frame = False
        self._closed = False

    def _load(self, random: int | None) -> None:
        """(Re)create the dm_control env with ``task_kwargs={"random": random}``.

        Some tasks draw their model from that seed (lqr's stiffness and damping), so reseeding means reloading.
        """
        suite = import_dm_control_suite()
        # The new env is built before the old one is freed: a failure leaves the env as it was
        dm_env = suite.load(
            self.domain,
            self.task,
            task_kwargs={**self._task_kwargs, "random": random},
            environment_kwargs=self._environment_kwargs,
        )
        configure_rendering(dm_env.physics.model, self.render_quality, self.height, self.width)
        if self._dm_env is not None:
            self._camera = None
            self._dm_env.physics.free()
        self._dm_env = dm_env

    @property
    def dm_env(self) -> Any:
        """The wrapped ``dm_control.rl.control.Environment``."""
        return self._dm_env

    @property
    def physics(self) -> Any:
        """The dm_control ``Physics`` of the task."""
        return self._dm_env.physics

    def _render_frame(self) -> np.ndarray:
        if self._camera is None:
            self._camera = make_camera(self.physics, self.height, self.width, self.camera_id)
        return self._camera.render()

    def _observation(self, time_step: Any, first: bool) -> np.ndarray:
        if self._frames is None:
            return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in time_step.observation.values()])
        frame = self._render_frame()
        return self._frames.reset(frame) if first else self._frames.push(frame)

    def _info(self) -> dict[str, Any]:
        return {"internal_state": self.physics.get_state()}

    def limit_episode_steps(self, max_episode_steps: int) -> None:
        """Truncate episodes after ``max_episode_steps`` agent steps (``gymnasium.make(id, max_episode_steps=n)``
        calls it through :class:`~hpg_envs.common.SyncTimeLimit`). Applies from the next step on.

        :param max_episode_steps: agent steps, at most the dm_control time limit's
        :raises ValueError: not an int >= 1, or longer than the dm_control time limit
        """
        steps = check_episode_steps(max_episode_steps)
        if self._dm_episode_steps is not None and steps > self._dm_episode_steps:
            raise ValueError(
                f"max_episode_steps={steps} is longer than the episodes of dm_control's time limit "
                f"({self._dm_episode_steps} agent steps at action_repeat={self.action_repeat}); lengthen that "
                "limit with task_kwargs={'time_limit': seconds}"
            )
        self.max_episode_steps = steps

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode.

        :param seed: reseeds the task (and ``self.np_random``); ``None`` continues the random stream
        :param options: unused
        :return: first observation and info
        """
        if self._closed:
            raise RuntimeError("the env is closed")
        check_seed(seed)  # before anything changes
        if seed is not None:
            if self.domain in RELOAD_ON_SEED_DOMAINS:
                self._load(random=dm_control_seed(seed))
            else:
                self._dm_env.task.random.seed(dm_control_seed(seed))
        super().reset(seed=seed)
        time_step = self._dm_env.reset()
        self._steps = 0
        self._episode_over = False
        observation = self._observation(time_step, first=True)
        self._has_frame = self.pixels
        return observation, self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply ``action`` for ``action_repeat`` control steps.

        :param action: array of shape ``action_space.shape``, in ``[-1, 1]`` (clipped otherwise)
        :return: observation, summed reward, terminated, truncated, info
        """
        if self._episode_over:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() before step()")
        unit_action = validate_action(action, self.action_space)
        scaled = self._action_low + (unit_action + 1.0) * 0.5 * (self._action_high - self._action_low)
        dm_action = np.where(self._rescaled, scaled, unit_action)
        reward = 0.0
        for _ in range(self.action_repeat):
            time_step = self._dm_env.step(dm_action)
            reward += float(time_step.reward or 0.0)
            if time_step.last():
                break
        self._steps += 1
        terminated = bool(time_step.last() and float(time_step.discount) == 0.0)
        out_of_steps = self.max_episode_steps is not None and self._steps >= self.max_episode_steps
        truncated = bool((time_step.last() or out_of_steps) and not terminated)
        self._episode_over = terminated or truncated
        return self._observation(time_step, first=False), reward, terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The current frame, ``(height, width, 3)`` uint8, from ``camera_id``; ``None`` unless ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._frames is not None and self._has_frame:
            return self._frames.newest()
        return self._render_frame()

    def close(self) -> None:
        """Free the physics and its rendering context (calling it twice is fine; the env is unusable after)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._episode_over = True
        self._has_frame = False
        self._camera = None
        self._dm_env.physics.free()


def _move_time_limit(
    task_kwargs: dict[str, Any] | None, environment_kwargs: dict[str, Any] | None
) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """Move ``environment_kwargs["time_limit"]`` to ``task_kwargs`` (dm_control's suite takes it as a task kwarg and
    would raise ``TypeError`` on it in ``environment_kwargs``).

    :return: the new task_kwargs and environment_kwargs (the given dicts are not modified)
    """
    if environment_kwargs is None or "time_limit" not in environment_kwargs:
        return task_kwargs, environment_kwargs
    if task_kwargs is not None and "time_limit" in task_kwargs:
        raise ValueError(
            "time_limit is given twice, in task_kwargs and in environment_kwargs: give it once "
            "(dm_control takes it as a task kwarg)"
        )
    environment_kwargs = dict(environment_kwargs)
    time_limit = environment_kwargs.pop("time_limit")
    return {**(task_kwargs or {}), "time_limit": time_limit}, environment_kwargs
