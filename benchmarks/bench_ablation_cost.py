"""
Seconds per gradient step of each arm of the ablation grids (issue 22, item 6), states, side by side in one process:
HomomorphicSAC with the paper's table (K = 100 and K = 10 lifting samples, its exact ablation: ``abstract_side=False``,
DrQ's update) and with its state defaults (SB3 SAC's schedule, K = 10; and its ablation), SB3's SAC; HomomorphicTD3, its exact ablation (DrQV2's update), SB3's TD3. DMC cartpole swingup (5-d states), batch
256, actor and critic [256, 256], the settings of the grids (lr 3e-4, n-step 3); every model timed alternately, the
median of ``--repeats`` timings of ``--steps`` gradient steps each.

    OMP_NUM_THREADS=1 python benchmarks/bench_ablation_cost.py --steps 10 --repeats 3 --out ablation_cost.json  # -> results/
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import torch as th
from bench_update_speed import seconds_per_step
from common import machine, write_json
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.env_util import make_vec_env

from sb3_hpg import HomomorphicSAC, HomomorphicTD3

ARMS = {
    # the paper's table (HomomorphicSAC's defaults on pixels; its state defaults until issue 22)
    "hpg_sac (K=100)": (HomomorphicSAC, {"defaults": "paper"}),
    "hpg_sac (K=10)": (HomomorphicSAC, {"defaults": "paper", "lifting_samples": 10}),
    "hpg_sac ablation": (HomomorphicSAC, {"defaults": "paper", "abstract_side": False}),
    # HomomorphicSAC's state defaults (SB3 SAC's schedule: the actor every gradient step; K = 10)
    "hpg_sac states": (HomomorphicSAC, {"defaults": "states"}),
    "hpg_sac states ablation": (HomomorphicSAC, {"defaults": "states", "abstract_side": False}),
    "SB3 SAC": (SAC, {}),
    "hpg_td3": (HomomorphicTD3, {"defaults": "paper"}),
    "hpg_td3 ablation": (HomomorphicTD3, {"defaults": "paper", "abstract_side": False}),
    "SB3 TD3": (TD3, {}),
}
#: ``--arms authors``: the arms of the authors'-table evidence, each at its table alone (``defaults="authors"``)
AUTHORS_ARMS = {
    "hpg_td3 authors": (HomomorphicTD3, {"defaults": "authors"}),
    "hpg_td3 authors ablation": (HomomorphicTD3, {"defaults": "authors", "abstract_side": False}),
    "hpg_sac authors": (HomomorphicSAC, {"defaults": "authors"}),
    "hpg_sac authors ablation": (HomomorphicSAC, {"defaults": "authors", "abstract_side": False}),
    "hpg_td3 states": (HomomorphicTD3, {"defaults": "states"}),
    "hpg_sac states": (HomomorphicSAC, {"defaults": "states"}),
    "SB3 SAC": (SAC, {}),
    "SB3 TD3": (TD3, {}),
}
#: the ratios reported (issue 47's targets): DHPG arm -> the arm it is measured against
RATIOS = {
    "hpg_td3 authors": "hpg_td3 authors ablation",
    "hpg_sac authors": "hpg_sac authors ablation",
    "hpg_td3 states": "SB3 TD3",
    "hpg_sac states": "SB3 SAC",
}


def flops_per_step(model, batch_size: int) -> float:
    """Floating-point operations of one gradient step (the mean of 2: both phases of the delayed actor), counted by
    ``torch.utils.flop_counter`` (matrix products and convolutions, forward and backward: the arithmetic)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        model.train(gradient_steps=2, batch_size=batch_size)
    return counter.get_total_flops() / 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--out", type=Path, default=None, help="file name under benchmarks/results/")
    parser.add_argument("--arms", choices=("grids", "authors"), default="grids")
    parser.add_argument("--env", default="DMC-cartpole-swingup-v0")
    args = parser.parse_args()
    th.set_num_threads(1)
    env = make_vec_env(args.env, n_envs=1, seed=0)
    arms = ARMS if args.arms == "grids" else AUTHORS_ARMS
    fill = args.batch_size + 50
    models = {}
    for label, (algo_class, kwargs) in arms.items():
        paper = kwargs.get("defaults") == "paper"
        extra = {"n_steps": 3} if paper else {}
        shared = {} if kwargs.get("defaults") == "authors" else dict(learning_rate=3e-4)
        model = algo_class(
            "MlpPolicy",
            env,
            batch_size=args.batch_size,
            buffer_size=fill + 10,
            learning_starts=fill + 1,
            # --arms authors: every arm at its own networks (the authors' table's, SB3's TD3 [400, 300], ...)
            **({} if args.arms == "authors" else dict(policy_kwargs=dict(net_arch=[256, 256]))),
            seed=0,
            **shared,
            **extra,
            **kwargs,
        )
        model.learn(fill)  # uniformly random actions: learning_starts is never reached
        models[label] = model
    timings: dict[str, list[float]] = {label: [] for label in models}
    for model in models.values():
        model.train(gradient_steps=2, batch_size=args.batch_size)  # warm-up
    for _ in range(args.repeats):
        for label, model in models.items():
            timings[label].append(seconds_per_step(model, args.steps, args.batch_size))
    medians = {label: statistics.median(values) for label, values in timings.items()}
    flops = {label: flops_per_step(model, args.batch_size) for label, model in models.items()}
    print(f"seconds per gradient step, states, batch {args.batch_size}, 1 thread (median of {args.repeats}):")
    for label, value in medians.items():
        base = medians["SB3 SAC"] if "sac" in label.lower() else medians["SB3 TD3"]
        print(
            f"  {label:26s} {1000 * value:7.2f} ms   {value / base:4.2f}x SB3   {flops[label] / 1e9:6.3f} GFLOP"
            f"   {flops[label] / value / 1e9:5.1f} GFLOP/s"
        )
    ratios = {}
    if args.arms == "authors":
        print("ratios (time; arithmetic: the FLOP ratio, what the time ratio would be at equal GFLOP/s):")
        for label, against in RATIOS.items():
            ratios[f"{label} / {against}"] = dict(
                time=medians[label] / medians[against], arithmetic=flops[label] / flops[against]
            )
            print(f"  {label} / {against}: {ratios[f'{label} / {against}']}")
    if args.out:
        write_json(
            args.out,
            dict(
                seconds_per_step=medians,
                flops_per_step=flops,
                ratios=ratios,
                all_timings=timings,
                machine=machine(),
                args={**vars(args), "out": str(args.out)},
            ),
        )


if __name__ == "__main__":
    main()
