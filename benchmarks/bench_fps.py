"""
End-to-end frames per second of a pixel training run: env stepping + rendering + one gradient update per agent
step (``train_freq=1``, ``gradient_steps=1``), action repeat 2, so a "frame" is a simulator step as the paper
counts them (1M frames = 500k agent steps). HomomorphicTD3 in fp32 and bf16 and SB3 TD3 with the same encoder
(fp32), each with the standard and the fast render settings; plus the env alone (random actions) and the update
alone, and the hours that 1M frames would take at the measured rate.

    python benchmarks/bench_fps.py                                     # batch 256, 30 timed agent steps each
    python benchmarks/bench_fps.py --batch-size 32 --steps 5 --render standard   # quick check
    python benchmarks/bench_fps.py --device cuda                       # on a GPU
    python benchmarks/bench_fps.py --tuned-malloc --out fps_cpu_tuned_malloc.json   # the allocator of `sb3-hpg train`

Writes ``results/fps_<device>.json``.
"""

import argparse
import time

import numpy as np
import torch as th
from common import machine, write_json
from stable_baselines3 import TD3
from stable_baselines3.common.env_util import make_vec_env

import hpg_envs  # noqa: F401
from sb3_hpg import DrQV2, DrQv2Encoder, HomomorphicTD3
from sb3_hpg.common.system import tune_malloc_for_training

ENV_ID = "DMC-cartpole-swingup-pixels-v0"
ACTION_REPEAT = 2


def make_env(render: str, env_id: str = ENV_ID):
    return make_vec_env(env_id, n_envs=1, seed=0, env_kwargs=dict(render_quality=render, action_repeat=ACTION_REPEAT))


def build(name: str, env, args: argparse.Namespace):
    common = dict(
        batch_size=args.batch_size,
        buffer_size=args.learning_starts + args.steps + 10,
        learning_starts=args.learning_starts,
        n_steps=3,
        seed=0,
        verbose=0,
        device=args.device,
    )
    if name == "TD3":
        return TD3(
            "CnnPolicy", env, policy_kwargs=dict(features_extractor_class=DrQv2Encoder), policy_delay=2, **common
        )
    precision = "bf16" if name.endswith("bf16") else None
    if name.startswith("DrQV2"):  # DrQ-v2's own schedule: one update every 2 agent steps
        return DrQV2("CnnPolicy", env, mixed_precision=precision, **common)
    return HomomorphicTD3("CnnPolicy", env, mixed_precision=precision, defaults=args.defaults, **common)


def run_frames_per_second(name: str, render: str, args: argparse.Namespace) -> dict[str, float]:
    env = make_env(render, args.env)
    model = build(name, env, args)
    model.learn(args.learning_starts + 2)  # fill the buffer, plus the first (warm-up) updates
    start = time.perf_counter()
    model.learn(args.steps, reset_num_timesteps=False)  # one update per agent step
    seconds = time.perf_counter() - start
    update_start = time.perf_counter()
    model.train(gradient_steps=args.steps, batch_size=args.batch_size)
    update_seconds = (time.perf_counter() - update_start) / args.steps
    fps = args.steps * ACTION_REPEAT / seconds
    budget = args.budget_hours * 3600 * fps
    return dict(
        frames_in_budget=budget,
        frames_per_second=fps,
        seconds_per_agent_step=seconds / args.steps,
        seconds_per_update=update_seconds,
        hours_per_million_frames=1e6 / fps / 3600,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["HomomorphicTD3", "HomomorphicTD3 bf16", "TD3"])
    parser.add_argument("--render", nargs="+", default=["standard", "fast"], choices=["standard", "fast", "fastest"])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--steps", type=int, default=30, help="timed agent steps (one update each)")
    parser.add_argument("--learning-starts", type=int, default=300)
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--tuned-malloc",
        action="store_true",
        help="tune glibc's allocator as `sb3-hpg train` does (sb3_hpg.common.system.tune_malloc_for_training)",
    )
    parser.add_argument("--out", default=None, help="result file name (default fps_<device>.json)")
    parser.add_argument("--env", default=ENV_ID)
    parser.add_argument("--defaults", default="auto", help="HomomorphicTD3's table (auto, paper, states, authors)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--budget-hours", type=float, default=2.5, help="frames that fit in this many hours")
    args = parser.parse_args()
    if args.tuned_malloc and not tune_malloc_for_training():
        parser.error("--tuned-malloc: the allocator could not be tuned (not glibc, or SB3_HPG_MALLOC_TUNING=0)")
    if args.threads is not None:
        th.set_num_threads(args.threads)
    results: dict = dict(machine=machine(), args=vars(args), env=args.env, action_repeat=ACTION_REPEAT)
    for render in args.render:
        env = make_env(render, args.env)
        env.reset()
        start = time.perf_counter()
        for _ in range(200):
            env.step(np.array([env.action_space.sample()]))
        env_fps = 200 * ACTION_REPEAT / (time.perf_counter() - start)
        results[render] = {"env only (random actions)": dict(frames_per_second=env_fps)}
        print(f"\n{render} rendering: env alone {env_fps:.0f} frames/s")
        for name in args.algos:
            row = run_frames_per_second(name, render, args)
            results[render][name] = row
            print(
                f"  {name:>20}: {row['frames_per_second']:7.2f} frames/s end to end "
                f"({row['seconds_per_update']:.3f} s / update; 1M frames: {row['hours_per_million_frames']:.0f} h; "
                f"{args.budget_hours} h: {row['frames_in_budget']:.0f} frames)"
            )
    path = write_json(args.out or f"fps_{th.device(args.device).type}.json", results)
    print(f"\nwritten {path}")


if __name__ == "__main__":
    main()
