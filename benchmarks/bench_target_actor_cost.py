"""
What SB3's ``actor_target`` costs DrQV2 when its update does not use it (``target_actor=False``, DrQ-v2's form): the
target actor is Polyak-averaged with the other targets (SB3 TD3's surface), nothing else. Times one gradient step with
the target actor in the Polyak lists and with it taken out, interleaved, same batches, same threads.

    OMP_NUM_THREADS=1 python benchmarks/bench_target_actor_cost.py --out results/target_actor_cost.json

Pixels: batch 256 x 9x84x84 (DrQ-v2's networks, hidden 1024); states: batch 256, 24-d observations, 6-d actions.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from common import machine
from stable_baselines3.common.utils import polyak_update

from sb3_hpg import DrQV2
from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples


class SpacesEnv(gym.Env):
    def __init__(self, pixels: bool) -> None:
        self.observation_space = (
            gym.spaces.Box(0, 255, (9, 84, 84), np.uint8) if pixels else gym.spaces.Box(-5, 5, (24,), np.float32)
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample() * 0, {}

    def step(self, action):
        return self.observation_space.sample() * 0, 0.0, False, False, {}


def samples(pixels: bool, batch_size: int, rng: np.random.Generator) -> HomomorphicReplayBufferSamples:
    shape = (batch_size, 9, 84, 84) if pixels else (batch_size, 24)
    obs = (
        (lambda: th.as_tensor(rng.integers(0, 256, shape, dtype=np.uint8)))
        if pixels
        else (lambda: th.as_tensor(rng.normal(size=shape).astype(np.float32)))
    )
    reward = th.as_tensor(rng.normal(size=(batch_size, 1)).astype(np.float32))
    zeros = th.zeros_like(reward)
    next_obs = obs()
    return HomomorphicReplayBufferSamples(
        observations=obs(),
        actions=th.as_tensor(rng.uniform(-1, 1, (batch_size, 6)).astype(np.float32)),
        next_observations=next_obs,
        dones=zeros,
        rewards=reward,
        discounts=th.full_like(reward, 0.99**3),
        one_step_next_observations=next_obs,
        one_step_rewards=reward,
        one_step_dones=zeros,
    )


def measure(pixels: bool, batch_size: int, repeats: int) -> dict[str, float]:
    kwargs = dict(replay_buffer_kwargs=dict(frame_stack=3)) if pixels else {}
    model = DrQV2("CnnPolicy" if pixels else "MlpPolicy", SpacesEnv(pixels), buffer_size=16, seed=0, **kwargs)
    with_actor = (list(model._online_parameters), list(model._target_parameters))
    actor_ids = {id(p) for p in model.policy.actor_target.parameters()}
    keep = [i for i, t in enumerate(with_actor[1]) if id(t) not in actor_ids]
    without_actor = ([with_actor[0][i] for i in keep], [with_actor[1][i] for i in keep])
    shared = {id(p) for p in model.policy.critic_target.features_extractor.parameters()}
    actor_ids -= shared  # the target encoder is averaged with the critic target either way
    n_actor = sum(p.numel() for p in model.policy.actor_target.parameters() if id(p) in actor_ids)
    rng = np.random.default_rng(0)
    times: dict[str, list[float]] = {"with_target_actor": [], "without_target_actor": []}
    for k in range(repeats + 1):
        batch = samples(pixels, batch_size, rng)
        for name, lists in (("with_target_actor", with_actor), ("without_target_actor", without_actor)):
            model._online_parameters, model._target_parameters = lists
            start = time.perf_counter()
            model.train_on_samples(batch)
            if k > 0:
                times[name].append(time.perf_counter() - start)
    out = {name: float(np.median(values)) for name, values in times.items()}
    out["ratio"] = out["with_target_actor"] / out["without_target_actor"]
    # the Polyak step of the target actor alone (what the first two differ by; robust to the machine's load)
    actor_online = [o for o, t in zip(*with_actor, strict=True) if id(t) in actor_ids]
    actor_target = [t for t in with_actor[1] if id(t) in actor_ids]
    start = time.perf_counter()
    for _ in range(50):
        polyak_update(actor_online, actor_target, model.tau)
    out["target_actor_polyak_seconds"] = (time.perf_counter() - start) / 50
    out["polyak_share_of_update"] = out["target_actor_polyak_seconds"] / out["without_target_actor"]
    out["target_actor_parameters"] = int(n_actor)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    th.set_num_threads(1)
    result = dict(
        states=measure(False, 256, args.repeats * 8), pixels=measure(True, 256, args.repeats), machine=machine()
    )
    print(json.dumps(result, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
