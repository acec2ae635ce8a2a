"""DHPG on real dm-control tasks (physics and rendering), pixels and states, at tiny sizes."""

import gymnasium as gym
import numpy as np
import pytest

import hpg_envs  # noqa: F401
from sb3_hpg import HomomorphicSAC, HomomorphicTD3


@pytest.mark.parametrize("algo", [HomomorphicTD3, HomomorphicSAC])
def test_pixel_dmc_small_images(algo) -> None:
    env = gym.make("DMC-cartpole-swingup-pixels-v0", height=32, width=32, render_quality="fastest")
    model = algo("CnnPolicy", env, buffer_size=2000, learning_starts=100, batch_size=16, seed=0)
    model.learn(160)
    assert model.observation_space.shape == (9, 32, 32)
    assert model._n_updates == 60
    assert np.isfinite(model.logger.name_to_value["train/value_equivalence_error"])


@pytest.mark.parametrize("algo", [HomomorphicTD3, HomomorphicSAC])
def test_state_dmc(algo) -> None:
    model = algo("MlpPolicy", "DMC-walker-walk-v0", buffer_size=2000, learning_starts=100, batch_size=32, seed=0)
    model.learn(200)
    assert model.observation_space.shape == (24,) and model.action_space.shape == (6,)
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])


@pytest.mark.slow
@pytest.mark.parametrize("algo", [HomomorphicTD3, HomomorphicSAC])
def test_pixel_dmc_paper_size_with_defaults(algo) -> None:
    """The paper's observation (9x84x84, standard rendering) with the algorithm's defaults but a small buffer."""
    model = algo("CnnPolicy", "DMC-cartpole-swingup-pixels-v0", buffer_size=3000, learning_starts=2000, batch_size=64)
    model.learn(2030)
    assert model.observation_space.shape == (9, 84, 84)
    assert model._n_updates == 30
