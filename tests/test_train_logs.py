"""
``train()`` brings its logged values to the host once per call, not with an ``.item()`` per value and gradient
step (each of which would wait for the queued kernels on a GPU): counted here as ``aten::item``
calls per extra gradient step, against SB3's own TD3 / SAC.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from torch.profiler import ProfilerActivity, profile

from sb3_hpg import DBC, DeepMDP, HomomorphicSAC, HomomorphicTD3

STEPS = (2, 6)


def host_syncs(model: OffPolicyAlgorithm, gradient_steps: int) -> int:
    """``.item()`` calls made from Python (not from inside an operator: the CPU kernel of fused Adam reads its
    step count with one, which is no device sync; CUDA's fused Adam reads none)."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        model.train(gradient_steps, batch_size=32)
    return sum(
        event.name == "aten::item" and not (event.cpu_parent is not None and event.cpu_parent.name.startswith("aten::"))
        for event in prof.events()
    )


def syncs_per_step(model: OffPolicyAlgorithm) -> float:
    few, many = (host_syncs(model, n) for n in STEPS)
    return (many - few) / (STEPS[1] - STEPS[0])


def trained(algo_class: type[OffPolicyAlgorithm], **kwargs) -> OffPolicyAlgorithm:
    model = algo_class("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=50, seed=0, **kwargs)
    model.learn(60)
    return model


@pytest.mark.parametrize(
    ("algo_class", "baseline", "kwargs"),
    [
        (HomomorphicTD3, TD3, dict(diagnostics_interval=0)),
        (HomomorphicSAC, SAC, dict(diagnostics_interval=0)),
        (DBC, SAC, {}),
        (DeepMDP, SAC, {}),
    ],
    ids=["hpg_td3", "hpg_sac", "dbc", "deepmdp"],
)
def test_no_per_step_host_syncs_beyond_sb3s(algo_class, baseline, kwargs) -> None:
    model = trained(algo_class, **kwargs)
    ours, sb3 = syncs_per_step(model), syncs_per_step(trained(baseline))
    # SB3 (TD3 16.5, SAC 25 per step here) logs its losses with .item() each step, and its foreach Adam reads every
    # parameter's step counter with one (a CPU tensor: no device sync). Ours: none per gradient step for
    # HomomorphicTD3, at most one per actor update (every policy_delay steps) where an SB3 distribution checks its
    # input.
    assert ours <= 1 / model.policy_delay
    assert ours < sb3 / 10
    if algo_class is HomomorphicTD3:
        assert ours == 0


def test_logged_values_are_the_means_of_the_call() -> None:
    model = trained(HomomorphicTD3, diagnostics_interval=0, policy_delay=1)
    logs = model._new_logs()
    values = [th.tensor(1.0), th.tensor(2.0, dtype=th.float64), 4.0]
    logs["mixed"].extend(values)
    logs["tensor"].append(th.tensor([3.5]))
    model._record_train_logs(logs)
    assert model.logger.name_to_value["train/mixed"] == pytest.approx(7.0 / 3)
    assert model.last_train_logs["tensor"] == pytest.approx(3.5)
    model.learn(20, reset_num_timesteps=False)
    for key in ("critic_loss", "actor_loss", "lax_bisimulation_loss", "value_equivalence_error"):
        assert isinstance(model.last_train_logs[key], float) and np.isfinite(model.last_train_logs[key])
