"""
Drop-in behaviour shared by HomomorphicTD3 and HomomorphicSAC (issue 11): the replay buffer's frame layout taken
from the env, ``optimize_memory_usage``, argument checks, the caller's dicts left alone, the DrQ-v2 encoder's
initialisation. (SB3's own test files are run against both classes by ``tests/test_sb3_suite.py``, slow.)
"""

import copy
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnvBox
from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack
from toy_envs import PointImageEnv

from sb3_hpg import DrQv2Encoder, HomomorphicSAC, HomomorphicTD3

ALGOS = [HomomorphicTD3, HomomorphicSAC]
SMALL = dict(net_arch=[16], homomorphism_net_arch=[16], abstract_state_dim=4)
SMALL_CNN = dict(SMALL, features_extractor_kwargs=dict(features_dim=8))


def tiny(algo, env, policy="CnnPolicy", **kwargs):
    kwargs.setdefault("policy_kwargs", SMALL_CNN if policy == "CnnPolicy" else SMALL)
    kwargs.setdefault("learning_starts", 20)
    return algo(policy, env, buffer_size=200, batch_size=8, seed=0, **kwargs)


# ---------------------------------------------------------------------------------------------- item 1


@pytest.mark.filterwarnings("ignore:.*nothing says how")
@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("shape", [(2, 40, 40), (4, 32, 32), (10, 41, 40)])
def test_images_whose_channels_are_not_rgb_stacks_learn(algo, shape):
    """SB3's FakeImageEnv (a new random image every step): the buffer stores whole images and learn() runs."""
    env = FakeImageEnv(screen_height=shape[1], screen_width=shape[2], n_channels=shape[0], channel_first=True)
    env.action_space = spaces.Box(-1, 1, (2,), np.float32)
    model = tiny(algo, env).learn(40)
    assert (model.replay_buffer.frame_stack, model.replay_buffer.frame_channels) == (1, shape[0])
    assert model._n_updates > 0


@pytest.mark.parametrize("algo", ALGOS)
def test_frame_layout_comes_from_what_the_env_says(algo, tmp_path):
    # env.metadata (as hpg_envs' pixel envs): each frame stored once
    replay_buffer_kwargs = {}
    model = tiny(algo, PointImageEnv(size=16, max_steps=10), replay_buffer_kwargs=replay_buffer_kwargs).learn(30)
    assert (model.replay_buffer.frame_stack, model.replay_buffer.frame_channels) == (3, 3)
    assert replay_buffer_kwargs == {}  # the caller's dict is not touched
    assert model.replay_buffer.sample(4).observations.shape == (4, 9, 16, 16)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model")  # without an env: the layout was saved with the model
    assert loaded.replay_buffer.frame_stack == 3
    # SB3's VecFrameStack over single frames: the outermost stacking wins over the inner env's metadata
    venv = VecFrameStack(DummyVecEnv([lambda: PointImageEnv(size=16, frame_stack=1, max_steps=10)]), 4, "first")
    model = tiny(algo, venv).learn(30)
    assert (model.replay_buffer.frame_stack, model.replay_buffer.frame_channels) == (4, 3)
    # the user's choice wins; a wrong one is a clear error, not wrong samples
    model = tiny(algo, PointImageEnv(size=16), replay_buffer_kwargs=dict(frame_stack=1))
    assert model.replay_buffer.frame_stack == 1
    model = tiny(algo, PointImageEnv(size=16), replay_buffer_kwargs=dict(frame_stack=9))
    with pytest.raises(ValueError, match="Frame stacks do not chain"):
        model.learn(5)


@pytest.mark.parametrize("algo", ALGOS)
def test_gymnasium_frame_stack_of_states(algo):
    env = gym.wrappers.FrameStackObservation(gym.make("Pendulum-v1"), 4)
    model = tiny(algo, env, policy="MlpPolicy").learn(30)
    assert (model.replay_buffer.frame_stack, model.replay_buffer.frame_channels) == (4, 1)
    assert model.replay_buffer.sample(4).observations.shape == (4, 4, 3)


# ---------------------------------------------------------------------------------------------- item 3


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("handle_timeout_termination", [False, True])
def test_optimize_memory_usage_is_accepted_with_sb3s_warning(algo, handle_timeout_termination, recwarn):
    """As SB3's test_warn_buffer: no warning when learn() continues, SB3's warning when it starts over."""
    model = tiny(
        algo,
        IdentityEnvBox(-10, 10),
        policy="MlpPolicy",
        optimize_memory_usage=True,
        replay_buffer_kwargs=dict(handle_timeout_termination=handle_timeout_termination),
        learning_starts=10,
    )
    assert model.optimize_memory_usage and model.replay_buffer.optimize_memory_usage
    model.learn(30)
    model.learn(30, reset_num_timesteps=False)
    assert len(recwarn) == 0
    model.learn(30)  # mid-episode (IdentityEnvBox episodes have 100 steps): SB3 cuts the last trajectory
    assert len(recwarn) == 1
    assert "The last trajectory in the replay buffer will be truncated" in str(recwarn.pop(UserWarning).message)
    # the cut transition is a truncation: sampled with dones = 0
    buffer = model.replay_buffer
    cut = 59  # the last transition of the second learn()
    assert buffer.dones[cut, 0] == 1 and buffer.timeouts[cut, 0] == 1
    assert buffer._get_samples(np.array([cut]), env_indices=np.array([0])).dones.item() == 0


# ---------------------------------------------------------------------------------------------- item 5


@pytest.mark.parametrize(
    "ent_coef",
    [-1.0, 0.0, 0, math.nan, math.inf, "auto_-1", "auto_0", "auto_", "auto_x", "auto_inf", "foo", True],
)
def test_bad_ent_coef_is_refused(ent_coef):
    """(``None`` is not among them: HomomorphicSAC reads it as "the table's value", ``defaults=``.)"""
    with pytest.raises(ValueError, match="ent_coef must be 'auto', 'auto_<initial value > 0>' or a float > 0"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", ent_coef=ent_coef, buffer_size=10)


@pytest.mark.parametrize("ent_coef", ["auto", "auto_0.5", 0.2, 1, np.float32(0.1)])
def test_good_ent_coef_is_used(ent_coef):
    model = HomomorphicSAC("MlpPolicy", "Pendulum-v1", ent_coef=ent_coef, buffer_size=10)
    expected = 0.5 if ent_coef == "auto_0.5" else 1.0 if ent_coef == "auto" else float(ent_coef)
    assert model._ent_coef().item() == pytest.approx(expected)


@pytest.mark.parametrize("algo", ALGOS)
def test_learn_checks_total_timesteps(algo):
    model = tiny(algo, "Pendulum-v1", policy="MlpPolicy", learning_starts=1000)
    for bad in (-5, -1, 1.5, math.nan, math.inf, "100", None, True):
        with pytest.raises(ValueError, match="total_timesteps must be an integer >= 0"):
            model.learn(bad)
    assert model.num_timesteps == 0
    model.learn(0)
    assert model.num_timesteps == 0
    model.learn(2e1)  # an integral float, as model.learn(1e5) in many scripts
    assert model.num_timesteps == 20
    model.learn(np.int64(5), reset_num_timesteps=False)
    assert model.num_timesteps == 25


@pytest.mark.parametrize("algo", ALGOS)
def test_the_callers_dicts_are_not_changed(algo, tmp_path):
    policy_kwargs = dict(net_arch=[16], homomorphism_net_arch=[16], abstract_state_dim=4)
    replay_buffer_kwargs = dict(handle_timeout_termination=True)
    before = copy.deepcopy((policy_kwargs, replay_buffer_kwargs))
    model = tiny(
        algo, "Pendulum-v1", "MlpPolicy", policy_kwargs=policy_kwargs, replay_buffer_kwargs=replay_buffer_kwargs
    )
    model.learn(30)
    model.save(tmp_path / "model")
    algo.load(tmp_path / "model", env=model.get_env())
    assert (policy_kwargs, replay_buffer_kwargs) == before
    assert "use_sde" not in policy_kwargs


# ---------------------------------------------------------------------------------------------- item 2


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("single_critic", [False, True])
def test_load_with_the_policy_kwargs_the_model_was_built_with(algo, single_critic, tmp_path):
    """SB3's test_save_load_large_model: the stored policy_kwargs are the user's, algorithm options apart."""
    policy_kwargs = dict(net_arch=[16], homomorphism_net_arch=[16])
    if single_critic:  # the abstract dimensions must then equal the actual ones (Pendulum: 3-d state, 1-d action)
        policy_kwargs["abstract_state_dim"] = 3
    model = tiny(algo, "Pendulum-v1", "MlpPolicy", policy_kwargs=policy_kwargs, single_critic=single_critic)
    assert model.policy_kwargs == policy_kwargs
    assert model.policy.single_critic is single_critic
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model", env=model.get_env(), policy_kwargs=dict(policy_kwargs))
    assert loaded.single_critic is single_critic and loaded.policy.single_critic is single_critic
    with pytest.raises(ValueError, match="policy kwargs do not equal"):
        algo.load(tmp_path / "model", policy_kwargs=dict(policy_kwargs, net_arch=[8]))
    with pytest.raises(ValueError, match="Inconsistent single_critic"):
        algo(
            "MlpPolicy", "Pendulum-v1", policy_kwargs=dict(single_critic=not single_critic), single_critic=single_critic
        )


# ---------------------------------------------------------------------------------------------- item 4


def test_drqv2_encoder_initialisation_is_drqv2s():
    """DrQ-v2's utils.weight_init: orthogonal weights (ReLU gain for convolutions), zero biases."""
    space = spaces.Box(0, 255, (9, 32, 32), np.uint8)
    encoder = DrQv2Encoder(space, features_dim=50)
    convs = [m for m in encoder.modules() if isinstance(m, th.nn.Conv2d)]
    linears = [m for m in encoder.modules() if isinstance(m, th.nn.Linear)]
    assert len(convs) == 4 and len(linears) == 1
    for module, gain in [*((c, math.sqrt(2.0)) for c in convs), *((lin, 1.0) for lin in linears)]:
        weight = module.weight.detach().reshape(module.weight.shape[0], -1)
        rows, cols = weight.shape
        gram = weight @ weight.T if rows <= cols else weight.T @ weight
        th.testing.assert_close(gram, gain**2 * th.eye(min(rows, cols)), atol=1e-4, rtol=1e-4)
        assert th.all(module.bias == 0)
    norm = encoder.trunk[1]
    assert th.all(norm.weight == 1) and th.all(norm.bias == 0)
    # two encoders start from different weights (what SB3's target-network test can tell apart)
    other = DrQv2Encoder(space, features_dim=50)
    others = [m for m in other.modules() if isinstance(m, (th.nn.Conv2d, th.nn.Linear))]
    for a, b in zip(convs + linears, others, strict=True):
        assert not th.allclose(a.weight, b.weight)


def test_drqv2_encoder_takes_normalised_image_like_input():
    """SB3 passes normalized_image=True for normalize_images=False: float image-like input is then accepted."""
    space = spaces.Box(-10, 10, (1, 36, 36), np.float32)
    with pytest.raises(AssertionError, match="needs images"):  # also a ValueError; SB3 raises AssertionError here
        DrQv2Encoder(space)
    with pytest.raises(ValueError, match="normalize_images=False"):
        DrQv2Encoder(space)
    encoder = DrQv2Encoder(space, features_dim=8, normalized_image=True)
    assert encoder(th.zeros(2, 1, 36, 36)).shape == (2, 8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, channel_first=True)
    env.action_space = spaces.Box(-1, 1, (2,), np.float32)
    env.observation_space = spaces.Box(-10, 10, (1, 36, 36), np.float32)
    with pytest.raises(ValueError, match="needs images"):
        tiny(HomomorphicTD3, env)
    tiny(HomomorphicTD3, env, policy_kwargs=dict(SMALL_CNN, normalize_images=False)).learn(30)
