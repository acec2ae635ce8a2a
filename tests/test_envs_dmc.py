"""dm_control envs: against raw dm_control (seeding, action repeat, scaling), pixels, time limit, errors."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from dm_control import suite
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import hpg_envs
from hpg_envs.dmc import DMCEnv


def flatten(observation: dict) -> np.ndarray:
    return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in observation.values()])


def raw_frame(physics, camera_id: int) -> np.ndarray:
    return physics.render(84, 84, camera_id=camera_id)


def test_matches_raw_dm_control_with_action_repeat() -> None:
    env = DMCEnv("cartpole", "swingup")
    raw = suite.load("cartpole", "swingup", task_kwargs={"random": 3})
    observation, info = env.reset(seed=3)
    raw_step = raw.reset()
    np.testing.assert_array_equal(observation, flatten(raw_step.observation))
    np.testing.assert_array_equal(info["internal_state"], raw.physics.get_state())
    assert observation.dtype == np.float32 and env.observation_space.shape == observation.shape
    actions = np.random.default_rng(0).uniform(-1, 1, (10, 1)).astype(np.float32)
    for action in actions:
        observation, reward, terminated, truncated, _ = env.step(action)
        first = raw.step(action)
        second = raw.step(action)
        assert reward == pytest.approx(first.reward + second.reward, abs=1e-12)
        np.testing.assert_array_equal(observation, flatten(second.observation))
        assert not terminated and not truncated
    env.close()


def test_action_repeat_kwarg() -> None:
    env = DMCEnv("pendulum", "swingup", action_repeat=4)
    raw = suite.load("pendulum", "swingup", task_kwargs={"random": 0})
    env.reset(seed=0)
    raw.reset()
    action = np.array([0.7], dtype=np.float32)
    _, reward, *_ = env.step(action)
    assert reward == pytest.approx(sum(raw.step(action).reward for _ in range(4)), abs=1e-12)
    np.testing.assert_array_equal(env.physics.get_state(), raw.physics.get_state())
    assert env.max_episode_steps == 250 and env.metadata["render_fps"] == 12
    env.close()


def test_actions_are_rescaled_to_the_spec_and_clipped() -> None:
    env = DMCEnv("quadruped", "walk")  # action bounds differ per dimension
    env.reset(seed=0)
    spec = env.dm_env.action_spec()
    assert not np.allclose(spec.minimum, -spec.maximum)
    action = np.linspace(-1, 1, spec.shape[0]).astype(np.float32)
    env.step(action)
    expected = spec.minimum + (action + 1) / 2 * (spec.maximum - spec.minimum)
    np.testing.assert_allclose(env.physics.data.ctrl, expected, rtol=1e-6)
    env.step(np.full(spec.shape, 5.0, dtype=np.float32))
    np.testing.assert_allclose(env.physics.data.ctrl, spec.maximum)
    env.step(np.full(spec.shape, -5.0, dtype=np.float32))
    np.testing.assert_allclose(env.physics.data.ctrl, spec.minimum)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(spec.shape[0] + 1))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(spec.shape, np.nan))
    env.close()


def test_unbounded_action_dimensions_are_not_rescaled() -> None:
    env = DMCEnv("lqr", "lqr_2_1")  # dm_control bounds ±1e10 mean "unbounded"
    env.reset(seed=0)
    env.step(np.array([0.25], dtype=np.float32))
    np.testing.assert_allclose(env.physics.data.ctrl, [0.25])
    assert env.max_episode_steps is None  # lqr has no time limit in dm_control
    env.close()


def test_truncation_at_the_time_limit() -> None:
    env = DMCEnv("cartpole", "balance")
    assert env.max_episode_steps == 500 and env.spec is None
    env.reset(seed=0)
    zero = np.zeros(1, dtype=np.float32)
    for step in range(1, 501):
        _, _, terminated, truncated, _ = env.step(zero)
        assert not terminated
        assert truncated == (step == 500)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(zero)
    odd = DMCEnv("cartpole", "balance", action_repeat=3)  # 1000 control steps → 334 agent steps
    assert odd.max_episode_steps == 334
    odd.reset(seed=0)
    assert [odd.step(zero)[3] for _ in range(334)].index(True) == 333
    env.close()
    odd.close()


def test_discount_zero_is_a_termination() -> None:
    env = DMCEnv("lqr", "lqr_2_1")
    env.reset(seed=0)
    env.physics.set_state(np.zeros(4))  # the lqr task ends (discount 0) once the state norm is ~0
    env.physics.forward()
    _, _, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
    assert terminated and not truncated
    env.close()


@pytest.mark.parametrize(
    "domain, task",
    [
        ("quadruped", "escape"),
        ("reacher", "hard"),
        ("finger", "turn_easy"),
        ("manipulator", "bring_ball"),
        ("fish", "swim"),
    ],
)
def test_seeded_reset_matches_suite_load_with_that_seed(domain: str, task: str) -> None:
    env = DMCEnv(domain, task)
    for seed in (0, 7):
        raw = suite.load(domain, task, task_kwargs={"random": seed})
        observation, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(observation, flatten(raw.reset().observation))
        action = np.full(env.action_space.shape, 0.3, dtype=np.float32)
        observation, *_ = env.step(action)
        spec = raw.action_spec()
        raw_action = spec.minimum + (action + 1) / 2 * (spec.maximum - spec.minimum)
        raw.step(raw_action)
        np.testing.assert_allclose(observation, flatten(raw.step(raw_action).observation), rtol=1e-5, atol=1e-6)
    env.close()


def test_seeding_reloads_seed_dependent_models() -> None:
    env = DMCEnv("lqr", "lqr_6_2")  # lqr draws joint stiffness and damping from the seed
    for seed in (0, 1):
        raw = suite.load("lqr", "lqr_6_2", task_kwargs={"random": seed})
        observation, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(env.physics.model.jnt_stiffness, raw.physics.model.jnt_stiffness)
        np.testing.assert_array_equal(observation, flatten(raw.reset().observation))
    env.close()


def test_seeding_reproduces_episodes() -> None:
    env_a, env_b = DMCEnv("walker", "walk"), DMCEnv("walker", "walk")
    actions = np.random.default_rng(1).uniform(-1, 1, (5, 6)).astype(np.float32)

    def rollout(env: DMCEnv, seed: int | None) -> list[np.ndarray]:
        out = [env.reset(seed=seed)[0]]
        out += [env.step(action)[0] for action in actions]
        return out

    first_a, first_b = rollout(env_a, 42), rollout(env_b, 42)
    np.testing.assert_array_equal(np.array(first_a), np.array(first_b))
    np.testing.assert_array_equal(np.array(rollout(env_a, None)), np.array(rollout(env_b, None)))
    assert not np.array_equal(rollout(env_a, 43)[0], first_a[0])
    np.testing.assert_array_equal(np.array(rollout(env_a, 42)), np.array(first_a))  # reseeding restarts the stream
    env_a.close()
    env_b.close()


def test_pixel_observations_and_frame_stack() -> None:
    env = hpg_envs.make_dmc("cartpole", "swingup", pixels=True, render_mode="rgb_array")
    raw = suite.load("cartpole", "swingup", task_kwargs={"random": 0})
    observation, _ = env.reset(seed=0)
    raw.reset()
    assert env.observation_space.shape == (9, 84, 84) and observation.dtype == np.uint8
    assert observation in env.observation_space
    np.testing.assert_array_equal(observation[:3], observation[3:6])
    np.testing.assert_array_equal(observation[3:6], observation[6:])
    np.testing.assert_array_equal(observation[6:].transpose(1, 2, 0), raw_frame(raw.physics, 0))
    action = np.array([1.0], dtype=np.float32)
    first, *_ = env.step(action)
    second, *_ = env.step(action)
    raw.step(action)
    raw.step(action)
    raw.step(action)
    raw.step(action)
    np.testing.assert_array_equal(second[:6], first[3:])
    assert not np.array_equal(second[6:], second[3:6])
    np.testing.assert_array_equal(second[6:].transpose(1, 2, 0), raw_frame(raw.physics, 0))  # rendered after repeats
    np.testing.assert_array_equal(env.render(), second[6:].transpose(1, 2, 0))
    env.close()


def test_frame_stack_one_and_custom_size() -> None:
    env = DMCEnv("cartpole", "swingup", pixels=True, frame_stack=1, height=64, width=96)
    observation, _ = env.reset(seed=0)
    assert observation.shape == (3, 64, 96) == env.observation_space.shape
    env.close()


def test_quadruped_uses_camera_2() -> None:
    env = DMCEnv("quadruped", "walk", pixels=True)
    assert env.camera_id == 2
    observation, _ = env.reset(seed=0)
    np.testing.assert_array_equal(observation[6:].transpose(1, 2, 0), raw_frame(env.physics, 2))
    assert not np.array_equal(observation[6:].transpose(1, 2, 0), raw_frame(env.physics, 0))
    env.close()


def test_render_qualities() -> None:
    frames = {}
    for quality in hpg_envs.common.RENDER_QUALITIES:
        env = DMCEnv("cartpole", "swingup", pixels=True, render_quality=quality)
        frames[quality] = env.reset(seed=0)[0]
        model = env.physics.model
        if quality == "fast":
            assert model.vis.quality.shadowsize == hpg_envs.common.FAST_SHADOW_SIZE
        if quality == "fastest":
            assert not model.light_castshadow.any() and model.vis.quality.offsamples == 0
        env.close()
    assert frames["standard"].shape == frames["fastest"].shape
    assert not np.array_equal(frames["standard"], frames["fastest"])
    mean_difference = np.abs(frames["standard"].astype(float) - frames["fast"].astype(float)).mean()
    assert mean_difference < 0.5  # same look (measured ~0.01 on the 0-255 scale), softer shadow edges


def test_state_env_renders() -> None:
    env = gym.make("DMC-cheetah-run-v0", render_mode="rgb_array", height=48, width=64)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_bad_inputs_name_the_valid_choices() -> None:
    with pytest.raises(ValueError, match=r"valid domains: \[.*'cartpole'"):
        hpg_envs.make_dmc("cartpol", "swingup")
    with pytest.raises(ValueError, match=r"valid tasks: \['balance'"):
        hpg_envs.make_dmc("cartpole", "swing")
    with pytest.raises(ValueError, match="valid domains"):
        DMCEnv("nope", "swingup")
    with pytest.raises(ValueError, match=r"camera_id must be one of \[-1, 0, 1"):
        DMCEnv("cartpole", "swingup", pixels=True, camera_id=5)
    with pytest.raises(ValueError, match="height must be an int in"):
        DMCEnv("cartpole", "swingup", pixels=True, height=0)
    with pytest.raises(ValueError, match="render_quality must be one of"):
        DMCEnv("cartpole", "swingup", render_quality="ultra")
    with pytest.raises(ValueError, match="frame_stack"):
        DMCEnv("cartpole", "swingup", pixels=True, frame_stack=0)
    with pytest.raises(ValueError, match="action_repeat"):
        DMCEnv("cartpole", "swingup", action_repeat=0)
    with pytest.raises(ValueError, match="random"):
        DMCEnv("cartpole", "swingup", task_kwargs={"random": 1})
    with pytest.raises(gym.error.Error):
        gym.make("DMC-cartpole-nope-v0")
    env = DMCEnv("cartpole", "swingup", pixels=True, camera_id="lookatcart")  # camera names work too
    assert env.reset(seed=0)[0].shape == (9, 84, 84)
    with pytest.raises(RuntimeError, match="reset"):
        DMCEnv("cartpole", "swingup").step(np.zeros(1))
    env.close()
    env.close()  # closing twice is fine


@pytest.mark.parametrize("domain, task", suite.ALL_TASKS)
def test_every_state_task_constructs_steps_and_passes_check_env(domain: str, task: str) -> None:
    env = hpg_envs.make_dmc(domain, task)
    dm_env = env.unwrapped.dm_env
    size = sum(int(np.prod(spec.shape)) for spec in dm_env.observation_spec().values())
    assert env.observation_space.shape == (size,) and env.action_space.shape == dm_env.action_spec().shape
    observation, _ = env.reset(seed=0)
    assert observation.shape == (size,)
    for _ in range(2):
        observation, reward, *_ = env.step(env.action_space.sample())
        assert np.isfinite(reward) and observation.dtype == np.float32
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check_env(env.unwrapped, skip_render_check=True, skip_close_check=True)
        sb3_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("domain, task", [("cartpole", "swingup"), ("ball_in_cup", "catch")])
def test_check_env_pixels(domain: str, task: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = DMCEnv(domain, task, pixels=True, render_mode="rgb_array", render_quality="fastest")
        gym_check_env(env, skip_close_check=True)
        sb3_check_env(env)
        env.close()


def test_frame_stack_one_with_sb3_vec_frame_stack_matches_the_builtin_stack() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    kwargs = {"pixels": True, "render_quality": "fastest"}
    builtin = DMCEnv("cartpole", "swingup", frame_stack=3, **kwargs)
    stacked = VecFrameStack(DummyVecEnv([lambda: DMCEnv("cartpole", "swingup", frame_stack=1, **kwargs)]), 3, "first")
    assert stacked.observation_space.shape == builtin.observation_space.shape
    builtin.reset(seed=0)
    stacked.seed(0)
    stacked.reset()
    action = np.array([0.5], dtype=np.float32)
    for _ in range(2):  # VecFrameStack pads the reset stack with zeros, the env with copies: equal after 2 steps
        expected, *_ = builtin.step(action)
        observation, *_ = stacked.step(action[None])
    np.testing.assert_array_equal(observation[0], expected)
    builtin.close()
    stacked.close()
