"""
Seconds per gradient step of HomomorphicTD3 vs SB3 TD3 and HomomorphicSAC vs SB3 SAC, given the same
encoder class (``DrQv2Encoder``), batch 256, 9x84x84 pixel observations (DMC cartpole swingup frames),
measured side by side in one run; plus a per-part breakdown of the DHPG update (torch profiler labels).

    python benchmarks/bench_update_speed.py                 # both algorithms, paper settings
    python benchmarks/bench_update_speed.py --batch-size 32 --steps 2 --repeats 1   # quick check

SB3's baselines use their defaults with the same encoder: ``share_features_extractor=False`` (TD3: actor,
actor target, critic and critic target each have an encoder; SAC: actor, critic, critic target) and
``NStepReplayBuffer`` (n = 3). The DHPG update also does the DrQ augmentation, the 1-step next
observations, the homomorphism losses, the abstract critic and the HPG / lifting terms.
"""

import argparse
import statistics
import time
from collections import defaultdict

import torch as th
from common import machine, write_json
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from torch.profiler import ProfilerActivity, profile

import hpg_envs  # noqa: F401
from sb3_hpg import DrQv2Encoder, HomomorphicSAC, HomomorphicTD3

ENV_ID = "DMC-cartpole-swingup-pixels-v0"


def build(name: str, env, batch_size: int, buffer_size: int):
    encoder = dict(features_extractor_class=DrQv2Encoder)
    common = dict(batch_size=batch_size, buffer_size=buffer_size, learning_starts=10**9, n_steps=3, seed=0, verbose=0)
    if name == "HomomorphicTD3":
        return HomomorphicTD3("CnnPolicy", env, **common)
    if name == "TD3":
        return TD3("CnnPolicy", env, policy_kwargs=encoder, policy_delay=2, **common)
    if name == "HomomorphicSAC":
        return HomomorphicSAC("CnnPolicy", env, **common)
    if name == "SAC":
        return SAC("CnnPolicy", env, policy_kwargs=encoder, **common)
    raise ValueError(name)


def seconds_per_step(model, steps: int, batch_size: int) -> float:
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=batch_size)
    return (time.perf_counter() - start) / steps


def breakdown(model, steps: int, batch_size: int) -> dict[str, float]:
    """Inclusive CPU seconds per gradient step of each ``dhpg/*`` label (nested labels overlap)."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        model.train(gradient_steps=steps, batch_size=batch_size)
    totals: dict[str, float] = defaultdict(float)
    for event in prof.key_averages():
        if event.key.startswith("dhpg/"):
            totals[event.key[5:]] += event.cpu_time_total / 1e6 / steps
    return dict(sorted(totals.items(), key=lambda item: -item[1]))


def peak_memory(job: tuple[str, int, int, int]) -> dict[str, float]:
    """
    In a fresh process: resident memory of the model after filling its buffer, and the peak extra memory of
    3 gradient steps (RSS sampled every 5 ms by a thread; torch's CPU allocator returns memory to the OS, so the
    peak over the baseline is the update's working memory: activations, gradients, optimiser state).
    """
    import threading

    import psutil

    name, batch_size, fill, threads = job
    th.set_num_threads(threads)
    process = psutil.Process()
    env = make_vec_env(ENV_ID, n_envs=1, seed=0, env_kwargs=dict(render_quality="fastest"))
    env.reset()
    before_model = process.memory_info().rss
    model = build(name, env, batch_size, buffer_size=fill + 10)
    model.learn(fill)
    baseline = process.memory_info().rss
    peak = baseline
    running = True

    def sample() -> None:
        nonlocal peak
        while running:
            peak = max(peak, process.memory_info().rss)
            time.sleep(0.005)

    sampler = threading.Thread(target=sample)
    sampler.start()
    model.train(gradient_steps=3, batch_size=batch_size)
    running = False
    sampler.join()
    mib = 2**20
    return dict(model_and_buffer_mib=(baseline - before_model) / mib, update_peak_extra_mib=(peak - baseline) / mib)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["td3", "sac"], choices=["td3", "sac"])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--steps", type=int, default=6, help="gradient steps per timing")
    parser.add_argument("--repeats", type=int, default=3, help="alternating timings per model")
    parser.add_argument("--fill", type=int, default=1000, help="transitions collected before timing")
    parser.add_argument("--out", default="update_speed.json")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory measurement (one process per model)")
    parser.add_argument("--no-speed", action="store_true", help="only the memory measurement")
    args = parser.parse_args()

    env = make_vec_env(ENV_ID, n_envs=1, seed=0, env_kwargs=dict(render_quality="fastest"))
    print(f"machine: {machine()}")
    results: dict = dict(
        machine=machine(), env=ENV_ID, batch_size=args.batch_size, steps=args.steps, repeats=args.repeats
    )
    pairs = {"td3": ("HomomorphicTD3", "TD3"), "sac": ("HomomorphicSAC", "SAC")}
    for algo in args.algos:
        results[algo] = {}
        if not args.no_speed:
            models = {name: build(name, env, args.batch_size, buffer_size=args.fill + 10) for name in pairs[algo]}
            for model in models.values():
                model.learn(args.fill)  # uniformly random actions: learning_starts is never reached
                model.train(gradient_steps=1, batch_size=args.batch_size)  # warm-up
            timings: dict[str, list[float]] = {name: [] for name in models}
            for _ in range(args.repeats):
                for name, model in models.items():  # alternate, so drift in machine load hits both
                    timings[name].append(seconds_per_step(model, args.steps, args.batch_size))
            dhpg, baseline = pairs[algo]
            medians = {name: statistics.median(values) for name, values in timings.items()}
            parts = breakdown(models[dhpg], max(2, args.steps // 2), args.batch_size)
            results[algo].update(
                seconds_per_step=medians,
                all_timings=timings,
                ratio=medians[dhpg] / medians[baseline],
                dhpg_breakdown_inclusive=parts,
                encoders={
                    name: sum(isinstance(m, DrQv2Encoder) for m in model.policy.modules())
                    for name, model in models.items()
                },
            )
            print(f"\n{dhpg} vs {baseline}, batch {args.batch_size}, 9x84x84:")
            for name in models:
                print(
                    f"  {name:>15}: {medians[name]:.3f} s / gradient step  (encoders: {results[algo]['encoders'][name]})"
                )
            print(f"  ratio {dhpg}/{baseline}: {results[algo]['ratio']:.2f}")
            print("  DHPG breakdown (inclusive s / step, profiler on):")
            for key, value in parts.items():
                print(f"    {key:>26}: {value:.4f}")
            del models
        if not args.no_memory:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
                memory = {
                    name: pool.apply(peak_memory, ((name, args.batch_size, args.fill, th.get_num_threads()),))
                    for name in pairs[algo]
                }
            results[algo]["memory_mib"] = memory
            print(f"  memory (fresh process each; {args.fill}-transition buffer):")
            for name, values in memory.items():
                print(
                    f"    {name:>15}: model + buffer {values['model_and_buffer_mib']:.0f} MiB, "
                    f"update peak +{values['update_peak_extra_mib']:.0f} MiB"
                )
    path = write_json(args.out, results)
    print(f"\nwritten {path}")


if __name__ == "__main__":
    th.set_num_threads(th.get_num_threads())
    main()
