"""3D mountain car: the classic mountain car extended along y, with its ground-truth homomorphism.

The surface height ``0.45 sin(3x) + 0.55`` does not depend on ``y``, the reward does not depend on ``y``,
``vy`` or ``ay``, and ``y`` never feeds back into ``x``: translating ``y`` is a symmetry and
``f(x, y, vx, vy) = (x, vx)``, ``g(s, (ax, ay)) = ax`` is an exact MDP homomorphism onto the 2D mountain car
(:func:`true_homomorphism`, :func:`abstract_step_dynamics`).

Decisions (documented in ``envs/README.md``):

- goal: ``height(x) >= height(0.45)`` and ``vx >= 0``; the authors' extra ``vy >= 0`` condition breaks the
  y-symmetry and is off by default (``goal_requires_nonnegative_vy=True`` restores it);
- reward: ``-0.1 · ax²`` per step plus ``100`` on the step that reaches the goal; ``ay`` is *not* penalised
  (as in the authors' code): a penalty on ``ay`` would keep y-translation a symmetry but make the
  reward depend on ``ay``, so ``ay`` would no longer collapse in the abstract MDP;
- actions outside ``[-1, 1]`` are clipped (the reward uses the clipped ``ax``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hpg_envs.common import (
    FrameStack,
    check_episode_steps,
    check_frame_stack,
    frame_stack_metadata,
    pixel_observation_space,
    validate_action,
    validate_image_size,
)

POWER = 0.0015
GRAVITY = 0.0025
MAX_SPEED = 0.07
MIN_X = -1.2
MAX_X = 0.6
Y_LIMIT = 1.2
GOAL_X = 0.45
GOAL_REWARD = 100.0
ACTION_COST = 0.1
START_RANGE = (-0.6, -0.4)
MAX_EPISODE_STEPS = 1000


def surface_height(x: np.ndarray | float) -> np.ndarray | float:
    """Height of the surface, ``0.45 sin(3x) + 0.55`` (constant along y)."""
    return 0.45 * np.sin(3.0 * np.asarray(x)) + 0.55


GOAL_HEIGHT = float(surface_height(GOAL_X))


def step_dynamics(state: np.ndarray, action: np.ndarray) -> np.ndarray:
    """One step of the 3D mountain car, on batched arrays.

    ``vx ← clip(vx + 0.0015 ax - 0.0025 cos 3x, ±0.07)``, ``x ← clip(x + vx, -1.2, 0.6)``, ``vx ← 0`` at the
    left wall when moving left; ``vy ← clip(vy + 0.0015 ay, ±0.07)``, ``y ← clip(y + vy, ±1.2)``, ``vy ← 0``
    at a y wall when moving into it. Actions are clipped to ``[-1, 1]``.

    :param state: ``(..., 4)`` states ``(x, y, vx, vy)``
    :param action: ``(..., 2)`` actions ``(ax, ay)``
    :return: ``(..., 4)`` next states
    """
    state = np.asarray(state, dtype=np.float64)
    action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    x, y, vx, vy = np.moveaxis(state, -1, 0)
    ax, ay = np.moveaxis(action, -1, 0)
    vx = np.clip(vx + POWER * ax - GRAVITY * np.cos(3.0 * x), -MAX_SPEED, MAX_SPEED)
    x = np.clip(x + vx, MIN_X, MAX_X)
    vx = np.where((x <= MIN_X) & (vx < 0.0), 0.0, vx)
    vy = np.clip(vy + POWER * ay, -MAX_SPEED, MAX_SPEED)
    y = np.clip(y + vy, -Y_LIMIT, Y_LIMIT)
    vy = np.where(((y <= -Y_LIMIT) & (vy < 0.0)) | ((y >= Y_LIMIT) & (vy > 0.0)), 0.0, vy)
    return np.stack([x, y, vx, vy], axis=-1)


def goal_reached(state: np.ndarray, require_nonnegative_vy: bool = False) -> np.ndarray:
    """Whether states are at the goal: ``height(x) >= height(0.45)`` and ``vx >= 0`` (and ``vy >= 0`` if asked).

    :param state: ``(..., 4)`` states
    :param require_nonnegative_vy: also require ``vy >= 0`` (the authors' rule; breaks the y-symmetry)
    :return: ``(...)`` bool
    """
    state = np.asarray(state, dtype=np.float64)
    reached = (surface_height(state[..., 0]) >= GOAL_HEIGHT) & (state[..., 2] >= 0.0)
    if require_nonnegative_vy:
        reached = reached & (state[..., 3] >= 0.0)
    return reached


def step_reward(action: np.ndarray, reached_goal: np.ndarray) -> np.ndarray:
    """Reward of a step: ``-0.1 · ax²`` (clipped ``ax``) plus ``100`` if the step reaches the goal.

    :param action: ``(..., 2)`` actions
    :param reached_goal: ``(...)`` bool, the next state is at the goal
    """
    ax = np.clip(np.asarray(action, dtype=np.float64)[..., 0], -1.0, 1.0)
    return -ACTION_COST * ax**2 + GOAL_REWARD * np.asarray(reached_goal, dtype=np.float64)


def true_homomorphism(observation: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ground-truth MDP homomorphism ``(f(s), g_s(a))``: drop ``y``, ``vy`` and ``ay``.

    ``f(x, y, vx, vy) = (x, vx)``, ``g_s(ax, ay) = (ax,)``. Exact for the default goal rule (with
    ``goal_requires_nonnegative_vy=True`` the goal depends on ``vy`` and it is not).

    :param observation: ``(..., 4)`` state observations ``(x, y, vx, vy)``
    :param action: ``(..., 2)`` actions ``(ax, ay)``
    :return: ``(..., 2)`` abstract states ``(x, vx)`` and ``(..., 1)`` abstract actions ``(ax,)``, same dtype
    """
    observation = np.asarray(observation)
    action = np.asarray(action)
    if observation.shape[-1:] != (4,) or action.shape[-1:] != (2,):
        raise ValueError(
            f"expected (..., 4) observations and (..., 2) actions, got {observation.shape}, {action.shape}"
        )
    return observation[..., [0, 2]], action[..., [0]]


def abstract_step_dynamics(abstract_state: np.ndarray, abstract_action: np.ndarray) -> np.ndarray:
    """The abstract MDP's transition (the 2D mountain car): ``(x, vx), (ax,) → (x', vx')``.

    :param abstract_state: ``(..., 2)``
    :param abstract_action: ``(..., 1)``
    """
    abstract_state = np.asarray(abstract_state, dtype=np.float64)
    zeros = np.zeros(abstract_state.shape[:-1])
    state = np.stack([abstract_state[..., 0], zeros, abstract_state[..., 1], zeros], axis=-1)
    action = np.stack([np.asarray(abstract_action, dtype=np.float64)[..., 0], zeros], axis=-1)
    return true_homomorphism(step_dynamics(state, action), action)[0]


def translate_y(state: np.ndarray, shift: float | np.ndarray) -> np.ndarray:
    """The symmetry transform: shift ``y`` by ``shift``, leaving ``x``, ``vx``, ``vy`` unchanged.

    Rewards, goal (default rule) and the x-dynamics are invariant; the y-dynamics commute with it as long as
    the car does not reach a y wall (``|y| = 1.2``). Not clipped: keep ``y + shift`` inside ``[-1.2, 1.2]``.

    :param state: ``(..., 4)`` states
    :param shift: y offset(s)
    """
    shifted = np.array(state, dtype=np.float64, copy=True)
    shifted[..., 1] += shift
    return shifted


class TopDownRenderer:
    """Fast numpy rasteriser of the car seen from above: x to the right, y up, shaded by surface height.

    The static background (height-shaded slope, y grid lines every 0.4, goal region tinted green with a
    line at x = 0.45, walls in dark grey around the ``[-1.2, 0.6] x [-1.2, 1.2]`` box) is drawn once; each
    frame copies it and blends an anti-aliased orange disc (sub-pixel positions stay visible).

    :param height: image height
    :param width: image width
    """

    MARGIN = 0.05
    CAR_RGB = np.array([255.0, 120.0, 0.0])

    def __init__(self, height: int, width: int) -> None:
        self.height = height
        self.width = width
        self._x_range = (MIN_X - self.MARGIN, MAX_X + self.MARGIN)
        self._y_range = (-Y_LIMIT - self.MARGIN, Y_LIMIT + self.MARGIN)
        self._radius = max(1.5, 0.035 * min(height, width))
        self._background = self._draw_background()

    def _pixel_x(self, x: float) -> float:
        return (x - self._x_range[0]) / (self._x_range[1] - self._x_range[0]) * self.width

    def _pixel_y(self, y: float) -> float:
        return (self._y_range[1] - y) / (self._y_range[1] - self._y_range[0]) * self.height

    def _draw_background(self) -> np.ndarray:
        x = self._x_range[0] + (np.arange(self.width) + 0.5) / self.width * (self._x_range[1] - self._x_range[0])
        y = self._y_range[1] - (np.arange(self.height) + 0.5) / self.height * (self._y_range[1] - self._y_range[0])
        height = surface_height(x)
        level = (height - 0.1) / 0.9
        valley, peak = np.array([40.0, 90.0, 70.0]), np.array([215.0, 200.0, 150.0])
        colour = valley + level[:, None] * (peak - valley)
        slope = 1.35 * np.cos(3.0 * x)
        shade = 0.8 + 0.2 * (0.6 * slope + 0.8) / np.sqrt(1.0 + slope**2)
        colour = colour * shade[:, None]
        goal = height >= GOAL_HEIGHT
        colour[goal] = 0.5 * colour[goal] + 0.5 * np.array([60.0, 200.0, 80.0])
        image = np.broadcast_to(colour[None, :, :], (self.height, self.width, 3)).copy()
        for grid_y in np.arange(-Y_LIMIT + 0.4, Y_LIMIT - 0.2, 0.4):
            image[min(int(self._pixel_y(grid_y)), self.height - 1)] *= 0.8
        goal_col = int(self._pixel_x(GOAL_X))
        image[:, min(goal_col, self.width - 1)] = [40.0, 170.0, 60.0]
        outside = (x[None, :] < MIN_X) | (x[None, :] > MAX_X) | (np.abs(y)[:, None] > Y_LIMIT)
        image[outside] = [70.0, 70.0, 70.0]
        return np.clip(image, 0, 255)

    def render(self, x: float, y: float) -> np.ndarray:
        """The frame with the car at ``(x, y)``: ``(height, width, 3)`` uint8."""
        image = self._background.copy()
        centre_col, centre_row = self._pixel_x(x), self._pixel_y(y)
        reach = self._radius + 1.0
        col0, col1 = max(0, int(centre_col - reach)), min(self.width, int(centre_col + reach) + 1)
        row0, row1 = max(0, int(centre_row - reach)), min(self.height, int(centre_row + reach) + 1)
        if col0 < col1 and row0 < row1:
            cols = np.arange(col0, col1) + 0.5
            rows = np.arange(row0, row1) + 0.5
            distance = np.hypot(cols[None, :] - centre_col, rows[:, None] - centre_row)
            coverage = np.clip(self._radius + 0.5 - distance, 0.0, 1.0)[:, :, None]
            window = image[row0:row1, col0:col1]
            image[row0:row1, col0:col1] = (1.0 - coverage) * window + coverage * self.CAR_RGB
        return image.astype(np.uint8)


class MountainCar3DEnv(gym.Env[np.ndarray, np.ndarray]):
    """3D mountain car (ids ``MountainCar3D-v0`` and ``MountainCar3D-pixels-v0``).

    - State ``(x, y, vx, vy)``; action ``(ax, ay)`` in ``[-1, 1]²`` (clipped; wrong shape raises
      ``ValueError``); dynamics :func:`step_dynamics`.
    - Observation: the state as float32 (``pixels=False``), or ``(3 * frame_stack, height, width)`` uint8
      top-down frames, channel-first, oldest first (``pixels=True``; :class:`TopDownRenderer`).
    - Start ``x, y ~ U(-0.6, -0.4)``, zero velocity, from ``self.np_random``.
    - Reward ``-0.1 · ax²`` per step, ``+100`` on reaching the goal (:func:`goal_reached`), which terminates
      the episode; ``max_episode_steps`` (1000) steps → ``truncated=True``; ``gymnasium.make(id,
      max_episode_steps=n)`` sets that limit (:meth:`limit_episode_steps`). ``step()`` after the end of an
      episode raises ``RuntimeError``; so does ``reset()`` after :meth:`close`.
    - ``info``: ``state`` (float64 copy, also for the pixel variant) and ``is_success``.
    - Ground truth: :meth:`true_homomorphism`, :meth:`translate_y` (also module functions).

    :param pixels: pixel observations
    :param height: image height (pixel observations and ``render()``)
    :param width: image width
    :param frame_stack: frames per pixel observation
    :param render_mode: ``None`` or ``"rgb_array"``
    :param max_episode_steps: steps before truncation
    :param goal_requires_nonnegative_vy: the authors' goal rule (also ``vy >= 0``); breaks the y-symmetry
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    true_homomorphism = staticmethod(true_homomorphism)
    translate_y = staticmethod(translate_y)
    abstract_step_dynamics = staticmethod(abstract_step_dynamics)

    def __init__(
        self,
        pixels: bool = False,
        height: int = 84,
        width: int = 84,
        frame_stack: int = 3,
        render_mode: str | None = None,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        goal_requires_nonnegative_vy: bool = False,
    ) -> None:
        validate_image_size(height, width)
        check_frame_stack(frame_stack)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.pixels = bool(pixels)
        self.height = int(height)
        self.width = int(width)
        self.render_mode = render_mode
        self.max_episode_steps = check_episode_steps(max_episode_steps)
        self.goal_requires_nonnegative_vy = bool(goal_requires_nonnegative_vy)
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(2,), dtype=np.float32)
        self._frames: FrameStack | None = None
        if self.pixels:
            self._frames = FrameStack(frame_stack, self.height, self.width)
            self.observation_space = pixel_observation_space(frame_stack, self.height, self.width)
            self.metadata = {**type(self).metadata, **frame_stack_metadata(frame_stack)}
        else:
            self.observation_space = spaces.Box(
                low=np.array([MIN_X, -Y_LIMIT, -MAX_SPEED, -MAX_SPEED], dtype=np.float32),
                high=np.array([MAX_X, Y_LIMIT, MAX_SPEED, MAX_SPEED], dtype=np.float32),
                dtype=np.float32,
            )
        self._renderer: TopDownRenderer | None = None
        self._state = np.zeros(4)
        self._steps = 0
        self._episode_over = True
        self._closed = False

    def limit_episode_steps(self, max_episode_steps: int) -> None:
        """Set ``max_episode_steps`` (``gymnasium.make(id, max_episode_steps=n)`` calls it through
        :class:`~hpg_envs.common.SyncTimeLimit`, since ``gymnasium.make`` keeps that kwarg for its own
        ``TimeLimit``). Applies from the next step on.

        :param max_episode_steps: steps before truncation, an int >= 1
        """
        self.max_episode_steps = check_episode_steps(max_episode_steps)

    @property
    def state(self) -> np.ndarray:
        """Current ``(x, y, vx, vy)`` (float64 copy)."""
        return self._state.copy()

    def set_state(self, state: np.ndarray) -> None:
        """Overwrite the current state (e.g. to test the dynamics); the frame stack is not changed.

        :param state: ``(4,)`` ``(x, y, vx, vy)``
        """
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (4,):
            raise ValueError(f"state must have shape (4,), got {state.shape}")
        self._state = state.copy()

    def frame(self) -> np.ndarray:
        """Render the current state from above: ``(height, width, 3)`` uint8."""
        if self._renderer is None:
            self._renderer = TopDownRenderer(self.height, self.width)
        return self._renderer.render(float(self._state[0]), float(self._state[1]))

    def _observation(self, first: bool) -> np.ndarray:
        if self._frames is None:
            return self._state.astype(np.float32)
        frame = self.frame()
        return self._frames.reset(frame) if first else self._frames.push(frame)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start at ``x, y ~ U(-0.6, -0.4)`` with zero velocity.

        :param seed: seeds ``self.np_random``
        :param options: unused
        :return: first observation and info
        """
        if self._closed:
            raise RuntimeError("the env is closed")
        super().reset(seed=seed)
        x, y = self.np_random.uniform(*START_RANGE, size=2)
        self._state = np.array([x, y, 0.0, 0.0])
        self._steps = 0
        self._episode_over = False
        return self._observation(first=True), {"state": self.state, "is_success": False}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Advance one step.

        :param action: ``(2,)`` ``(ax, ay)`` in ``[-1, 1]`` (clipped otherwise)
        :return: observation, reward, terminated (goal reached), truncated (time limit), info
        """
        if self._episode_over:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() before step()")
        clipped = validate_action(action, self.action_space)
        self._state = step_dynamics(self._state, clipped)
        self._steps += 1
        terminated = bool(goal_reached(self._state, self.goal_requires_nonnegative_vy))
        reward = float(step_reward(clipped, terminated))
        truncated = not terminated and self._steps >= self.max_episode_steps
        self._episode_over = terminated or truncated
        info = {"state": self.state, "is_success": terminated}
        return self._observation(first=False), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The current top-down frame, ``(height, width, 3)`` uint8; ``None`` unless ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; make the env with render_mode='rgb_array'")
            return None
        return self.frame()

    def close(self) -> None:
        """Drop the renderer and end the env (calling it twice is fine; ``reset()`` raises after)."""
        self._closed = True
        self._episode_over = True
        self._renderer = None


__all__ = [
    "GOAL_HEIGHT",
    "MountainCar3DEnv",
    "TopDownRenderer",
    "abstract_step_dynamics",
    "goal_reached",
    "step_dynamics",
    "step_reward",
    "surface_height",
    "translate_y",
    "true_homomorphism",
]
