"""Shared helpers of the algorithm tests: tiny models, parameter snapshots, gradient checks, bad envs."""

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from toy_envs import PointImageEnv

SMALL_MLP = dict(net_arch=[32, 32], homomorphism_net_arch=[32], abstract_state_dim=8)
SMALL_CNN = dict(SMALL_MLP, features_extractor_kwargs=dict(features_dim=16))


def make_model(
    algo_class: type[OffPolicyAlgorithm], pixels: bool = True, n_steps: int = 3, learning_starts: int = 64, **kwargs
) -> OffPolicyAlgorithm:
    """A small DHPG model on a 16x16 frame-stacked image env (pixels) or Pendulum (states)."""
    env = PointImageEnv(size=16, max_steps=20) if pixels else gym.make("Pendulum-v1")
    policy_kwargs = dict(SMALL_CNN if pixels else SMALL_MLP, **kwargs.pop("policy_kwargs", {}))
    return algo_class(
        "CnnPolicy" if pixels else "MlpPolicy",
        env,
        n_steps=n_steps,
        learning_starts=learning_starts,
        batch_size=16,
        buffer_size=500,
        policy_kwargs=policy_kwargs,
        seed=0,
        **kwargs,
    )


def filled(model: OffPolicyAlgorithm, steps: int = 100) -> OffPolicyAlgorithm:
    """Collect random transitions without training (learning_starts > steps)."""
    model.learning_starts = steps + 1
    model.learn(steps)
    return model


def params(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def changed(before: list[th.Tensor], module: th.nn.Module) -> bool:
    return any(not th.equal(b, p) for b, p in zip(before, module.parameters(), strict=True))


def grads_nonzero(module: th.nn.Module) -> bool:
    return any(p.grad is not None and p.grad.abs().sum() > 0 for p in module.parameters())


def zero_grads(model: OffPolicyAlgorithm) -> None:
    for p in model.policy.parameters():
        p.grad = None


class DictObsEnv(gym.Env):
    observation_space = spaces.Dict({"a": spaces.Box(-1, 1, (2,)), "b": spaces.Box(-1, 1, (3,))})
    action_space = spaces.Box(-1, 1, (1,))

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


class FloatImageEnv(DictObsEnv):
    observation_space = spaces.Box(0, 1, (3, 16, 16), np.float32)


def pin_statistics(model: OffPolicyAlgorithm) -> dict[str, list[float]]:
    """
    The pin of an update (the ``defaults="authors"`` tests): per parameter group of the policy (the first two parts
    of each name) and for the learned temperature where there is one, the sum and the sum of absolute values of the
    weights, to 4 significant digits -- robust to the CPU's float rounding, sensitive to any algorithmic change.
    """
    groups: dict[str, list[th.Tensor]] = {}
    for name, value in model.policy.state_dict().items():
        groups.setdefault(".".join(name.split(".")[:2]), []).append(value.detach().double().flatten())
    log_ent_coef = getattr(model, "log_ent_coef", None)
    if isinstance(log_ent_coef, th.Tensor):
        groups["log_ent_coef"] = [log_ent_coef.detach().double().flatten()]
    out = {}
    for name, values in sorted(groups.items()):
        flat = th.cat(values)
        out[name] = [float(f"{float(flat.sum()):.4g}"), float(f"{float(flat.abs().sum()):.4g}")]
    return out


def assert_pin_close(ours: dict[str, list[float]], pinned: dict[str, list[float]]) -> None:
    """Every group of a pin within 1e-3 (relative and absolute) of the recorded one."""
    assert sorted(ours) == sorted(pinned)
    for name in pinned:
        np.testing.assert_allclose(ours[name], pinned[name], rtol=1e-3, atol=1e-3, err_msg=name)
