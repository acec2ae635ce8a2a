"""Environment ids and their gymnasium registration (cheap: imports gymnasium only).

The dm_control task list is written out here so that ``import hpg_envs`` does not import
dm_control; ``tests/test_envs_registration.py`` checks it against ``dm_control.suite.ALL_TASKS``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
from gymnasium.envs.registration import WrapperSpec

#: Every (domain, task) of ``dm_control.suite.ALL_TASKS`` (dm_control 1.0.x), in suite order.
DMC_TASKS: dict[str, tuple[str, ...]] = {
    "acrobot": ("swingup", "swingup_sparse"),
    "ball_in_cup": ("catch",),
    "cartpole": ("balance", "balance_sparse", "swingup", "swingup_sparse", "two_poles", "three_poles"),
    "cheetah": ("run",),
    "dog": ("stand", "walk", "trot", "run", "fetch"),
    "finger": ("spin", "turn_easy", "turn_hard"),
    "fish": ("upright", "swim"),
    "hopper": ("stand", "hop"),
    "humanoid": ("stand", "walk", "run", "run_pure_state"),
    "humanoid_CMU": ("stand", "walk", "run"),
    "lqr": ("lqr_2_1", "lqr_6_2"),
    "manipulator": ("bring_ball", "bring_peg", "insert_ball", "insert_peg"),
    "pendulum": ("swingup",),
    "point_mass": ("easy", "hard"),
    "quadruped": ("walk", "run", "escape", "fetch"),
    "reacher": ("easy", "hard"),
    "stacker": ("stack_2", "stack_4"),
    "swimmer": ("swimmer6", "swimmer15"),
    "walker": ("stand", "walk", "run"),
}

ROTATE_OBJECTS = ("box", "cylinder", "capsule", "ellipsoid")
ROTATE_LEVELS = ("easy", "medium", "hard")

DMC_ENTRY_POINT = "hpg_envs.dmc:DMCEnv"
ROTATE_ENTRY_POINT = "hpg_envs.rotate:RotateEnv"
MOUNTAIN_CAR_ENTRY_POINT = "hpg_envs.mountain_car:MountainCar3DEnv"


def dmc_env_id(domain: str, task: str, pixels: bool = False) -> str:
    """The registered id of a dm_control task: ``DMC-{domain}-{task}-v0`` or ``DMC-{domain}-{task}-pixels-v0``.

    :param domain: dm_control domain name
    :param task: dm_control task name
    :param pixels: pixel-observation variant
    """
    return f"DMC-{domain}-{task}-pixels-v0" if pixels else f"DMC-{domain}-{task}-v0"


def rotate_env_id(object_name: str, level: str) -> str:
    """The registered id of a Rotate Suite env: ``Rotate-{object}-{level}-v0``.

    :param object_name: one of :data:`ROTATE_OBJECTS`
    :param level: one of :data:`ROTATE_LEVELS`
    """
    return f"Rotate-{object_name}-{level}-v0"


DMC_STATE_IDS: tuple[str, ...] = tuple(dmc_env_id(d, t) for d, tasks in DMC_TASKS.items() for t in tasks)
DMC_PIXEL_IDS: tuple[str, ...] = tuple(dmc_env_id(d, t, pixels=True) for d, tasks in DMC_TASKS.items() for t in tasks)
ROTATE_IDS: tuple[str, ...] = tuple(rotate_env_id(o, lv) for o in ROTATE_OBJECTS for lv in ROTATE_LEVELS)
MOUNTAIN_CAR_IDS: tuple[str, ...] = ("MountainCar3D-v0", "MountainCar3D-pixels-v0")
ALL_IDS: tuple[str, ...] = DMC_STATE_IDS + DMC_PIXEL_IDS + ROTATE_IDS + MOUNTAIN_CAR_IDS


#: Applied by ``gymnasium.make`` after its ``TimeLimit``: hands ``max_episode_steps=n`` to the env itself.
SYNC_TIME_LIMIT = WrapperSpec(name="SyncTimeLimit", entry_point="hpg_envs.common:SyncTimeLimit", kwargs={})


def _register(env_id: str, entry_point: str, kwargs: dict[str, Any]) -> None:
    if env_id in gymnasium.registry:  # re-import (e.g. importlib.reload) must not warn or fail
        return
    # No ``max_episode_steps``: every env truncates itself at its own limit, which depends on the
    # ``action_repeat`` kwarg (a registered TimeLimit could not follow a user-chosen action repeat).
    # ``gymnasium.make(id, max_episode_steps=n)`` still works: SyncTimeLimit gives n to the env.
    gymnasium.register(id=env_id, entry_point=entry_point, kwargs=kwargs, additional_wrappers=(SYNC_TIME_LIMIT,))


def register_all() -> None:
    """Register every hpg_envs id with gymnasium (idempotent)."""
    for domain, tasks in DMC_TASKS.items():
        for task in tasks:
            for pixels in (False, True):
                kwargs = {"domain": domain, "task": task, "pixels": pixels}
                _register(dmc_env_id(domain, task, pixels), DMC_ENTRY_POINT, kwargs)
    for object_name in ROTATE_OBJECTS:
        for level in ROTATE_LEVELS:
            kwargs = {"object_name": object_name, "level": level}
            _register(rotate_env_id(object_name, level), ROTATE_ENTRY_POINT, kwargs)
    _register("MountainCar3D-v0", MOUNTAIN_CAR_ENTRY_POINT, {"pixels": False})
    _register("MountainCar3D-pixels-v0", MOUNTAIN_CAR_ENTRY_POINT, {"pixels": True})
