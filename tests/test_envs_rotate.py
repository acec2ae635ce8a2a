"""Rotate Suite: reward at the goal and at symmetric orientations, levels, post-action reward, physics, API."""

from __future__ import annotations

import itertools
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import hpg_envs
from hpg_envs.rotate import (
    DEFAULT_RGBA,
    DEFAULT_SIZES,
    RotateEnv,
    cube_rotations,
    matrix_to_quaternion,
    object_symmetry_group,
    pixel_distance,
    quaternion_to_matrix,
    rotate_reward,
    rotation_angle,
    sample_object_size,
    symmetric_goal_distance,
)

OBJECTS = hpg_envs.ROTATE_OBJECTS
#: Reward at an orientation that renders like the goal: exactly 0 at the goal; tessellation and the shadow
#: map leave a mean pixel difference <= 0.1 (reward >= -0.01, measured) at symmetric orientations of the
#: round objects. A 0.05 rad tilt already costs about -0.07.
SYMMETRIC_REWARD_TOLERANCE = 0.02


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * skew + (1 - math.cos(angle)) * skew @ skew


@pytest.fixture(scope="module")
def easy_envs() -> dict[str, RotateEnv]:
    envs = {name: RotateEnv(name, "easy") for name in OBJECTS}
    for env in envs.values():
        env.reset(seed=0)
    yield envs
    for env in envs.values():
        env.close()


def reward_at(env: RotateEnv, orientation: np.ndarray) -> float:
    env.set_orientation(orientation)
    return env.reward_from_frame(env.current_frame())


@pytest.mark.parametrize("object_name", OBJECTS)
def test_reward_is_zero_at_goal_and_symmetric_orientations(easy_envs: dict[str, RotateEnv], object_name: str) -> None:
    env = easy_envs[object_name]
    assert reward_at(env, np.eye(3)) == 0.0
    group = env.symmetry_group(num_angles=5)
    assert len(group) == (24 if object_name == "box" else 10)
    rng = np.random.default_rng(0)
    elements = [*group, *(env.sample_symmetry(rng) for _ in range(3))]
    rewards = [reward_at(env, element) for element in elements]
    assert min(rewards) > -SYMMETRIC_REWARD_TOLERANCE, rewards
    # non-symmetric orientations are clearly penalised, even a small tilt
    assert reward_at(env, rotation_about([1, 0, 0], 0.05)) < -2 * SYMMETRIC_REWARD_TOLERANCE
    assert reward_at(env, rotation_about([1, 0, 0], 0.3)) < -0.2


@pytest.mark.parametrize("object_name", OBJECTS)
def test_reward_falls_with_rotation_angle(easy_envs: dict[str, RotateEnv], object_name: str) -> None:
    env = easy_envs[object_name]
    angles = [0.0, 0.05, 0.1, 0.2, 0.4]
    for axis in ([1.0, 0.0, 0.0], [0.6, 0.8, 0.0], [0.3, 1.0, 0.2]):
        rewards = [reward_at(env, rotation_about(axis, angle)) for angle in angles]
        assert all(a > b for a, b in itertools.pairwise(rewards)), rewards
        distances = [symmetric_goal_distance(object_name, rotation_about(axis, angle)) for angle in angles]
        assert all(a < b for a, b in itertools.pairwise(distances))
        if object_name == "box" or axis[2] == 0.0:  # a tilt away from the axis counts fully
            np.testing.assert_allclose(distances, angles, atol=1e-6)
        else:  # the part of the rotation about the symmetry axis does not count
            assert all(d < a for d, a in zip(distances[1:], angles[1:], strict=True))


def test_symmetry_groups() -> None:
    cube = cube_rotations()
    assert cube.shape == (24, 3, 3)
    np.testing.assert_allclose(cube[0], np.eye(3))
    assert len({tuple(np.round(m, 6).ravel()) for m in cube}) == 24
    keys = {tuple(np.round(m, 6).ravel()) for m in cube}
    for a in cube[::5]:  # closed under composition
        for b in cube:
            assert tuple(np.round(a @ b, 6).ravel()) in keys
    for name in ("cylinder", "capsule", "ellipsoid"):
        group = object_symmetry_group(name, num_angles=6)
        assert group.shape == (12, 3, 3)
        np.testing.assert_allclose(np.abs(group[:, 2, 2]), 1.0)  # axis mapped to ±axis
        np.testing.assert_allclose(group[:6, 2, 2], 1.0)
        np.testing.assert_allclose(group[6:, 2, 2], -1.0)  # the flip
        np.testing.assert_allclose(np.linalg.det(group), 1.0)
        assert all(symmetric_goal_distance(name, g) < 1e-7 for g in group)
    assert all(symmetric_goal_distance("box", g) < 1e-6 for g in cube)
    assert "SO(2)" in RotateEnv("cylinder").symmetry_description


def test_quaternion_conversions() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        matrix = rotation_about(rng.standard_normal(3), rng.uniform(0, math.pi))
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(matrix)), matrix, atol=1e-12)
        assert rotation_angle(matrix @ matrix.T) == pytest.approx(0.0, abs=1e-6)


def test_pixel_distance_uses_signed_arithmetic() -> None:
    dark = np.zeros((4, 4, 3), dtype=np.uint8)
    bright = np.full((4, 4, 3), 255, dtype=np.uint8)
    assert pixel_distance(dark, bright) == 255.0  # uint8 subtraction would give 1 (0 - 255 wraps to 1)
    assert pixel_distance(bright, dark) == 255.0
    mixed = dark.copy()
    mixed[0, 0] = 10
    assert pixel_distance(mixed, dark) == pixel_distance(dark, mixed) == pytest.approx(10 * 3 / 48)
    assert rotate_reward(dark, bright) == pytest.approx(-math.tanh(25.5))


def test_env_reward_is_symmetric_float_difference(easy_envs: dict[str, RotateEnv]) -> None:
    env = easy_envs["box"]
    env.set_orientation(rotation_about([1, 1, 0], 0.5))
    frame, goal = env.current_frame(), env.goal_frame
    exact = float(np.mean(np.abs(frame.astype(np.float64) - goal.astype(np.float64))))
    assert env.reward_from_frame(frame) == pytest.approx(-math.tanh(0.1 * exact), abs=1e-12)
    wrapped = float(np.mean(frame - goal))  # the authors' uint8 subtraction, for contrast
    assert abs(wrapped - exact) > 1.0


def test_reward_uses_the_frame_after_the_action() -> None:
    env = RotateEnv("box", "easy")
    observation, info = env.reset(seed=1)
    assert info["pixel_distance"] == pytest.approx(pixel_distance(observation[-3:].transpose(1, 2, 0), env.goal_frame))
    for _ in range(5):
        previous = observation
        observation, reward, terminated, truncated, info = env.step(np.array([1.0, -1.0, 1.0], dtype=np.float32))
        newest = np.ascontiguousarray(observation[-3:].transpose(1, 2, 0))
        assert reward == pytest.approx(env.reward_from_frame(newest), abs=1e-12)
        assert reward != pytest.approx(env.reward_from_frame(previous[-3:].transpose(1, 2, 0)), abs=1e-6)
        assert not terminated and not truncated
    env.close()


def test_frame_stack_and_observation_space() -> None:
    env = RotateEnv("capsule", "easy", render_mode="rgb_array")
    observation, _ = env.reset(seed=2)
    assert observation.shape == (9, 84, 84) and observation.dtype == np.uint8
    assert np.array_equal(observation[:3], observation[3:6]) and np.array_equal(observation[3:6], observation[6:])
    action = np.array([0.0, 1.0, 0.0], dtype=np.float32)
    after_one, *_ = env.step(action)
    after_two, *_ = env.step(action)
    np.testing.assert_array_equal(after_two[:6], after_one[3:])
    assert not np.array_equal(after_two[6:], after_two[3:6])
    np.testing.assert_array_equal(env.render(), after_two[6:].transpose(1, 2, 0))
    env.close()
    single = RotateEnv("box", frame_stack=1, height=64, width=48)
    assert single.reset(seed=0)[0].shape == (3, 64, 48)
    single.close()


def test_levels_draw_shape_and_colour_from_the_seeded_rng() -> None:
    episodes: dict[str, list[tuple]] = {}
    for level in hpg_envs.ROTATE_LEVELS:
        env = RotateEnv("cylinder", level)
        env.reset(seed=7)
        draws = [(env.object_size, env.object_rgba, env.goal_frame)]
        env.reset()
        draws.append((env.object_size, env.object_rgba, env.goal_frame))
        twin = RotateEnv("cylinder", level)
        twin.reset(seed=7)
        assert twin.object_size == draws[0][0] and twin.object_rgba == draws[0][1]
        np.testing.assert_array_equal(twin.goal_frame, draws[0][2])
        episodes[level] = draws
        env.close()
        twin.close()
    (size_a, rgba_a, goal_a), (size_b, rgba_b, goal_b) = episodes["easy"]
    assert size_a == size_b == DEFAULT_SIZES["cylinder"] and rgba_a == rgba_b == DEFAULT_RGBA
    np.testing.assert_array_equal(goal_a, goal_b)
    (size_a, rgba_a, goal_a), (size_b, rgba_b, goal_b) = episodes["medium"]
    assert size_a != size_b and rgba_a == rgba_b == DEFAULT_RGBA
    assert not np.array_equal(goal_a, goal_b)  # the goal image shows the episode's shape
    (size_a, rgba_a, _), (size_b, rgba_b, _) = episodes["hard"]
    assert size_a != size_b and rgba_a != rgba_b


def test_shape_ranges_and_mass_properties() -> None:
    rng = np.random.default_rng(0)
    boxes = np.array([sample_object_size("box", rng) for _ in range(200)])
    assert np.all((boxes >= 0.15) & (boxes <= 0.30)) and np.all(boxes[:, 0] == boxes[:, 2])
    rods = np.array([sample_object_size("capsule", rng) for _ in range(200)])
    assert np.all((rods[:, 0] >= 0.15) & (rods[:, 0] <= 0.25) & (rods[:, 1] >= 0.25) & (rods[:, 1] <= 0.45))
    ellipsoids = np.array([sample_object_size("ellipsoid", rng) for _ in range(200)])
    assert np.all(ellipsoids[:, 0] == ellipsoids[:, 1]) and np.all(
        (ellipsoids[:, 2] >= 0.4) & (ellipsoids[:, 2] <= 0.6)
    )
    env = RotateEnv("cylinder", "medium")
    env.reset(seed=4)
    radius, half_length = env.object_size
    inertia = env.physics.named.model.body_inertia["object"]
    transverse = (3 * radius**2 + (2 * half_length) ** 2) / 12  # mass 1
    np.testing.assert_allclose(sorted(inertia), sorted([transverse, transverse, radius**2 / 2]), rtol=1e-6)
    assert env.physics.named.model.body_mass["object"] == pytest.approx(1.0)
    np.testing.assert_allclose(env.physics.named.model.geom_size["object"][:2], [radius, half_length])
    env.close()


def test_torques_act_about_world_axes_without_gravity() -> None:
    env = RotateEnv("box", "easy", action_repeat=1)
    env.reset(seed=0)
    tilted = rotation_about([1.0, 2.0, 0.5], 1.0)
    env.set_orientation(tilted)
    for _ in range(3):
        env.step(np.zeros(3, dtype=np.float32))
    np.testing.assert_allclose(env.rotation_matrix, tilted, atol=1e-12)  # nothing moves without torque
    env.step(np.array([0.0, 0.0, 1.0], dtype=np.float32))
    world_angular_velocity = env.rotation_matrix @ env.physics.data.qvel  # qvel is in the body frame
    assert world_angular_velocity[2] > 0
    np.testing.assert_allclose(world_angular_velocity[:2], 0.0, atol=1e-9)
    # first step from rest: dω = τ / I · dt with τ = 0.1 N·m, I = 2/3 · 0.25² (cube of half-side 0.25, mass 1)
    assert world_angular_velocity[2] == pytest.approx(0.1 / (2 / 3 * 0.25**2) * 0.01, rel=0.02)
    env.close()


def test_out_of_range_actions_are_clipped_and_bad_shapes_rejected() -> None:
    env_a, env_b = RotateEnv("ellipsoid"), RotateEnv("ellipsoid")
    env_a.reset(seed=5)
    env_b.reset(seed=5)
    obs_a, reward_a, *_ = env_a.step(np.array([4.0, -9.0, 0.5], dtype=np.float32))
    obs_b, reward_b, *_ = env_b.step(np.array([1.0, -1.0, 0.5], dtype=np.float32))
    np.testing.assert_array_equal(obs_a, obs_b)
    assert reward_a == reward_b
    with pytest.raises(ValueError, match="shape"):
        env_a.step(np.zeros(2))
    with pytest.raises(ValueError, match="object_name"):
        RotateEnv("sphere")
    with pytest.raises(ValueError, match="level"):
        RotateEnv("box", "extreme")
    with pytest.raises(ValueError, match="render_quality"):
        RotateEnv("box", render_quality="ultra")
    env_a.close()
    env_b.close()


def test_truncation_after_the_control_step_budget() -> None:
    assert RotateEnv("box").max_episode_steps == 1000
    assert RotateEnv("box", action_repeat=3).max_episode_steps == 667
    env = RotateEnv("box", episode_control_steps=9, action_repeat=2)
    env.reset(seed=0)
    flags = [env.step(np.zeros(3, dtype=np.float32))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3, dtype=np.float32))
    env.close()


def test_seeded_episodes_are_reproducible() -> None:
    env_a, env_b = RotateEnv("capsule", "hard"), RotateEnv("capsule", "hard")
    obs_a, _ = env_a.reset(seed=11)
    obs_b, _ = env_b.reset(seed=11)
    np.testing.assert_array_equal(obs_a, obs_b)
    actions = np.random.default_rng(0).uniform(-1, 1, (4, 3)).astype(np.float32)
    for action in actions:
        step_a, step_b = env_a.step(action), env_b.step(action)
        np.testing.assert_array_equal(step_a[0], step_b[0])
        assert step_a[1] == step_b[1]
    assert not np.array_equal(env_a.reset(seed=12)[0], obs_a)
    env_a.close()
    env_b.close()


def test_registered_ids_and_check_env() -> None:
    assert len(hpg_envs.ROTATE_IDS) == 12
    env = gym.make("Rotate-box-medium-v0", render_mode="rgb_array")
    assert env.unwrapped.object_name == "box" and env.unwrapped.level == "medium"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped)
    env.close()
