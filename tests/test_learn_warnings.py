"""
No silent runs: a ``learn()`` call that ends before the first update says so (``learn(500)`` with
``learning_starts=2000`` used to train nothing and say nothing), and ``last_train_logs`` exists, empty, from
construction (it used to raise ``AttributeError`` until the first update), also after ``load``.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import pytest
from toy_envs import PointImageEnv

from sb3_hpg import DBC, SACAE, DeepMDP, DrQ, DrQV2, HomomorphicSAC, HomomorphicTD3

STATE_ALGOS = (HomomorphicTD3, HomomorphicSAC, DrQV2, DrQ)
SMALL = {
    HomomorphicTD3: dict(net_arch=[16], homomorphism_net_arch=[16], abstract_state_dim=4),
    HomomorphicSAC: dict(net_arch=[16], homomorphism_net_arch=[16], abstract_state_dim=4),
    DrQV2: dict(net_arch=[16]),
    DrQ: dict(net_arch=[16]),
}


def nothing_trained(caught: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in caught if "before the first update" in str(w.message)]


@pytest.mark.parametrize("algo_class", STATE_ALGOS, ids=lambda c: c.__name__)
def test_a_learn_call_before_the_first_update_warns(algo_class, tmp_path) -> None:
    model = algo_class("MlpPolicy", gym.make("Pendulum-v1"), batch_size=8, policy_kwargs=SMALL[algo_class], seed=0)
    assert model.last_train_logs == {}  # from construction
    starts = model.learning_starts
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(20)
    (message,) = nothing_trained(caught)
    assert f"{algo_class.__name__}.learn(total_timesteps=20) ended at 20 env steps" in message
    assert f"learning_starts={starts}" in message and f"total_timesteps > {starts}" in message
    assert caught[0].filename == __file__  # points at the caller's line
    assert model.last_train_logs == {}
    model.save(tmp_path / "model.zip")
    assert algo_class.load(tmp_path / "model.zip").last_train_logs == {}
    # past learning_starts: updates, no warning, and the logs are there
    model.learning_starts = 30
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(20, reset_num_timesteps=False)
    assert nothing_trained(caught) == [] and model._n_updates > 0 and "critic_loss" in model.last_train_logs


@pytest.mark.parametrize("algo_class", (DBC, DeepMDP, SACAE), ids=lambda c: c.__name__)
def test_the_baselines_warn_too(algo_class) -> None:
    policy_kwargs = dict(net_arch=[16], representation_net_arch=[8], features_extractor_kwargs=dict(features_dim=8))
    model = algo_class(
        "CnnPolicy", PointImageEnv(size=16, max_steps=20), learning_starts=100, batch_size=8, buffer_size=200,
        policy_kwargs=policy_kwargs, seed=0,
    )  # fmt: skip
    assert model.last_train_logs == {}
    with pytest.warns(UserWarning, match=r"learn\(total_timesteps=10\).*learning_starts=100"):
        model.learn(10)
