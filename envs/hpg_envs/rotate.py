"""Rotate Suite: rotate a 3D object on a ball joint to the identity orientation, from pixels.

Reimplemented from the description of the authors' ``rotate_suite``, without its defects:
the reward compares images in float arithmetic (not uint8 subtraction), uses the frame that follows the
action, and the episode's shape and colour come from the env's seeded ``np_random``.

Orientations are rotation matrices ``R`` (object frame → world frame) or MuJoCo quaternions ``(w, x, y, z)``.
An orientation ``R`` renders exactly like the goal iff ``R`` is in the object's symmetry group ``G``
(``R · shape = shape``); :meth:`RotateEnv.symmetry_group` returns (a discretisation of) ``G``.
"""

from __future__ import annotations

import itertools
import math
import string
from importlib import resources
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hpg_envs.common import (
    FrameStack,
    check_action_repeat,
    check_episode_steps,
    check_frame_stack,
    configure_rendering,
    frame_stack_metadata,
    import_dm_control_suite,
    make_camera,
    pixel_observation_space,
    validate_action,
    validate_image_size,
    validate_render_quality,
)
from hpg_envs.registration import ROTATE_LEVELS, ROTATE_OBJECTS

#: MuJoCo geom sizes of the easy level: box half-side; cylinder/capsule (radius, half-length); ellipsoid semi-axes.
DEFAULT_SIZES: dict[str, tuple[float, ...]] = {
    "box": (0.25, 0.25, 0.25),
    "cylinder": (0.2, 0.3),
    "capsule": (0.2, 0.3),
    "ellipsoid": (0.25, 0.25, 0.5),
}
#: Object colour of the easy and medium levels (dm_control's "self" colour).
DEFAULT_RGBA: tuple[float, float, float, float] = (0.7, 0.5, 0.3, 1.0)
#: Hard level: each RGB channel ~ U(low, high) (kept away from black so the object stays visible).
HARD_COLOUR_RANGE: tuple[float, float] = (0.2, 1.0)
#: Tessellation of round primitives: 48 slices keep symmetric orientations within a mean pixel
#: difference of ~0.03 of the goal image (MuJoCo's default 28 slices: ~0.15).
NUM_SLICES = 48
NUM_STACKS = 24
TIMESTEP = 0.01
EPISODE_CONTROL_STEPS = 2000
REWARD_SCALE = 0.1
CAMERA_NAME = "fixed"
AXISYMMETRIC_OBJECTS = ("cylinder", "capsule", "ellipsoid")

_ROTATE_XML = string.Template(resources.files("hpg_envs").joinpath("assets/rotate.xml").read_text())


def sample_object_size(object_name: str, rng: np.random.Generator) -> tuple[float, ...]:
    """Draw a medium/hard-level geom size.

    box half-side ~ U(0.15, 0.30); cylinder/capsule radius ~ U(0.15, 0.25), half-length ~ U(0.25, 0.45);
    ellipsoid x1 = x2 ~ U(0.2, 0.3), x3 ~ U(0.4, 0.6).

    :param object_name: one of ``ROTATE_OBJECTS``
    :param rng: random generator
    :return: MuJoCo geom size
    """
    if object_name == "box":
        half_side = float(rng.uniform(0.15, 0.30))
        return (half_side, half_side, half_side)
    if object_name in ("cylinder", "capsule"):
        return (float(rng.uniform(0.15, 0.25)), float(rng.uniform(0.25, 0.45)))
    if object_name == "ellipsoid":
        equatorial = float(rng.uniform(0.2, 0.3))
        return (equatorial, equatorial, float(rng.uniform(0.4, 0.6)))
    raise ValueError(f"object_name must be one of {ROTATE_OBJECTS}, got {object_name!r}")


def rotation_about_z(angle: float) -> np.ndarray:
    """The rotation matrix ``Rz(angle)``.

    :param angle: radians
    """
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Half-turn about the x axis: maps the z axis to -z (the "flip" of an axisymmetric object).
HALF_TURN_X = np.diag([1.0, -1.0, -1.0])


def cube_rotations() -> np.ndarray:
    """The 24 proper rotations of the cube (signed permutation matrices with determinant +1), identity first.

    :return: ``(24, 3, 3)`` rotation matrices
    """
    rotations = []
    for permutation in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            matrix = np.zeros((3, 3))
            matrix[np.arange(3), permutation] = signs
            if np.linalg.det(matrix) > 0:
                rotations.append(matrix)
    return np.stack(rotations)


def axisymmetric_rotations(num_angles: int) -> np.ndarray:
    """Discretised symmetry group of a body symmetric about its z axis with a mirror-symmetric middle plane.

    The group is ``{Rz(θ)} union {Rz(θ) · Rx(π)}``: any rotation about the axis (SO(2)) and the half-turn flip
    that swaps the two ends. Returned: ``Rz(2πk/n)`` then ``Rz(2πk/n) · Rx(π)`` for ``k = 0..n-1``.

    :param num_angles: ``n``, angles per coset
    :return: ``(2 * num_angles, 3, 3)`` rotation matrices, identity first
    """
    if num_angles < 1:
        raise ValueError(f"num_angles must be >= 1, got {num_angles}")
    turns = [rotation_about_z(2.0 * math.pi * k / num_angles) for k in range(num_angles)]
    return np.stack(turns + [turn @ HALF_TURN_X for turn in turns])


def object_symmetry_group(object_name: str, num_angles: int = 8) -> np.ndarray:
    """Rotations ``g`` with ``g · shape = shape`` for a Rotate Suite object.

    :param object_name: one of ``ROTATE_OBJECTS``
    :param num_angles: for the axisymmetric objects, the SO(2) discretisation (ignored for the box)
    :return: box: all 24 cube rotations; cylinder/capsule/ellipsoid: ``2 * num_angles`` elements of
        ``{Rz(θ)} union {Rz(θ) · Rx(π)}`` (see :func:`axisymmetric_rotations`)
    """
    if object_name == "box":
        return cube_rotations()
    if object_name in AXISYMMETRIC_OBJECTS:
        return axisymmetric_rotations(num_angles)
    raise ValueError(f"object_name must be one of {ROTATE_OBJECTS}, got {object_name!r}")


def sample_object_symmetry(object_name: str, rng: np.random.Generator) -> np.ndarray:
    """Draw one element of the object's symmetry group uniformly.

    :param object_name: one of ``ROTATE_OBJECTS``
    :param rng: random generator
    :return: ``(3, 3)`` rotation matrix
    """
    if object_name == "box":
        return cube_rotations()[int(rng.integers(24))]
    if object_name in AXISYMMETRIC_OBJECTS:
        turn = rotation_about_z(float(rng.uniform(0.0, 2.0 * math.pi)))
        return turn @ HALF_TURN_X if rng.random() < 0.5 else turn
    raise ValueError(f"object_name must be one of {ROTATE_OBJECTS}, got {object_name!r}")


def rotation_angle(matrix: np.ndarray) -> np.ndarray:
    """Rotation angle(s) in ``[0, π]`` of rotation matrices ``(..., 3, 3)``."""
    trace = np.trace(matrix, axis1=-2, axis2=-1)
    return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))


def symmetric_goal_distance(object_name: str, matrix: np.ndarray) -> float:
    """Geodesic angle (radians) from orientation ``matrix`` to the nearest orientation that looks like the goal.

    Box: ``min_g angle(R gᵀ)`` over the 24 cube rotations. Axisymmetric objects: the angle between the
    object's axis ``R e_z`` and ``±e_z``, ``arccos |R₂₂|`` (the distance from ``R`` to ``{Rz(θ)} union {Rz(θ)Rx(π)}``).

    :param object_name: one of ``ROTATE_OBJECTS``
    :param matrix: ``(3, 3)`` orientation
    """
    if object_name == "box":
        return float(np.min(rotation_angle(matrix @ np.transpose(cube_rotations(), (0, 2, 1)))))
    return float(math.acos(min(1.0, abs(float(matrix[2, 2])))))


def quaternion_to_matrix(quaternion: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion ``(w, x, y, z)`` → ``(3, 3)`` rotation matrix."""
    import mujoco

    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, np.asarray(quaternion, dtype=np.float64) / np.linalg.norm(quaternion))
    return matrix.reshape(3, 3)


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation matrix → unit MuJoCo quaternion ``(w, x, y, z)`` with ``w >= 0``."""
    import mujoco

    quaternion = np.zeros(4)
    mujoco.mju_mat2Quat(quaternion, np.asarray(matrix, dtype=np.float64).ravel())
    return quaternion if quaternion[0] >= 0 else -quaternion


def random_quaternion(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed (Haar) random orientation as a unit quaternion ``(w, x, y, z)``, ``w >= 0``."""
    quaternion = rng.standard_normal(4)
    while np.linalg.norm(quaternion) < 1e-8:  # pragma: no cover - probability zero
        quaternion = rng.standard_normal(4)
    quaternion /= np.linalg.norm(quaternion)
    return quaternion if quaternion[0] >= 0 else -quaternion


def pixel_distance(image: np.ndarray, goal_image: np.ndarray) -> float:
    """Mean absolute difference of two uint8 images, in signed arithmetic (in ``[0, 255]``).

    :param image: ``(H, W, 3)`` uint8
    :param goal_image: ``(H, W, 3)`` uint8
    """
    return float(np.mean(np.abs(image.astype(np.int16) - goal_image.astype(np.int16))))


def rotate_reward(image: np.ndarray, goal_image: np.ndarray) -> float:
    """The Rotate Suite reward ``-tanh(0.1 · d)``, ``d = pixel_distance(image, goal_image)``; in ``(-1, 0]``."""
    return -math.tanh(REWARD_SCALE * pixel_distance(image, goal_image))


def _xml_vector(values: tuple[float, ...]) -> str:
    return " ".join(repr(float(v)) for v in values)


def rotate_scene_xml(object_name: str, size: tuple[float, ...], rgba: tuple[float, ...]) -> str:
    """The MJCF of the Rotate Suite scene for one object shape and colour.

    :param object_name: one of ``ROTATE_OBJECTS`` (the MuJoCo geom type)
    :param size: MuJoCo geom size
    :param rgba: object colour
    """
    return _ROTATE_XML.substitute(
        geom_type=object_name,
        geom_size=_xml_vector(size),
        rgba=_xml_vector(rgba),
        num_slices=NUM_SLICES,
        num_stacks=NUM_STACKS,
    )


class RotateEnv(gym.Env[np.ndarray, np.ndarray]):
    """Rotate a 3D object to the identity orientation, from pixels (ids ``Rotate-{object}-{level}-v0``).

    - Object on a ball joint at (0, 0, 1), centre of mass at the pivot, zero gravity, contacts off,
      joint damping 0.05, timestep 0.01 s, mass 1; 2x2 grid floor, a light above; camera at (0, -1.5, 2)
      looking at the object.
    - Action: 3-d in ``[-1, 1]`` (clipped; wrong shape raises ``ValueError``): torques ``0.1 · a`` N·m about
      the world x, y, z axes, held for ``action_repeat`` control steps.
    - Observation: ``(3 * frame_stack, height, width)`` uint8, channel-first, oldest frame first; after
      ``reset`` every slot holds the first frame.
    - Reward per agent step: ``-tanh(0.1 · d)``, ``d`` = mean absolute pixel difference (float arithmetic)
      between the frame rendered after the action and the goal image (the same object at the identity
      orientation). One render per agent step; in ``(-1, 0]``, ``~0`` at the goal and at every symmetric
      orientation.
    - Episodes: random (Haar) start orientation, zero velocity; ``2000`` control steps (``1000`` agent steps
      at ``action_repeat=2``), then ``truncated=True``; never terminated. ``gymnasium.make(id,
      max_episode_steps=n)`` shortens them to ``n`` agent steps (:meth:`limit_episode_steps`).
    - Levels: ``easy`` fixed shape and colour; ``medium`` shape redrawn each episode
      (:func:`sample_object_size`); ``hard`` shape and colour (RGB ~ U(0.2, 1)) redrawn. Everything random
      comes from ``self.np_random`` (seeded by ``reset(seed=...)``).
    - ``info``: ``internal_state`` (qpos quaternion and body-frame angular velocity), ``goal_distance``
      (radians to the nearest goal-looking orientation), ``pixel_distance`` (``d``).

    :param object_name: ``"box"``, ``"cylinder"``, ``"capsule"`` or ``"ellipsoid"``
    :param level: ``"easy"``, ``"medium"`` or ``"hard"``
    :param action_repeat: control steps per agent step
    :param height: image height
    :param width: image width
    :param frame_stack: frames per observation
    :param render_quality: ``"standard"``, ``"fast"`` or ``"fastest"`` (see ``hpg_envs.common``; ``"fastest"``
        also darkens the scene)
    :param render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the newest frame)
    :param episode_control_steps: control steps per episode
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        object_name: str = "box",
        level: str = "easy",
        action_repeat: int = 2,
        height: int = 84,
        width: int = 84,
        frame_stack: int = 3,
        render_quality: str = "standard",
        render_mode: str | None = None,
        episode_control_steps: int = EPISODE_CONTROL_STEPS,
    ) -> None:
        if object_name not in ROTATE_OBJECTS:
            raise ValueError(f"object_name must be one of {ROTATE_OBJECTS}, got {object_name!r}")
        if level not in ROTATE_LEVELS:
            raise ValueError(f"level must be one of {ROTATE_LEVELS}, got {level!r}")
        check_action_repeat(action_repeat)
        check_frame_stack(frame_stack)
        validate_image_size(height, width)
        validate_render_quality(render_quality)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if (
            isinstance(episode_control_steps, bool)
            or not isinstance(episode_control_steps, (int, np.integer))
            or episode_control_steps < 1
        ):
            raise ValueError(f"episode_control_steps must be an int >= 1, got {episode_control_steps!r}")
        import_dm_control_suite()  # fails early, naming the fix, when no OpenGL backend loads
        from dm_control import mujoco as dm_mujoco
        from dm_control.suite import common as suite_common

        self.object_name = object_name
        self.level = level
        self.action_repeat = int(action_repeat)
        self.height = int(height)
        self.width = int(width)
        self.render_quality = render_quality
        self.render_mode = render_mode
        self.episode_control_steps = int(episode_control_steps)
        #: Agent steps per episode.
        self.max_episode_steps = math.ceil(self.episode_control_steps / self.action_repeat)
        self.metadata = {
            **type(self).metadata,
            "render_fps": round(1.0 / (TIMESTEP * self.action_repeat)),
            **frame_stack_metadata(frame_stack),
        }

        self._assets = suite_common.ASSETS
        self.object_size: tuple[float, ...] = DEFAULT_SIZES[object_name]
        self.object_rgba: tuple[float, ...] = DEFAULT_RGBA
        self._physics = dm_mujoco.Physics.from_xml_string(
            rotate_scene_xml(object_name, self.object_size, self.object_rgba), assets=self._assets
        )
        configure_rendering(self._physics.model, render_quality, self.height, self.width)
        self._camera: Any = None
        self._geom_id = self._physics.model.name2id("object", "geom")
        self._body_id = self._physics.model.name2id("object", "body")

        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(3,), dtype=np.float32)
        self.observation_space = pixel_observation_space(frame_stack, self.height, self.width)
        self._frames = FrameStack(frame_stack, self.height, self.width)
        self._goal_frame = np.zeros((self.height, self.width, 3), dtype=np.uint8)
        self._control_steps = 0
        self._steps = 0
        self._episode_over = True
        self._has_frame = False
        self._closed = False

    def limit_episode_steps(self, max_episode_steps: int) -> None:
        """Truncate episodes after ``max_episode_steps`` agent steps (``gymnasium.make(id, max_episode_steps=n)``
        calls it through :class:`~hpg_envs.common.SyncTimeLimit`). Applies from the next step on.

        :param max_episode_steps: agent steps, at most ``ceil(episode_control_steps / action_repeat)``
        :raises ValueError: not an int >= 1, or longer than the episodes of ``episode_control_steps``
        """
        steps = check_episode_steps(max_episode_steps)
        own = math.ceil(self.episode_control_steps / self.action_repeat)
        if steps > own:
            raise ValueError(
                f"max_episode_steps={steps} is longer than the episodes of episode_control_steps="
                f"{self.episode_control_steps} ({own} agent steps at action_repeat={self.action_repeat}); "
                "lengthen them with the episode_control_steps kwarg"
            )
        self.max_episode_steps = steps

    # ------------------------------------------------------------------ physics / rendering helpers
    @property
    def physics(self) -> Any:
        """The dm_control ``Physics`` of the scene."""
        return self._physics

    def _render(self) -> np.ndarray:
        if self._camera is None:
            self._camera = make_camera(self._physics, self.height, self.width, CAMERA_NAME)
        return self._camera.render()

    def _set_shape(self, size: tuple[float, ...], rgba: tuple[float, ...]) -> None:
        """Resize and recolour the object in place, with the mass properties MuJoCo computes for that shape."""
        model = self._physics.model
        if size != self.object_size:
            import mujoco

            compiled = mujoco.MjModel.from_xml_string(rotate_scene_xml(self.object_name, size, rgba), self._assets)
            for field in ("geom_size", "geom_rbound", "geom_aabb"):
                getattr(model, field)[self._geom_id] = getattr(compiled, field)[self._geom_id]
            for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
                getattr(model, field)[self._body_id] = getattr(compiled, field)[self._body_id]
            mujoco.mj_setConst(model.ptr, self._physics.data.ptr)
        model.geom_rgba[self._geom_id] = rgba
        self.object_size = tuple(float(v) for v in size)
        self.object_rgba = tuple(float(v) for v in rgba)

    def set_orientation(self, orientation: np.ndarray, angular_velocity: np.ndarray | None = None) -> None:
        """Put the object in a given orientation (and body-frame angular velocity, default zero).

        The observation's frame stack is not changed; :meth:`current_frame` renders the new state.

        :param orientation: unit quaternion ``(w, x, y, z)`` or ``(3, 3)`` rotation matrix
        :param angular_velocity: ``(3,)`` body-frame angular velocity (rad/s)
        """
        orientation = np.asarray(orientation, dtype=np.float64)
        quaternion = matrix_to_quaternion(orientation) if orientation.shape == (3, 3) else orientation
        if quaternion.shape != (4,):
            raise ValueError(f"orientation must be a (4,) quaternion or a (3, 3) matrix, got shape {orientation.shape}")
        self._physics.data.qpos[:] = quaternion / np.linalg.norm(quaternion)
        self._physics.data.qvel[:] = 0.0 if angular_velocity is None else angular_velocity
        self._physics.forward()

    @property
    def orientation(self) -> np.ndarray:
        """Current orientation as a unit quaternion ``(w, x, y, z)`` (a copy)."""
        return self._physics.data.qpos.copy()

    @property
    def rotation_matrix(self) -> np.ndarray:
        """Current orientation as a ``(3, 3)`` rotation matrix (object frame → world frame)."""
        return quaternion_to_matrix(self._physics.data.qpos)

    def current_frame(self) -> np.ndarray:
        """Render the current state: ``(height, width, 3)`` uint8."""
        return self._render()

    @property
    def goal_frame(self) -> np.ndarray:
        """The episode's goal image (this object at the identity orientation), ``(height, width, 3)`` uint8."""
        return self._goal_frame.copy()

    def reward_from_frame(self, frame: np.ndarray) -> float:
        """The reward ``-tanh(0.1 · d)`` of an ``(height, width, 3)`` frame against the episode's goal image."""
        return rotate_reward(frame, self._goal_frame)

    def goal_distance(self) -> float:
        """Radians from the current orientation to the nearest orientation that looks like the goal."""
        return symmetric_goal_distance(self.object_name, self.rotation_matrix)

    # ------------------------------------------------------------------ symmetry API
    @property
    def symmetry_description(self) -> str:
        """The object's symmetry group in words."""
        if self.object_name == "box":
            return "the 24 proper rotations of the cube (octahedral group O), all returned by symmetry_group()"
        return (
            f"{self.object_name} (symmetric about its z axis): {{Rz(θ)}} union {{Rz(θ)·Rx(π)}} — rotations about the "
            "axis (SO(2)) and the half-turn flip swapping its ends; symmetry_group(n) returns 2n elements, "
            "sample_symmetry() draws one uniformly"
        )

    def symmetry_group(self, num_angles: int = 8) -> np.ndarray:
        """Rotations ``g`` with ``g · shape = shape``: orientations that render exactly like the goal.

        :param num_angles: for cylinder/capsule/ellipsoid, the SO(2) discretisation (ignored for the box)
        :return: box: ``(24, 3, 3)``; others: ``(2 * num_angles, 3, 3)`` (``Rz(2πk/n)``, then ``Rz(2πk/n)·Rx(π)``)
        """
        return object_symmetry_group(self.object_name, num_angles)

    def sample_symmetry(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """One symmetry (uniform over the group), ``(3, 3)``.

        :param rng: random generator; default ``self.np_random``
        """
        return sample_object_symmetry(self.object_name, self.np_random if rng is None else rng)

    # ------------------------------------------------------------------ gymnasium API
    def _info(self, distance: float) -> dict[str, Any]:
        return {
            "internal_state": self._physics.get_state(),
            "goal_distance": self.goal_distance(),
            "pixel_distance": distance,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode: draw the shape/colour (medium/hard), render the goal, draw the start orientation.

        :param seed: seeds ``self.np_random``
        :param options: unused
        :return: first observation and info
        """
        if self._closed:
            raise RuntimeError("the env is closed")
        super().reset(seed=seed)
        size = DEFAULT_SIZES[self.object_name]
        rgba = DEFAULT_RGBA
        if self.level in ("medium", "hard"):
            size = sample_object_size(self.object_name, self.np_random)
        if self.level == "hard":
            rgba = (*(float(c) for c in self.np_random.uniform(*HARD_COLOUR_RANGE, size=3)), 1.0)
        self._set_shape(size, rgba)
        self._physics.reset()
        self.set_orientation(np.array([1.0, 0.0, 0.0, 0.0]))
        self._goal_frame = self._render().copy()
        self.set_orientation(random_quaternion(self.np_random))
        frame = self._render()
        self._control_steps = 0
        self._steps = 0
        self._episode_over = False
        self._has_frame = True
        return self._frames.reset(frame), self._info(pixel_distance(frame, self._goal_frame))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply the torques for ``action_repeat`` control steps, render, and score the new frame.

        :param action: ``(3,)`` in ``[-1, 1]`` (clipped otherwise)
        :return: observation, reward, terminated (always False), truncated, info
        """
        if self._episode_over:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() before step()")
        self._physics.data.ctrl[:] = validate_action(action, self.action_space)
        for _ in range(self.action_repeat):
            self._physics.step()
            self._control_steps += 1
            if self._control_steps >= self.episode_control_steps:
                break
        self._steps += 1
        frame = self._render()
        distance = pixel_distance(frame, self._goal_frame)
        reward = -math.tanh(REWARD_SCALE * distance)
        truncated = self._control_steps >= self.episode_control_steps or self._steps >= self.max_episode_steps
        self._episode_over = truncated
        return self._frames.push(frame), reward, False, truncated, self._info(distance)

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The newest frame, ``(height, width, 3)`` uint8; ``None`` unless ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; make the env with render_mode='rgb_array'")
            return None
        return self._frames.newest() if self._has_frame else self._render()

    def close(self) -> None:
        """Free the physics and its rendering context (calling it twice is fine; the env is unusable after)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._episode_over = True
        self._has_frame = False
        self._camera = None
        self._physics.free()
