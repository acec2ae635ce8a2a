"""3D mountain car: dynamics against the equations, goal rule, y-symmetry, ground-truth homomorphism, API."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import hpg_envs  # noqa: F401  (registers the ids)
from hpg_envs.mountain_car import (
    GOAL_HEIGHT,
    MountainCar3DEnv,
    abstract_step_dynamics,
    goal_reached,
    step_dynamics,
    step_reward,
    surface_height,
    translate_y,
    true_homomorphism,
)


def bang_bang(velocity_x: float) -> np.ndarray:
    """Push along vx (right when at rest), no y action."""
    return np.array([1.0 if velocity_x >= 0 else -1.0, 0.0], dtype=np.float32)


def test_one_step_matches_the_equations() -> None:
    state = np.array([-0.5, 0.3, 0.01, -0.02])
    next_state = step_dynamics(state, np.array([0.5, -1.0]))
    vx = 0.01 + 0.0015 * 0.5 - 0.0025 * math.cos(3 * -0.5)
    vy = -0.02 - 0.0015
    np.testing.assert_allclose(next_state, [-0.5 + vx, 0.3 + vy, vx, vy], rtol=0, atol=1e-15)
    # the same step as plain numbers: cos(-1.5) = 0.0707372...
    np.testing.assert_allclose(next_state, [-0.4894268430, 0.2785, 0.0105731570, -0.0215], atol=1e-9)


def test_speed_clipping() -> None:
    top = math.pi / 6  # cos(3x) = 0: no gravity term
    fast = step_dynamics(np.array([top, 0.0, 0.0695, -0.0695]), np.array([1.0, -1.0]))
    assert fast[2] == pytest.approx(0.07, abs=1e-15) and fast[3] == pytest.approx(-0.07, abs=1e-15)
    np.testing.assert_allclose(fast[:2], [top + 0.07, -0.07])


def test_left_wall_zeroes_vx_and_right_wall_clips_x() -> None:
    at_left = step_dynamics(np.array([-1.19, 0.0, -0.05, 0.0]), np.array([-1.0, 0.0]))
    assert at_left[0] == -1.2 and at_left[2] == 0.0
    at_right = step_dynamics(np.array([0.59, 0.0, 0.05, 0.0]), np.array([1.0, 0.0]))
    assert at_right[0] == 0.6 and at_right[2] > 0.0  # SPEC: only the left wall zeroes vx


@pytest.mark.parametrize("y, vy, ay", [(1.19, 0.05, 1.0), (-1.19, -0.05, -1.0)])
def test_y_walls_zero_vy(y: float, vy: float, ay: float) -> None:
    next_state = step_dynamics(np.array([-0.5, y, 0.0, vy]), np.array([0.0, ay]))
    assert abs(next_state[1]) == 1.2 and next_state[3] == 0.0
    # moving away from the wall is kept
    away = step_dynamics(np.array([-0.5, math.copysign(1.2, y), 0.0, -vy]), np.array([0.0, -ay]))
    assert away[3] == pytest.approx(-vy - 0.0015 * ay)


def test_goal_rule() -> None:
    assert math.isclose(GOAL_HEIGHT, 0.45 * math.sin(1.35) + 0.55)
    assert goal_reached(np.array([0.46, 0.0, 0.01, 0.0]))
    assert goal_reached(np.array([0.45, 0.0, 0.0, 0.0]))
    assert not goal_reached(np.array([0.46, 0.0, -0.001, 0.0]))  # must be moving right (or at rest)
    assert not goal_reached(np.array([0.44, 0.0, 0.01, 0.0]))
    # default: vy does not matter (keeps the y-symmetry); authors' rule: vy >= 0 required
    moving_down = np.array([0.46, 0.0, 0.01, -0.03])
    assert goal_reached(moving_down)
    assert not goal_reached(moving_down, require_nonnegative_vy=True)
    batch = np.array([[0.46, 0.0, 0.01, 0.0], [0.0, 0.0, 0.01, 0.0]])
    np.testing.assert_array_equal(goal_reached(batch), [True, False])


def test_reward_penalises_ax_only() -> None:
    assert step_reward(np.array([0.5, 1.0]), False) == pytest.approx(-0.025)
    assert step_reward(np.array([0.0, -1.0]), False) == 0.0
    assert step_reward(np.array([1.0, 0.0]), True) == pytest.approx(99.9)
    assert step_reward(np.array([3.0, 0.0]), False) == pytest.approx(-0.1)  # clipped ax


def test_env_step_matches_dynamics_and_clips_actions() -> None:
    env = MountainCar3DEnv()
    env.reset(seed=0)
    env.set_state(np.array([-0.3, 0.2, 0.01, 0.02]))
    observation, reward, terminated, truncated, info = env.step(np.array([5.0, -7.0]))
    expected = step_dynamics(np.array([-0.3, 0.2, 0.01, 0.02]), np.array([1.0, -1.0]))
    np.testing.assert_allclose(info["state"], expected)
    np.testing.assert_allclose(observation, expected.astype(np.float32))
    assert observation.dtype == np.float32
    assert reward == pytest.approx(-0.1) and not terminated and not truncated
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0]))


def test_y_translation_is_a_symmetry() -> None:
    rng = np.random.default_rng(0)
    n = 256
    states = np.stack(
        [
            rng.uniform(-1.2, 0.6, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-0.07, 0.07, n),
            rng.uniform(-0.05, 0.05, n),
        ],
        axis=-1,
    )
    actions = rng.uniform(-1, 1, (n, 2))
    shift = 0.4  # |y + shift| stays < 1.2 for this step, no wall
    next_states = step_dynamics(states, actions)
    np.testing.assert_allclose(step_dynamics(translate_y(states, shift), actions), translate_y(next_states, shift))
    rewards = step_reward(actions, goal_reached(next_states))
    shifted_rewards = step_reward(actions, goal_reached(step_dynamics(translate_y(states, shift), actions)))
    np.testing.assert_array_equal(rewards, shifted_rewards)


def test_x_dynamics_ignore_y_vy_and_ay_even_at_walls() -> None:
    rng = np.random.default_rng(1)
    n = 256
    x, vx, ax = rng.uniform(-1.2, 0.6, n), rng.uniform(-0.07, 0.07, n), rng.uniform(-1, 1, n)
    base = step_dynamics(np.stack([x, np.zeros(n), vx, np.zeros(n)], -1), np.stack([ax, np.zeros(n)], -1))
    other = step_dynamics(
        np.stack([x, rng.uniform(-1.2, 1.2, n), vx, rng.uniform(-0.07, 0.07, n)], -1),
        np.stack([ax, rng.uniform(-1, 1, n)], -1),
    )
    np.testing.assert_array_equal(base[:, [0, 2]], other[:, [0, 2]])


def test_true_homomorphism_commutes_with_dynamics_and_reward() -> None:
    rng = np.random.default_rng(2)
    n = 512
    states = np.stack(
        [
            rng.uniform(-1.2, 0.6, n),
            rng.uniform(-1.2, 1.2, n),
            rng.uniform(-0.07, 0.07, n),
            rng.uniform(-0.07, 0.07, n),
        ],
        axis=-1,
    )
    actions = rng.uniform(-1, 1, (n, 2))
    abstract_states, abstract_actions = true_homomorphism(states, actions)
    assert abstract_states.shape == (n, 2) and abstract_actions.shape == (n, 1)
    np.testing.assert_array_equal(abstract_states, states[:, [0, 2]])
    np.testing.assert_array_equal(abstract_actions, actions[:, [0]])
    next_abstract = true_homomorphism(step_dynamics(states, actions), actions)[0]
    np.testing.assert_array_equal(abstract_step_dynamics(abstract_states, abstract_actions), next_abstract)
    # the reward is a function of the abstract pair: the 2D car reaches the goal iff the 3D one does
    goal_3d = goal_reached(step_dynamics(states, actions))
    goal_2d = (surface_height(next_abstract[:, 0]) >= GOAL_HEIGHT) & (next_abstract[:, 1] >= 0)
    np.testing.assert_array_equal(goal_3d, goal_2d)
    # batched leading dimensions and dtype are kept; the env exposes the same map
    obs = states.reshape(8, 64, 4).astype(np.float32)
    s_bar, a_bar = MountainCar3DEnv.true_homomorphism(obs, actions.reshape(8, 64, 2).astype(np.float32))
    assert s_bar.shape == (8, 64, 2) and a_bar.shape == (8, 64, 1) and s_bar.dtype == np.float32
    with pytest.raises(ValueError):
        true_homomorphism(states[:, :3], actions)


def test_bang_bang_reaches_goal_in_about_106_steps() -> None:
    env = MountainCar3DEnv()
    env.reset(seed=0)
    env.set_state(np.array([-0.5, -0.5, 0.0, 0.0]))
    observation = env.state.astype(np.float32)
    total, steps = 0.0, 0
    terminated = truncated = False
    while not (terminated or truncated):
        observation, reward, terminated, truncated, info = env.step(bang_bang(float(observation[2])))
        total += reward
        steps += 1
    assert terminated and not truncated and info["is_success"]
    assert steps == 106
    assert total == pytest.approx(100 - 0.1 * 106)  # 89.4
    for seed in range(5):  # random starts: ~106 steps, return ~89
        observation, _ = env.reset(seed=seed)
        total, steps, done = 0.0, 0, False
        while not done:
            observation, reward, terminated, truncated, _ = env.step(bang_bang(float(observation[2])))
            total, steps, done = total + reward, steps + 1, terminated or truncated
        assert terminated and 100 <= steps <= 115 and 88.4 <= total <= 90.0


def test_time_limit_truncates() -> None:
    env = MountainCar3DEnv()
    env.reset(seed=3)
    for step in range(1, 1001):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))  # never escapes the valley
        assert not terminated
        assert truncated == (step == 1000)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    short = MountainCar3DEnv(max_episode_steps=5)
    short.reset(seed=0)
    assert [short.step(np.zeros(2))[3] for _ in range(5)] == [False] * 4 + [True]


def test_reset_is_seeded_and_in_the_start_range() -> None:
    env_a, env_b = MountainCar3DEnv(), MountainCar3DEnv()
    starts = []
    for seed in range(20):
        obs_a, _ = env_a.reset(seed=seed)
        obs_b, _ = env_b.reset(seed=seed)
        np.testing.assert_array_equal(obs_a, obs_b)
        starts.append(obs_a)
    starts = np.array(starts)
    assert np.all((starts[:, :2] >= -0.6) & (starts[:, :2] <= -0.4)) and np.all(starts[:, 2:] == 0)
    assert len(np.unique(starts[:, 0])) == 20
    np.testing.assert_array_equal(env_a.reset()[0], env_b.reset()[0])  # unseeded resets continue the stream


def test_pixel_variant_shows_x_and_y() -> None:
    env = gym.make("MountainCar3D-pixels-v0", render_mode="rgb_array")
    observation, info = env.reset(seed=0)
    assert observation.shape == (9, 84, 84) and observation.dtype == np.uint8
    assert np.array_equal(observation[:3], observation[6:])
    car = env.unwrapped

    def car_centre(frame: np.ndarray) -> np.ndarray:
        orange = (frame[..., 0] > 200) & (frame[..., 1] > 80) & (frame[..., 1] < 160) & (frame[..., 2] < 60)
        rows, cols = np.nonzero(orange)
        return np.array([cols.mean(), rows.mean()])

    car.set_state(np.array([-0.5, 0.0, 0.0, 0.0]))
    centre = car_centre(car.frame())
    car.set_state(np.array([0.0, 0.0, 0.0, 0.0]))
    right = car_centre(car.frame())
    car.set_state(np.array([-0.5, 0.6, 0.0, 0.0]))
    up = car_centre(car.frame())
    assert right[0] - centre[0] == pytest.approx(0.5 / 1.9 * 84, abs=1.0) and abs(right[1] - centre[1]) < 0.5
    assert centre[1] - up[1] == pytest.approx(0.6 / 2.5 * 84, abs=1.0) and abs(up[0] - centre[0]) < 0.5
    np.testing.assert_array_equal(env.render(), car.frame())
    car.set_state(info["state"])
    first, *_ = env.step(np.array([1.0, 1.0], dtype=np.float32))
    second, *_, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
    np.testing.assert_array_equal(second[:6], first[3:])  # the stack shifts by one frame
    assert not np.array_equal(second[3:6], second[6:])  # the car moved
    assert "state" in info and info["state"].shape == (4,)


def test_state_variant_renders() -> None:
    env = gym.make("MountainCar3D-v0", render_mode="rgb_array", height=60, width=90)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (60, 90, 3) and frame.dtype == np.uint8


@pytest.mark.parametrize("env_id", ["MountainCar3D-v0", "MountainCar3D-pixels-v0"])
def test_check_env(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(env_id).unwrapped)
