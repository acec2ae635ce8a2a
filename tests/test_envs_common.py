"""
What every hpg_envs env does alike (issue 11, items 6-10): dm_control's time limit, seeds (any seed gymnasium
accepts; a refused one changes nothing), bad frame stacks and non-real actions refused with a clear error,
``gymnasium.make(id, max_episode_steps=n)`` reaching the env, ``close()``, the frame-stack metadata.
"""

from __future__ import annotations

import copy
import warnings

import gymnasium as gym
import numpy as np
import pytest

import hpg_envs
from hpg_envs.common import FRAME_STACK_METADATA_KEY, dm_control_seed
from hpg_envs.dmc import DMCEnv
from hpg_envs.mountain_car import MountainCar3DEnv
from hpg_envs.rotate import RotateEnv

SMALL = dict(height=24, width=24)


def make(kind: str, **kwargs):
    if kind == "dmc":
        return DMCEnv("cartpole", "swingup", **kwargs)
    if kind == "lqr":
        return DMCEnv("lqr", "lqr_2_1", **kwargs)
    if kind == "rotate":
        return RotateEnv("box", "hard", render_quality="fastest", **SMALL, **kwargs)
    return MountainCar3DEnv(**kwargs)


KINDS = ["dmc", "lqr", "rotate", "mountain_car"]


def rollout(env, seed=None, steps=3):
    out = [env.reset(seed=seed)[0]]
    action = np.full(env.action_space.shape, 0.3, dtype=np.float32)
    out += [env.step(action)[0] for _ in range(steps)]
    return np.array(out)


# ---------------------------------------------------------------------------------------------- item 6


def test_dm_control_time_limit_as_task_or_environment_kwarg() -> None:
    for kwargs in ({"task_kwargs": {"time_limit": 1}}, {"environment_kwargs": {"time_limit": 1}}):
        env = DMCEnv("cartpole", "swingup", **kwargs)
        assert env.max_episode_steps == 50  # 1 s of 0.01 s control steps at action repeat 2
        env.reset(seed=0)
        flags = [env.step(np.zeros(1))[3] for _ in range(50)]
        assert flags == [False] * 49 + [True]
        env.close()
    environment_kwargs = {"time_limit": 1, "n_sub_steps": 2}
    env = DMCEnv("cartpole", "swingup", environment_kwargs=environment_kwargs)  # other kwargs are passed on
    assert env.dm_env._n_sub_steps == 2 and environment_kwargs == {"time_limit": 1, "n_sub_steps": 2}
    env = DMCEnv("lqr", "lqr_2_1", environment_kwargs={"time_limit": 0.3})  # lqr has no limit of its own
    assert env.max_episode_steps == round(0.3 / env.dm_env.control_timestep() / 2)
    with pytest.raises(ValueError, match="time_limit is given twice"):
        DMCEnv("cartpole", "swingup", task_kwargs={"time_limit": 1}, environment_kwargs={"time_limit": 2})
    for bad in (0, -1, "10", None):
        with pytest.raises(ValueError, match="time_limit must be a number of seconds > 0"):
            DMCEnv("cartpole", "swingup", task_kwargs={"time_limit": bad})


# ---------------------------------------------------------------------------------------------- item 7


@pytest.mark.parametrize("kind", KINDS)
def test_every_seed_gymnasium_accepts_works_and_a_refused_one_changes_nothing(kind: str) -> None:
    env, twin = make(kind), make(kind)
    big = rollout(env, seed=2**40)
    np.testing.assert_array_equal(rollout(twin, seed=2**40), big)  # reproducible
    assert not np.array_equal(rollout(twin, seed=2**40 + 1), big)  # and not one seed for all large ones
    # a refused seed raises gymnasium's error before anything changes: the env goes on as if it was not called
    rollout(env, seed=5)
    rollout(twin, seed=5)
    for bad in (-1, 1.5, np.int64(3)):
        with pytest.raises(gym.error.Error, match="Seed must be"):
            env.reset(seed=bad)
    np.testing.assert_array_equal(rollout(env), rollout(twin))
    env.close()
    twin.close()


def test_small_dm_control_seeds_are_those_of_suite_load() -> None:
    assert dm_control_seed(0) == 0 and dm_control_seed(2**32 - 1) == 2**32 - 1
    assert dm_control_seed(2**32) == [0, 1] and dm_control_seed(2**40 + 7) == [7, 256]
    np.random.RandomState(dm_control_seed(2**70))  # RandomState takes it


# ---------------------------------------------------------------------------------------------- item 8


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("frame_stack", [-1, 0, 1.5, True, "3"])
def test_bad_frame_stack_is_refused_clearly(kind: str, frame_stack) -> None:
    kwargs = {} if kind == "rotate" else {"pixels": True}
    with pytest.raises(ValueError, match="frame_stack must be a positive int"):
        make(kind, frame_stack=frame_stack, **kwargs)


# ---------------------------------------------------------------------------------------------- item 9


@pytest.mark.parametrize("kind", KINDS)
def test_non_real_actions_are_refused(kind: str) -> None:
    env = make(kind)
    env.reset(seed=0)
    shape = env.action_space.shape
    with pytest.raises(ValueError, match=r"actions must be real numbers.*complex"):
        env.step(np.full(shape, 0.5 + 0.5j))
    with pytest.raises(ValueError, match="complex"):
        env.step(np.full(shape, 0.5 + 0j))  # even without an imaginary part: never silently cast
    for bad in (np.ones(shape, dtype=bool), np.array(["0.5"] * shape[0]), np.array([object()] * shape[0])):
        with pytest.raises(ValueError, match="actions must be real numbers"):
            env.step(bad)
    env.step(np.full(shape, 1, dtype=np.int64))  # integers are real numbers
    env.step(np.full(shape, 0.5, dtype=np.float16))
    env.close()


# ---------------------------------------------------------------------------------------------- item 10


def test_gym_make_max_episode_steps_reaches_mountain_car() -> None:
    for steps in (7, 1500):  # shorter and longer than the default 1000
        env = gym.make("MountainCar3D-v0", max_episode_steps=steps)
        assert env.unwrapped.max_episode_steps == steps
        env.reset(seed=0)
        flags = [env.step(np.zeros(2, dtype=np.float32))[3] for _ in range(steps)]  # never leaves the valley
        assert flags == [False] * (steps - 1) + [True]
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(np.zeros(2, dtype=np.float32))  # no silent continuation after the time limit
        # the spec rebuilds the same env
        again = gym.make(env.spec)
        assert again.unwrapped.max_episode_steps == steps
    assert gym.make("MountainCar3D-v0").unwrapped.max_episode_steps == 1000
    with pytest.raises(ValueError, match="max_episode_steps must be an int >= 1"):
        MountainCar3DEnv(max_episode_steps=0)
    with pytest.raises(ValueError, match="max_episode_steps must be an int >= 1"):
        MountainCar3DEnv(max_episode_steps=2.5)


@pytest.mark.parametrize(
    "env_id, own", [("DMC-cartpole-swingup-v0", 500), ("Rotate-box-easy-v0", 1000), ("MountainCar3D-v0", None)]
)
def test_gym_make_time_limit_is_the_envs(env_id: str, own: int | None) -> None:
    kwargs = dict(SMALL, render_quality="fastest") if env_id.startswith("Rotate") else {}
    env = gym.make(env_id, max_episode_steps=4, **kwargs)
    assert env.unwrapped.max_episode_steps == 4
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    assert [env.step(action)[3] for _ in range(4)] == [False, False, False, True]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(action)
    env.reset(seed=1)  # a new episode starts
    env.step(action)
    if own is not None:  # dm_control and Rotate episodes cannot be lengthened this way: a clear error
        with pytest.raises(ValueError, match=f"longer than .*{own} agent steps"):
            gym.make(env_id, max_episode_steps=own + 1, **kwargs)
    env.close()


def test_mountain_car_close() -> None:
    env = gym.make("MountainCar3D-pixels-v0")
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    env.close()
    env.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()
    with pytest.raises(RuntimeError):
        env.unwrapped.step(np.zeros(2, dtype=np.float32))


# ---------------------------------------------------------------------------------------------- frame-stack metadata


@pytest.mark.parametrize("kind", ["dmc", "rotate", "mountain_car"])
def test_pixel_envs_declare_their_frame_stack(kind: str) -> None:
    kwargs = {} if kind == "rotate" else {"pixels": True}
    env = make(kind, frame_stack=4, **kwargs)
    assert env.metadata[FRAME_STACK_METADATA_KEY] == {"num_frames": 4, "frame_channels": 3}
    assert env.observation_space.shape[0] == 4 * 3
    assert "render_modes" in env.metadata and type(env).metadata.get(FRAME_STACK_METADATA_KEY) is None
    if kind != "rotate":
        assert FRAME_STACK_METADATA_KEY not in make(kind).metadata  # state observations are no stack
    env.close()


def test_registered_specs_keep_no_time_limit_of_their_own() -> None:
    for env_id in hpg_envs.ALL_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps is None
        assert [w.entry_point for w in spec.additional_wrappers] == ["hpg_envs.common:SyncTimeLimit"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("DMC-cartpole-swingup-v0")  # no TimeLimit: the wrapper does nothing
    assert env.unwrapped.max_episode_steps == 500
    assert copy.deepcopy(env.spec).additional_wrappers == gym.spec("DMC-cartpole-swingup-v0").additional_wrappers


# ---------------------------------------------------------------------------------------------- item 11


def test_what_fastest_rendering_changes_is_as_documented() -> None:
    """envs/README.md: "fastest" darkens the scene (reacher: mean |difference| 23, brightness -23 of 255) while
    "fast" keeps the look; cartpole barely changes."""
    frames = {}
    for task, name in (("reacher", "easy"), ("cartpole", "swingup")):
        for quality in ("standard", "fast", "fastest"):
            env = DMCEnv(task, name, pixels=True, frame_stack=1, render_quality=quality)
            frames[task, quality] = env.reset(seed=0)[0].astype(np.float64)
            env.close()
    reacher = frames["reacher", "fastest"] - frames["reacher", "standard"]
    assert 20 < np.abs(reacher).mean() < 26 and -26 < reacher.mean() < -20
    for task in ("reacher", "cartpole"):
        assert np.abs(frames[task, "fast"] - frames[task, "standard"]).mean() < 0.1
    assert np.abs(frames["cartpole", "fastest"] - frames["cartpole", "standard"]).mean() < 2
