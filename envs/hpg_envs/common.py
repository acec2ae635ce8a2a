"""Pieces shared by the hpg_envs environments: action and seed checks, frame stacking, the time-limit hand-over
from ``gymnasium.make`` and MuJoCo rendering set-up.

Nothing here imports dm_control at module import time; :func:`import_dm_control_suite` and
:func:`make_camera` do so lazily and turn a missing OpenGL backend into an error that names the fix.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

#: Rendering-quality presets accepted by every MuJoCo-rendered env (``render_quality`` kwarg).
#: ``"standard"``: the model's own look (its shadow map, 4x multisampling);
#: ``"fast"``: shadow map of :data:`FAST_SHADOW_SIZE`² (same look, slightly softer shadow edges);
#: ``"fastest"``: no shadows and no multisampling. Not only the shadows go: MuJoCo lights a scene light that casts
#: no shadow differently, and the scenes turn darker (mean |difference| to ``"standard"`` on the 0-255 scale,
#: 84x84: reacher 23, pendulum 14, walker / quadruped / finger / ball_in_cup / Rotate 5-7, cartpole / cheetah /
#: hopper ~1; ``envs/README.md``). An agent should be trained and evaluated with the same preset.
RENDER_QUALITIES = ("standard", "fast", "fastest")
FAST_SHADOW_SIZE = 512
#: Largest accepted image side; the off-screen buffer is enlarged to the requested size when needed.
MAX_IMAGE_SIDE = 2048


class RenderingBackendError(RuntimeError):
    """No OpenGL backend could be loaded for MuJoCo rendering."""


def gl_fix_message(cause: BaseException | str) -> str:
    """The text of a :class:`RenderingBackendError`: what failed and how to fix it.

    :param cause: the underlying exception (or its description)
    """
    backend = os.environ.get("MUJOCO_GL")
    return (
        f"MuJoCo could not load an OpenGL rendering backend (MUJOCO_GL={backend!r}): {cause!r}. "
        "Fix: on a headless machine install EGL (`apt-get install libegl1`) and set MUJOCO_GL=egl "
        "(the hpg_envs default), or install OSMesa (`apt-get install libosmesa6`) and set MUJOCO_GL=osmesa; "
        "with a display use MUJOCO_GL=glfw. MUJOCO_GL must be set before dm_control or mujoco rendering is "
        "imported (import hpg_envs first, or export it in the shell). State-observation envs also run with "
        "rendering switched off: MUJOCO_GL=disable."
    )


def import_dm_control_suite() -> ModuleType:
    """Import ``dm_control.suite``, turning a broken OpenGL backend into a :class:`RenderingBackendError`.

    dm_control picks its OpenGL backend when ``dm_control.mujoco`` is first imported, so a missing
    EGL/OSMesa library fails there, before any rendering is attempted.

    :return: the ``dm_control.suite`` module
    """
    import dm_control  # noqa: F401  (a missing dm_control install stays a plain ImportError)

    try:
        from dm_control import suite
    except (ImportError, AttributeError, RuntimeError, OSError) as exc:
        raise RenderingBackendError(gl_fix_message(exc)) from exc
    return suite


def make_camera(physics: Any, height: int, width: int, camera_id: int | str) -> Any:
    """A reusable ``dm_control.mujoco.engine.Camera`` (about 1.6x faster than ``physics.render`` per frame).

    The first camera of a physics creates its OpenGL context; a failure there becomes a
    :class:`RenderingBackendError`.

    :param physics: a ``dm_control.mujoco.Physics``
    :param height: image height in pixels
    :param width: image width in pixels
    :param camera_id: camera index (``-1``: free camera) or name
    :return: the camera; ``camera.render()`` returns an ``(height, width, 3)`` uint8 frame
    """
    import mujoco
    from dm_control.mujoco import engine

    try:
        return engine.Camera(physics, height=height, width=width, camera_id=camera_id)
    except (mujoco.FatalError, RuntimeError) as exc:
        raise RenderingBackendError(gl_fix_message(exc)) from exc


def validate_image_size(height: int, width: int) -> None:
    """Raise ``ValueError`` unless both sides are ints in ``[1, MAX_IMAGE_SIDE]``.

    :param height: image height
    :param width: image width
    """
    for name, value in (("height", height), ("width", width)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_IMAGE_SIDE:
            raise ValueError(f"{name} must be an int in [1, {MAX_IMAGE_SIDE}], got {value!r}")


def validate_render_quality(render_quality: str) -> None:
    """Raise ``ValueError`` unless ``render_quality`` is one of :data:`RENDER_QUALITIES`.

    :param render_quality: the requested preset
    """
    if render_quality not in RENDER_QUALITIES:
        raise ValueError(f"render_quality must be one of {RENDER_QUALITIES}, got {render_quality!r}")


def configure_rendering(model: Any, render_quality: str, height: int, width: int) -> None:
    """Apply a rendering-quality preset and make the off-screen buffer large enough.

    Must run before the physics' first render: MuJoCo sizes the shadow map, multisampling and
    off-screen buffer when the rendering context is created.

    :param model: the ``MjModel`` (or dm_control wrapper) to modify in place
    :param render_quality: one of :data:`RENDER_QUALITIES`
    :param height: image height that will be rendered
    :param width: image width that will be rendered
    """
    validate_render_quality(render_quality)
    validate_image_size(height, width)
    global_visual = model.vis.global_
    global_visual.offheight = max(int(global_visual.offheight), int(height))
    global_visual.offwidth = max(int(global_visual.offwidth), int(width))
    if render_quality == "fast":
        model.vis.quality.shadowsize = FAST_SHADOW_SIZE
    elif render_quality == "fastest":
        model.light_castshadow[:] = 0
        model.vis.quality.offsamples = 0


def camera_choices(model: Any) -> list[int | str]:
    """The valid ``camera_id`` values of a model: ``-1`` (free camera), the indices and the names.

    :param model: an ``MjModel`` (or dm_control wrapper)
    """
    raw_model = getattr(model, "ptr", model)  # dm_control wraps the mujoco.MjModel
    names = [raw_model.camera(i).name for i in range(raw_model.ncam)]
    return [-1, *range(model.ncam), *[name for name in names if name]]


def validate_camera_id(model: Any, camera_id: int | str) -> None:
    """Raise ``ValueError`` listing the valid choices unless ``camera_id`` names a camera of ``model``.

    :param model: an ``MjModel`` (or dm_control wrapper)
    :param camera_id: camera index or name
    """
    choices = camera_choices(model)
    valid = camera_id in choices and not isinstance(camera_id, bool)
    if not valid:
        raise ValueError(f"camera_id must be one of {choices} for this model, got {camera_id!r}")


def validate_action(action: Any, action_space: spaces.Box) -> np.ndarray:
    """Check an action's shape and values and clip it into the action space.

    :param action: the agent's action (array-like)
    :param action_space: the env's ``Box`` action space
    :return: the action as float64, clipped to ``[low, high]``
    :raises ValueError: not real numbers (complex, bool, object, strings), wrong shape, or NaN/inf entries
    """
    raw = np.asarray(action)
    if raw.dtype.kind not in "iuf":
        what = "complex" if raw.dtype.kind == "c" else f"of dtype {raw.dtype}"
        raise ValueError(
            f"actions must be real numbers (an int or float array of shape {action_space.shape}), got an action "
            f"{what}: {raw!r}"
        )
    array = raw.astype(np.float64)
    if array.shape != action_space.shape:
        raise ValueError(f"expected an action of shape {action_space.shape}, got an array of shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"action contains NaN or inf: {array}")
    return np.clip(array, action_space.low, action_space.high)


def check_frame_stack(frame_stack: int) -> None:
    """Raise ``ValueError`` unless ``frame_stack`` is a positive int.

    :param frame_stack: number of stacked frames
    """
    if isinstance(frame_stack, bool) or not isinstance(frame_stack, (int, np.integer)) or frame_stack < 1:
        raise ValueError(f"frame_stack must be a positive int, got {frame_stack!r}")


def check_action_repeat(action_repeat: int) -> None:
    """Raise ``ValueError`` unless ``action_repeat`` is a positive int.

    :param action_repeat: control steps per agent step
    """
    if isinstance(action_repeat, bool) or not isinstance(action_repeat, (int, np.integer)) or action_repeat < 1:
        raise ValueError(f"action_repeat must be a positive int, got {action_repeat!r}")


class FrameStack:
    """The last ``num_frames`` RGB frames, channel-first, oldest first: shape ``(3 * num_frames, H, W)``.

    :param num_frames: number of frames kept
    :param height: frame height
    :param width: frame width
    """

    def __init__(self, num_frames: int, height: int, width: int) -> None:
        check_frame_stack(num_frames)
        self.num_frames = int(num_frames)
        self._stack = np.zeros((3 * self.num_frames, height, width), dtype=np.uint8)

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape of the stacked observation."""
        return self._stack.shape  # type: ignore[return-value]

    def reset(self, frame: np.ndarray) -> np.ndarray:
        """Fill every slot with ``frame``.

        :param frame: an ``(H, W, 3)`` uint8 frame
        :return: a copy of the stacked observation
        """
        chw = np.transpose(frame, (2, 0, 1))
        for slot in range(self.num_frames):
            self._stack[3 * slot : 3 * slot + 3] = chw
        return self._stack.copy()

    def push(self, frame: np.ndarray) -> np.ndarray:
        """Drop the oldest frame and append ``frame`` as the newest (last three channels).

        :param frame: an ``(H, W, 3)`` uint8 frame
        :return: a copy of the stacked observation
        """
        self._stack[:-3] = self._stack[3:]
        self._stack[-3:] = np.transpose(frame, (2, 0, 1))
        return self._stack.copy()

    def newest(self) -> np.ndarray:
        """The newest frame as ``(H, W, 3)`` uint8 (a copy)."""
        return np.ascontiguousarray(np.transpose(self._stack[-3:], (1, 2, 0)))


def pixel_observation_space(frame_stack: int, height: int, width: int) -> spaces.Box:
    """``Box(0, 255, (3 * frame_stack, height, width), uint8)``, channel-first.

    :param frame_stack: number of stacked frames
    :param height: frame height
    :param width: frame width
    """
    check_frame_stack(frame_stack)
    validate_image_size(height, width)
    return spaces.Box(low=0, high=255, shape=(3 * frame_stack, height, width), dtype=np.uint8)


#: Key of ``env.metadata`` under which the pixel envs declare their frame stack,
#: ``{"num_frames": k, "frame_channels": 3}``: the observation is ``k`` RGB frames along axis 0, oldest first.
#: sb3_hpg's replay buffer reads it (through ``HomomorphicTD3`` / ``HomomorphicSAC``) to store each frame once.
FRAME_STACK_METADATA_KEY = "frame_stack"


def frame_stack_metadata(frame_stack: int) -> dict[str, dict[str, int]]:
    """The ``metadata`` entry of a pixel env whose observations stack ``frame_stack`` RGB frames.

    :param frame_stack: number of stacked frames
    """
    check_frame_stack(frame_stack)
    return {FRAME_STACK_METADATA_KEY: {"num_frames": int(frame_stack), "frame_channels": 3}}


def check_seed(seed: int | None) -> None:
    """Raise gymnasium's error for a seed that ``reset(seed=...)`` refuses (``None`` or an int >= 0 pass).

    Every env calls it before it changes anything, so a refused seed leaves the env as it was.

    :param seed: the seed
    """
    seeding.np_random(seed)  # validates; the generator is thrown away


def dm_control_seed(seed: int) -> int | list[int]:
    """A seed of ``np.random.RandomState`` (what dm_control tasks draw from) for any seed gymnasium accepts.

    ``RandomState`` takes ints below ``2**32`` only: those are passed as they are (so ``reset(seed=s)`` gives the
    episodes of ``suite.load(..., task_kwargs={"random": s})``), larger seeds as their 32-bit words.

    :param seed: an int >= 0
    """
    if seed < 2**32:
        return int(seed)
    words = []
    while seed:
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
    return words


def check_episode_steps(max_episode_steps: Any) -> int:
    """Raise ``ValueError`` unless ``max_episode_steps`` is an int >= 1; return it as an int.

    :param max_episode_steps: agent steps per episode
    """
    if (
        isinstance(max_episode_steps, bool)
        or not isinstance(max_episode_steps, (int, np.integer))
        or max_episode_steps < 1
    ):
        raise ValueError(f"max_episode_steps must be an int >= 1, got {max_episode_steps!r}")
    return int(max_episode_steps)


class SyncTimeLimit(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Hand the ``TimeLimit`` of ``gymnasium.make(id, max_episode_steps=n)`` to the env.

    Registered as an additional wrapper of every hpg_envs id, so ``gymnasium.make`` applies it right after its
    own ``TimeLimit``: the env then truncates itself at the same step (``env.unwrapped.max_episode_steps == n``)
    and, as after its own time limit, refuses ``step()`` until ``reset()``. Without a ``TimeLimit`` it does
    nothing. The env's ``limit_episode_steps(n)`` decides what ``n`` may be (3D Mountain Car: any; dm_control and
    Rotate Suite: at most their own limit, which other kwargs lengthen).

    :param env: the env, wrapped by ``gymnasium.make``
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        inner: Any = env
        while isinstance(inner, gym.Wrapper):
            if isinstance(inner, gym.wrappers.TimeLimit):
                env.unwrapped.limit_episode_steps(inner._max_episode_steps)  # type: ignore[attr-defined]
                break
            inner = inner.env
