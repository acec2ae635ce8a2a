"""
The defaults a user meets first (issue 22, item 5): each class with its own defaults on a standard gymnasium task,
``learning_starts`` 1000, a few seeds, beside the exact ablation at the same defaults, so that a gap to SB3 can be
put on the defaults or on the abstract side. Resumable: each finished (arm, seed) is kept in the output JSON and
skipped when the script runs again. Evaluation: 10 deterministic episodes at the end.

    OMP_NUM_THREADS=1 python benchmarks/defaults_check.py --env Pendulum-v1 --steps 10000 --seeds 0 1 \\
        --out benchmarks/results/defaults_pendulum.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import NormalActionNoise

from sb3_hpg import DrQ, DrQV2, HomomorphicSAC, HomomorphicTD3
from sb3_hpg.sac.algo import DEFAULT_TABLES as SAC_DEFAULT_TABLES
from sb3_hpg.td3.algo import DEFAULT_TABLES as TD3_DEFAULT_TABLES

#: SB3 SAC's settings on the DrQ core with K = 10 lifting samples: HomomorphicSAC's state defaults since issue 22
#: (the arms ``hpg_sac_sb3*`` passed them explicitly before they were the class's table)
SB3_SAC_SETTINGS = dict(SAC_DEFAULT_TABLES["states"])
#: SB3 TD3's settings on the DrQV2 core: HomomorphicTD3's state defaults since issue 22 (the arms ``hpg_td3_sb3*``
#: passed them explicitly before they were the class's table); actor and targets every 2nd gradient step as SB3's TD3
SB3_TD3_SETTINGS = dict(TD3_DEFAULT_TABLES["states"])

#: arm -> (class, keyword arguments besides the env and the seed): each with its own defaults
ARMS = {
    "sac": (SAC, {}),
    "hpg_sac": (HomomorphicSAC, {}),
    "hpg_sac_ablation": (HomomorphicSAC, {"abstract_side": False}),
    "hpg_sac_paper": (HomomorphicSAC, {"defaults": "paper"}),  # the defaults before issue 22 (the paper's table)
    "hpg_sac_paper_ablation": (HomomorphicSAC, {"defaults": "paper", "abstract_side": False}),
    "drq": (DrQ, {}),
    "td3": (TD3, {}),
    "hpg_td3": (HomomorphicTD3, {}),  # the paper's table in runs before issue 22's TD3 state table (= hpg_td3_sb3)
    "hpg_td3_ablation": (HomomorphicTD3, {"abstract_side": False}),
    "hpg_td3_paper": (HomomorphicTD3, {"defaults": "paper"}),
    "hpg_td3_paper_ablation": (HomomorphicTD3, {"defaults": "paper", "abstract_side": False}),
    "drqv2": (DrQV2, {}),
    "hpg_sac_sb3": (HomomorphicSAC, SB3_SAC_SETTINGS),
    "hpg_sac_sb3_ablation": (HomomorphicSAC, {**SB3_SAC_SETTINGS, "abstract_side": False}),
    "hpg_sac_sb3_push": (HomomorphicSAC, {**SB3_SAC_SETTINGS, "abstract_policy": "pushforward"}),
    "hpg_td3_sb3": (HomomorphicTD3, SB3_TD3_SETTINGS),
    "hpg_td3_sb3_ablation": (HomomorphicTD3, {**SB3_TD3_SETTINGS, "abstract_side": False}),
}


def run(arm: str, env_id: str, seed: int, steps: int, learning_starts: int) -> dict:
    algo_class, kwargs = ARMS[arm]
    env = gym.make(env_id)
    if algo_class is TD3:  # SB3's TD3 explores only with a noise; its docs' example: N(0, 0.1)
        n_actions = env.action_space.shape[0]
        kwargs = {**kwargs, "action_noise": NormalActionNoise(np.zeros(n_actions), 0.1 * np.ones(n_actions))}
    model = algo_class("MlpPolicy", env, learning_starts=learning_starts, seed=seed, **kwargs)
    start = time.perf_counter()
    model.learn(steps)
    minutes = (time.perf_counter() - start) / 60
    mean, std = evaluate_policy(model, gym.make(env_id), n_eval_episodes=10, deterministic=True)
    return dict(return_mean=float(mean), return_std=float(std), minutes=minutes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    th.set_num_threads(1)
    results = json.loads(args.out.read_text()) if args.out.is_file() else {}
    results.setdefault("runs", {})
    results.update(env=args.env, steps=args.steps, learning_starts=args.learning_starts)
    for seed in args.seeds:
        for arm in args.arms:
            key = f"{arm}/{seed}"
            if key in results["runs"]:
                continue
            results["runs"][key] = run(arm, args.env, seed, args.steps, args.learning_starts)
            print(key, results["runs"][key], flush=True)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(results, indent=1))
    print(f"\n{args.env}, {args.steps} steps, learning_starts {args.learning_starts}, each class's own defaults:")
    for arm in args.arms:
        values = [results["runs"][f"{arm}/{s}"]["return_mean"] for s in args.seeds if f"{arm}/{s}" in results["runs"]]
        minutes = [results["runs"][f"{arm}/{s}"]["minutes"] for s in args.seeds if f"{arm}/{s}" in results["runs"]]
        if values:
            print(
                f"  {arm:18s} mean {np.mean(values):8.1f}  by seed {', '.join(f'{v:.0f}' for v in values)}  "
                f"minutes {np.mean(minutes):.1f}"
            )


if __name__ == "__main__":
    main()
