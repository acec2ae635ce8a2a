"""
Named task sets of ``sb3-hpg suite --task-set`` and the per-task score normalisation of ``sb3-hpg report``.
"""

from __future__ import annotations

import difflib

from hpg_envs.registration import ROTATE_IDS

#: The paper's 17 dm_control pixel tasks (the authors' 19 dm_control task configs less finger turn_hard and reacher
#: hard), the envs with an entry in every ``zoo_hyperparams/*.yml`` file
PAPER_DMC_TASKS: tuple[tuple[str, str], ...] = (
    ("cartpole", "balance"),
    ("cartpole", "balance_sparse"),
    ("cartpole", "swingup"),
    ("cartpole", "swingup_sparse"),
    ("cheetah", "run"),
    ("ball_in_cup", "catch"),
    ("finger", "spin"),
    ("finger", "turn_easy"),
    ("hopper", "stand"),
    ("hopper", "hop"),
    ("pendulum", "swingup"),
    ("quadruped", "walk"),
    ("quadruped", "run"),
    ("reacher", "easy"),
    ("walker", "stand"),
    ("walker", "walk"),
    ("walker", "run"),
)
#: Left out of the paper's rliable aggregates ("none of the algorithms have acquired reasonable performance")
PAPER_AGGREGATE_EXCLUDED: tuple[tuple[str, str], ...] = (("hopper", "hop"), ("walker", "run"))

TASK_SETS: dict[str, tuple[str, ...]] = {
    "paper-dmc-pixels": tuple(f"DMC-{d}-{t}-pixels-v0" for d, t in PAPER_DMC_TASKS),
    "paper-dmc-pixels-aggregate": tuple(
        f"DMC-{d}-{t}-pixels-v0" for d, t in PAPER_DMC_TASKS if (d, t) not in PAPER_AGGREGATE_EXCLUDED
    ),
    "paper-dmc-states": tuple(f"DMC-{d}-{t}-v0" for d, t in PAPER_DMC_TASKS),
    "rotate": ROTATE_IDS,
    "mountain-car-3d": ("MountainCar3D-v0", "MountainCar3D-pixels-v0"),
}


def task_set(name: str) -> tuple[str, ...]:
    """
    The env ids of a named task set (:data:`TASK_SETS`).

    :param name: the set's name
    :raises ValueError: unknown name (with the valid ones)
    """
    if name not in TASK_SETS:
        matches = difflib.get_close_matches(name, list(TASK_SETS), n=1)
        hint = f" (did you mean {matches[0]!r}?)" if matches else ""
        raise ValueError(f"unknown task set {name!r}{hint}; valid: {', '.join(TASK_SETS)}")
    return TASK_SETS[name]


#: Return range ``(min, max)`` of the tasks that are not dm_control's (whose returns are in [0, 1000]): a score is
#: ``(return - min) / (max - min)``. 3D Mountain Car: an episode that never reaches the goal costs at most
#: ``0.1 * ax^2`` per step (``-100`` over 1000 steps at full throttle, about ``-10`` for a typical policy), the goal
#: pays ``100`` minus the throttle spent: ``0`` is "never reaches the goal", ``100`` is the bound of a free arrival.
#: Rotate Suite (``Rotate-*``, see :func:`score_range`): reward ``-tanh(0.1 d)`` in ``(-1, 0]`` per agent step over
#: 1000 agent steps, so ``(-1000, 0)``.
SCORE_RANGES: dict[str, tuple[float, float]] = {
    "MountainCar3D-v0": (0.0, 100.0),
    "MountainCar3D-pixels-v0": (0.0, 100.0),
}
ROTATE_RANGE = (-1000.0, 0.0)
DMC_RANGE = (0.0, 1000.0)


def score_range(env_id: str) -> tuple[float, float]:
    """
    The ``(min, max)`` return that :func:`normalise` maps to ``(0, 1)``: ``(0, 1000)`` for dm_control tasks
    (``DMC-*``), ``(-1000, 0)`` for the Rotate Suite (``Rotate-*``), :data:`SCORE_RANGES` for the others.

    :param env_id: the env id of the run
    :raises KeyError: an env id with no known range (add it to :data:`SCORE_RANGES`)
    """
    if env_id in SCORE_RANGES:
        return SCORE_RANGES[env_id]
    if env_id.startswith("DMC-"):
        return DMC_RANGE
    if env_id.startswith("Rotate-"):
        return ROTATE_RANGE
    raise KeyError(
        f"no score normalisation for {env_id}: dm_control ids (DMC-*) use return / 1000, Rotate-* (return + 1000) / "
        f"1000, others "
        f"need a (min, max) return in sb3_hpg.suite.tasks.SCORE_RANGES (known: {', '.join(SCORE_RANGES)})"
    )


def normalise(env_id: str, returns: float | object) -> object:
    """Returns of ``env_id`` as normalised scores ``(return - min) / (max - min)`` (see :func:`score_range`)."""
    low, high = score_range(env_id)
    return (returns - low) / (high - low)  # type: ignore[operator]


def action_repeat(env_id: str, env_kwargs: dict | None = None) -> int:
    """
    Frames per agent step of ``env_id``: ``env_kwargs["action_repeat"]`` if given, else the default of the env
    constructor's ``action_repeat`` argument (hpg_envs dm_control and Rotate Suite envs: 2), else 1.

    :param env_id: a registered env id
    :param env_kwargs: the env kwargs of the run
    """
    import inspect

    import gymnasium as gym

    if env_kwargs and "action_repeat" in env_kwargs:
        return int(env_kwargs["action_repeat"])
    try:
        spec = gym.spec(env_id)
    except gym.error.Error:
        return 1
    if "action_repeat" in spec.kwargs:
        return int(spec.kwargs["action_repeat"])
    try:
        creator = (
            gym.envs.registration.load_env_creator(spec.entry_point)
            if isinstance(spec.entry_point, str)
            else spec.entry_point
        )
        return int(inspect.signature(creator).parameters["action_repeat"].default)
    except (KeyError, ValueError, TypeError, ImportError, AttributeError):  # no such argument, not introspectable
        return 1
