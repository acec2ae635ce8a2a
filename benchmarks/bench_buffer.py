"""
Memory and sampling time of NStepFrameStackReplayBuffer vs SB3's NStepReplayBuffer and ReplayBuffer.

Pixel observations 9x84x84 (3 stacked RGB frames), n-step 3, batch 256. Every buffer gets the same stream of
transitions (episodes of 500 steps, a new uniformly random frame every step, the frame stack built as an env
wrapper does) and is filled to capacity.

    python benchmarks/bench_buffer.py [--transitions 20000] [--batches 200]

Writes benchmarks/results/buffer.json.
"""

import argparse
import gc
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import psutil
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer

from sb3_hpg.common.buffers import NStepFrameStackReplayBuffer

OBS_SPACE = spaces.Box(0, 255, (9, 84, 84), np.uint8)
ACTION_SPACE = spaces.Box(-1, 1, (6,), np.float32)
FRAME = (3, 84, 84)


def fill(buffer, n_transitions: int, episode_length: int, seed: int = 0) -> float:
    """Add ``n_transitions`` steps of a 1-env stream; return the seconds per add() call."""
    rng = np.random.default_rng(seed)
    frames = [rng.integers(0, 256, size=FRAME, dtype=np.uint8) for _ in range(3)]
    elapsed = 0.0
    for t in range(n_transitions):
        obs = np.concatenate(frames)[None]
        frames = [*frames[1:], rng.integers(0, 256, size=FRAME, dtype=np.uint8)]
        next_obs = np.concatenate(frames)[None]
        done = (t + 1) % episode_length == 0
        infos = [{"TimeLimit.truncated": True, "terminal_observation": next_obs[0]} if done else {}]
        action = rng.uniform(-1, 1, size=(1, 6)).astype(np.float32)
        reward = rng.standard_normal(1).astype(np.float32)
        start = time.perf_counter()
        buffer.add(obs, next_obs, action, reward, np.array([done]), infos)
        elapsed += time.perf_counter() - start
        if done:
            frames = [rng.integers(0, 256, size=FRAME, dtype=np.uint8) for _ in range(3)]
    return elapsed / n_transitions


def array_bytes(buffer) -> int:
    """Bytes of the arrays the buffer holds (for ours: the chunks in use and the small arrays)."""
    if isinstance(buffer, NStepFrameStackReplayBuffer):
        return buffer.nbytes_allocated
    names = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
    return sum(getattr(buffer, n).nbytes for n in names if hasattr(buffer, n))


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--transitions", type=int, default=20_000)
    parser.add_argument("--episode-length", type=int, default=500)
    parser.add_argument("--batches", type=int, default=200)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--n-steps", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "buffer.json")
    args = parser.parse_args()
    n = args.transitions
    process = psutil.Process()

    candidates = {
        "NStepFrameStackReplayBuffer": lambda size: NStepFrameStackReplayBuffer(
            size, OBS_SPACE, ACTION_SPACE, "cpu", n_steps=args.n_steps, frame_stack=3
        ),
        "NStepReplayBuffer": lambda size: NStepReplayBuffer(size, OBS_SPACE, ACTION_SPACE, "cpu", n_steps=args.n_steps),
        "ReplayBuffer": lambda size: ReplayBuffer(size, OBS_SPACE, ACTION_SPACE, "cpu"),
    }
    # Fill every buffer (kept alive), then time sampling round-robin, so that load from other processes on a
    # shared machine affects all of them alike
    results, buffers = {}, {}
    for name, make in candidates.items():
        gc.collect()
        rss_before = process.memory_info().rss
        buffer = make(n)
        add_seconds = fill(buffer, n, args.episode_length)
        gc.collect()
        rss_delta = process.memory_info().rss - rss_before
        n_bytes = array_bytes(buffer)
        if isinstance(buffer, NStepFrameStackReplayBuffer):
            capacity_per_transition = buffer.nbytes_estimate / n
            projected = NStepFrameStackReplayBuffer(
                10**6, OBS_SPACE, ACTION_SPACE, "cpu", frame_stack=3
            ).nbytes_estimate
        else:
            capacity_per_transition = n_bytes / n
            projected = capacity_per_transition * 10**6
        buffers[name] = buffer
        results[name] = dict(
            bytes_allocated=int(n_bytes),
            bytes_per_transition=n_bytes / n,
            bytes_per_transition_at_capacity=capacity_per_transition,
            projected_bytes_1e6=int(projected),
            rss_delta_bytes=int(rss_delta),
            add_us=add_seconds * 1e6,
        )
    times = {name: [] for name in buffers}
    np.random.seed(0)
    for buffer in buffers.values():  # warm-up
        for _ in range(5):
            buffer.sample(args.batch_size)
    for _ in range(args.batches):
        for name, buffer in buffers.items():
            start = time.perf_counter()
            batch = buffer.sample(args.batch_size)
            times[name].append(time.perf_counter() - start)
            del batch
    for name, t in times.items():
        t = np.array(t)
        results[name].update(
            sample_ms_median=float(np.median(t) * 1e3),
            sample_ms_p10=float(np.percentile(t, 10) * 1e3),
            sample_ms_p90=float(np.percentile(t, 90) * 1e3),
        )

    ref = results["NStepReplayBuffer"]
    header = (
        f"{'buffer':<28} {'B/transition':>13} {'at capacity':>12} {'1e6 (GB)':>9} {'RSS (MB)':>9} "
        f"{'add (us)':>9} {'sample ms (median)':>19} {'vs NStep mem':>13} {'vs NStep time':>14}"
    )
    print(header)
    print("-" * len(header))
    for name, r in results.items():
        print(
            f"{name:<28} {r['bytes_per_transition']:>13,.0f} {r['bytes_per_transition_at_capacity']:>12,.0f} "
            f"{r['projected_bytes_1e6'] / 1e9:>9.1f} {r['rss_delta_bytes'] / 1e6:>9.0f} {r['add_us']:>9.1f} "
            f"{r['sample_ms_median']:>19.2f} {r['bytes_per_transition'] / ref['bytes_per_transition']:>13.3f} "
            f"{r['sample_ms_median'] / ref['sample_ms_median']:>14.2f}"
        )
    meta = dict(
        command="python benchmarks/bench_buffer.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "out"),
        observation_shape=list(OBS_SPACE.shape),
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        transitions=n,
        episode_length=args.episode_length,
        batches=args.batches,
        cpu=cpu_model(),
        cores=os.cpu_count(),
        torch_threads=th.get_num_threads(),
        platform=platform.platform(),
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(meta=meta, results=results), indent=2) + "\n")
    print(f"\nwritten {args.out}")


if __name__ == "__main__":
    main()
