"""
Seconds per gradient step of HomomorphicTD3 vs SB3 TD3 and HomomorphicSAC vs SB3 SAC, pixels and states, DHPG in
fp32 and in bf16 (``mixed_precision="bf16"``), SB3's algorithms in fp32 as they ship, given the same encoder class
(``DrQv2Encoder``) on pixels; batch 256; every model of a comparison timed alternately in one process; plus the
per-part breakdown of the DHPG update (torch profiler labels) and, for pixels, the memory of each model.

    python benchmarks/bench_update_speed.py                     # pixels and states, both algorithms, fp32 + bf16
    python benchmarks/bench_update_speed.py --obs states --threads 1       # the state-task overhead
    python benchmarks/bench_update_speed.py --batch-size 32 --steps 2 --repeats 1 --no-memory   # quick check
    python benchmarks/bench_update_speed.py --tuned-malloc ...   # glibc's allocator as `sb3-hpg train` sets it

Pixels: 9x84x84 frames of DMC cartpole swingup. States: ``DMC-cartpole-swingup-v0`` (5-d), actor and critic
[256, 256] for every algorithm. SB3's baselines use their defaults with the same encoder:
``share_features_extractor=False`` (TD3: actor, actor target, critic and critic target each have an encoder; SAC:
actor, critic, critic target) and ``NStepReplayBuffer`` (n = 3). The DHPG update also does the DrQ augmentation
(pixels), the 1-step next observations, the homomorphism losses, the abstract critic and the HPG terms.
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
from sb3_hpg.common.system import tune_malloc_for_training

ENV_IDS = {"pixels": "DMC-cartpole-swingup-pixels-v0", "states": "DMC-cartpole-swingup-v0"}
ENV_ID = ENV_IDS["pixels"]
#: each comparison: the DHPG algorithm (timed in fp32 and bf16) and its SB3 baseline (fp32)
PAIRS = {"td3": ("HomomorphicTD3", "TD3"), "sac": ("HomomorphicSAC", "SAC")}


def build(name: str, env, batch_size: int, buffer_size: int, obs: str = "pixels", device: str = "cpu"):
    """``name``: an algorithm of ``PAIRS``, DHPG ones optionally followed by ``" bf16"``."""
    algo, _, precision = name.partition(" ")
    policy = "CnnPolicy" if obs == "pixels" else "MlpPolicy"
    policy_kwargs = dict(features_extractor_class=DrQv2Encoder) if obs == "pixels" else dict(net_arch=[256, 256])
    common = dict(
        batch_size=batch_size,
        buffer_size=buffer_size,
        learning_starts=10**9,
        n_steps=3,
        seed=0,
        verbose=0,
        device=device,
    )
    dhpg_kwargs = dict(common, mixed_precision=precision or None)
    if obs == "states":
        dhpg_kwargs["policy_kwargs"] = dict(net_arch=[256, 256])
    if algo == "HomomorphicTD3":
        return HomomorphicTD3(policy, env, defaults="paper", **dhpg_kwargs)
    if algo == "TD3":
        return TD3(policy, env, policy_kwargs=policy_kwargs, policy_delay=2, **common)
    if algo == "HomomorphicSAC":  # the paper's table on states too (the figures in RESULTS; its state defaults differ)
        return HomomorphicSAC(policy, env, defaults="paper", **dhpg_kwargs)
    if algo == "SAC":
        return SAC(policy, env, policy_kwargs=policy_kwargs, **common)
    raise ValueError(name)


def synchronize(device: th.device) -> None:
    if device.type == "cuda":
        th.cuda.synchronize(device)


def seconds_per_step(model, steps: int, batch_size: int) -> float:
    synchronize(model.device)
    start = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=batch_size)
    synchronize(model.device)
    return (time.perf_counter() - start) / steps


def operator_count(model, steps: int, batch_size: int) -> float:
    """ATen operators dispatched per gradient step (forward, backward, optimisers; independent of machine load)."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        model.train(gradient_steps=steps, batch_size=batch_size)
    return sum(event.count for event in prof.key_averages() if event.key.startswith("aten::")) / steps


def breakdown(model, steps: int, batch_size: int) -> dict[str, float]:
    """Inclusive CPU seconds per gradient step of each ``dhpg/*`` label (nested labels overlap)."""
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if model.device.type == "cuda" else [])
    with profile(activities=activities) as prof:
        model.train(gradient_steps=steps, batch_size=batch_size)
    totals: dict[str, float] = defaultdict(float)
    for event in prof.key_averages():
        if event.key.startswith("dhpg/"):
            totals[event.key[5:]] += event.cpu_time_total / 1e6 / steps
    return dict(sorted(totals.items(), key=lambda item: -item[1]))


def peak_memory(job: tuple[str, int, int, int, bool]) -> dict[str, float]:
    """
    In a fresh process: resident memory of the model after filling its buffer, and the peak extra memory of
    3 gradient steps (RSS sampled every 5 ms by a thread; torch's CPU allocator returns memory to the OS, so the
    peak over the baseline is the update's working memory: activations, gradients, optimiser state).
    """
    import threading

    import psutil

    name, batch_size, fill, threads, tuned_malloc = job
    th.set_num_threads(threads)
    if tuned_malloc:
        tune_malloc_for_training()
    process = psutil.Process()
    env = make_vec_env(ENV_ID, n_envs=1, seed=0, env_kwargs=dict(render_quality="fastest"))
    env.reset()
    before_model = process.memory_info().rss
    model = build(name, env, batch_size, buffer_size=fill + 10, obs="pixels")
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


def compare(obs: str, algo: str, precisions: list[str], args: argparse.Namespace) -> dict:
    """Time the DHPG model in each precision and the SB3 baseline alternately; profile the DHPG models."""
    env_kwargs = dict(render_quality="fastest") if obs == "pixels" else None
    env = make_vec_env(ENV_IDS[obs], n_envs=1, seed=0, env_kwargs=env_kwargs)
    dhpg, baseline = PAIRS[algo]
    names = [dhpg if p == "fp32" else f"{dhpg} {p}" for p in precisions] + [baseline]
    models = {name: build(name, env, args.batch_size, args.fill + 10, obs, args.device) for name in names}
    for model in models.values():
        model.learn(args.fill)  # uniformly random actions: learning_starts is never reached
        model.train(gradient_steps=1, batch_size=args.batch_size)  # warm-up
    steps = args.steps if obs == "pixels" else args.state_steps
    timings: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(args.repeats):
        for name, model in models.items():  # alternate, so drift in machine load hits all alike
            timings[name].append(seconds_per_step(model, steps, args.batch_size))
    medians = {name: statistics.median(values) for name, values in timings.items()}
    result = dict(
        env=ENV_IDS[obs],
        seconds_per_step=medians,
        all_timings=timings,
        ratio_to_baseline={name: medians[name] / medians[baseline] for name in models},
        dhpg_breakdown_inclusive={
            name: breakdown(models[name], max(2, steps // 2), args.batch_size) for name in names[:-1]
        },
        encoders={
            name: sum(isinstance(m, DrQv2Encoder) for m in model.policy.modules()) for name, model in models.items()
        },
        aten_operators_per_step={
            name: operator_count(model, max(2, steps // 5), args.batch_size) for name, model in models.items()
        },
    )
    print(f"\n{obs}: {dhpg} vs {baseline}, batch {args.batch_size}, {th.get_num_threads()} thread(s):")
    for name in models:
        print(
            f"  {name:>20}: {medians[name] * 1000:8.1f} ms / gradient step  "
            f"(x{result['ratio_to_baseline'][name]:.2f} {baseline}; "
            f"{result['aten_operators_per_step'][name]:.0f} ATen operators / step)"
        )
    for name, parts in result["dhpg_breakdown_inclusive"].items():
        print(f"  {name} breakdown (inclusive ms / step, profiler on):")
        for key, value in parts.items():
            print(f"    {key:>26}: {value * 1000:8.2f}")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["td3", "sac"], choices=["td3", "sac"])
    parser.add_argument("--obs", nargs="+", default=["pixels", "states"], choices=["pixels", "states"])
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--steps", type=int, default=6, help="pixel gradient steps per timing")
    parser.add_argument("--state-steps", type=int, default=50, help="state gradient steps per timing")
    parser.add_argument("--repeats", type=int, default=3, help="alternating timings per model")
    parser.add_argument("--fill", type=int, default=1000, help="transitions collected before timing")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--device", default="cpu", help="cpu or cuda (the memory measurement is CPU RSS: off on cuda)")
    parser.add_argument("--out", default="update_speed.json")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory measurement (one process per model)")
    parser.add_argument(
        "--tuned-malloc",
        action="store_true",
        help="tune glibc's allocator as `sb3-hpg train` does (sb3_hpg.common.system.tune_malloc_for_training)",
    )
    args = parser.parse_args()
    if args.threads:
        th.set_num_threads(args.threads)
    if args.tuned_malloc and not tune_malloc_for_training():
        parser.error("--tuned-malloc: the allocator could not be tuned (not glibc, or SB3_HPG_MALLOC_TUNING=0)")

    print(f"machine: {machine()}")
    results: dict = dict(
        machine=machine(), batch_size=args.batch_size, repeats=args.repeats, tuned_malloc=args.tuned_malloc
    )
    for obs in args.obs:
        results[obs] = {algo: compare(obs, algo, args.precisions, args) for algo in args.algos}
    if not args.no_memory and "pixels" in args.obs and args.device == "cpu":
        import multiprocessing as mp

        for algo in args.algos:
            dhpg, baseline = PAIRS[algo]
            names = [dhpg if p == "fp32" else f"{dhpg} {p}" for p in args.precisions] + [baseline]
            with mp.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
                memory = {
                    name: pool.apply(
                        peak_memory, ((name, args.batch_size, args.fill, th.get_num_threads(), args.tuned_malloc),)
                    )
                    for name in names
                }
            results["pixels"][algo]["memory_mib"] = memory
            print(f"  pixels memory (fresh process each; {args.fill}-transition buffer):")
            for name, values in memory.items():
                print(
                    f"    {name:>20}: model + buffer {values['model_and_buffer_mib']:.0f} MiB, "
                    f"update peak +{values['update_peak_extra_mib']:.0f} MiB"
                )
    path = write_json(args.out, results)
    print(f"\nwritten {path}")


if __name__ == "__main__":
    th.set_num_threads(th.get_num_threads())
    main()
