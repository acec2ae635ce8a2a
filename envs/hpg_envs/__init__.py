"""hpg_envs: gymnasium environments for the DHPG experiments.

``import hpg_envs`` registers (see ``envs/README.md``):

- ``DMC-{domain}-{task}-v0`` / ``DMC-{domain}-{task}-pixels-v0``: every task of ``dm_control.suite.ALL_TASKS``;
- ``Rotate-{box|cylinder|capsule|ellipsoid}-{easy|medium|hard}-v0``: the Rotate Suite (pixels);
- ``MountainCar3D-v0`` / ``MountainCar3D-pixels-v0``: 3D mountain car.

Importing is cheap (gymnasium only); dm_control and mujoco load when an env is made. ``MUJOCO_GL``
defaults to ``egl`` (headless rendering) unless already set. rl-zoo3: ``--gym-packages hpg_envs``.
"""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium

from hpg_envs.registration import (
    ALL_IDS,
    DMC_PIXEL_IDS,
    DMC_STATE_IDS,
    DMC_TASKS,
    MOUNTAIN_CAR_IDS,
    ROTATE_IDS,
    ROTATE_LEVELS,
    ROTATE_OBJECTS,
    dmc_env_id,
    register_all,
    rotate_env_id,
)

__version__ = "0.1.0"

register_all()

_LAZY_CLASSES = {
    "DMCEnv": "hpg_envs.dmc",
    "RotateEnv": "hpg_envs.rotate",
    "MountainCar3DEnv": "hpg_envs.mountain_car",
    "RenderingBackendError": "hpg_envs.common",
}


def __getattr__(name: str) -> Any:
    """Import the env classes on first access, so ``import hpg_envs`` stays cheap."""
    if name in _LAZY_CLASSES:
        import importlib

        return getattr(importlib.import_module(_LAZY_CLASSES[name]), name)
    raise AttributeError(f"module 'hpg_envs' has no attribute {name!r}")


def make_dmc(domain: str, task: str, pixels: bool = False, **kwargs: Any) -> gymnasium.Env:
    """``gymnasium.make`` of ``DMC-{domain}-{task}[-pixels]-v0``, after checking that the task exists.

    :param domain: dm_control domain, e.g. ``"cartpole"``
    :param task: dm_control task, e.g. ``"swingup"``
    :param pixels: pixel observations (``(3 * frame_stack, 84, 84)`` uint8) instead of the state vector
    :param kwargs: env kwargs (``action_repeat``, ``height``, ``width``, ``camera_id``, ``frame_stack``,
        ``render_quality``, ``render_mode``, ...), see :class:`hpg_envs.dmc.DMCEnv`
    :return: the env
    :raises ValueError: unknown domain or task (the message lists the valid choices)
    """
    if domain not in DMC_TASKS:
        raise ValueError(f"unknown dm_control domain {domain!r}; valid domains: {sorted(DMC_TASKS)}")
    if task not in DMC_TASKS[domain]:
        raise ValueError(
            f"unknown task {task!r} for dm_control domain {domain!r}; valid tasks: {list(DMC_TASKS[domain])}"
        )
    return gymnasium.make(dmc_env_id(domain, task, pixels), **kwargs)


__all__ = [
    "ALL_IDS",
    "DMC_PIXEL_IDS",
    "DMC_STATE_IDS",
    "DMC_TASKS",
    "MOUNTAIN_CAR_IDS",
    "ROTATE_IDS",
    "ROTATE_LEVELS",
    "ROTATE_OBJECTS",
    "DMCEnv",
    "MountainCar3DEnv",
    "RenderingBackendError",
    "RotateEnv",
    "dmc_env_id",
    "make_dmc",
    "rotate_env_id",
]
