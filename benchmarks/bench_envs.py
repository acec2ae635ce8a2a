"""Environment speed: agent steps per second of the hpg_envs environments (random actions, fixed step counts).

Usage::

    MUJOCO_GL=egl PYTHONPATH=envs python benchmarks/bench_envs.py [--scale 1.0] [--output-dir benchmarks/results]

Prints a table and writes ``envs_speed.json`` and ``envs_speed.png`` (bar chart) to ``--output-dir``.
Each measurement: make the env, ``reset(seed=0)`` and 10 warm-up steps (not timed; creates the OpenGL
context), then ``steps`` agent steps timed with ``time.perf_counter`` (episode ends trigger a timed reset).
Pixel envs render once per agent step, so for them steps/s = frames/s.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import time
from dataclasses import asdict, dataclass, field
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym

import hpg_envs


@dataclass
class Case:
    """One benchmark configuration."""

    label: str
    env_id: str
    steps: int
    kwargs: dict[str, Any] = field(default_factory=dict)


CASES = [
    Case("DMC cartpole swingup pixels, standard", "DMC-cartpole-swingup-pixels-v0", 300),
    Case("DMC cartpole swingup pixels, fast", "DMC-cartpole-swingup-pixels-v0", 600, {"render_quality": "fast"}),
    Case("DMC cartpole swingup pixels, fastest", "DMC-cartpole-swingup-pixels-v0", 1000, {"render_quality": "fastest"}),
    Case("DMC walker walk pixels, standard", "DMC-walker-walk-pixels-v0", 300),
    Case("DMC walker walk pixels, fastest", "DMC-walker-walk-pixels-v0", 1000, {"render_quality": "fastest"}),
    Case("DMC cartpole swingup state", "DMC-cartpole-swingup-v0", 5000),
    Case("DMC walker walk state", "DMC-walker-walk-v0", 5000),
    Case("DMC quadruped walk state", "DMC-quadruped-walk-v0", 3000),
    Case("Rotate box easy", "Rotate-box-easy-v0", 300),
    Case("Rotate box hard", "Rotate-box-hard-v0", 300),
    Case("Rotate cylinder easy", "Rotate-cylinder-easy-v0", 300),
    Case("Rotate capsule medium", "Rotate-capsule-medium-v0", 300),
    Case("Rotate ellipsoid easy", "Rotate-ellipsoid-easy-v0", 300),
    Case("Rotate ellipsoid easy, fastest", "Rotate-ellipsoid-easy-v0", 1000, {"render_quality": "fastest"}),
    Case("MountainCar3D state", "MountainCar3D-v0", 20000),
    Case("MountainCar3D pixels", "MountainCar3D-pixels-v0", 10000),
]


def machine() -> dict[str, Any]:
    """CPU model, core count and library versions of this machine."""
    cpu_model = platform.processor() or "unknown"
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu_model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from importlib import metadata

    import mujoco

    return {
        "cpu_model": cpu_model,
        "logical_cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "dm_control": metadata.version("dm-control"),
        "gymnasium": gym.__version__,
        "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
        "load_average_1min_at_start": os.getloadavg()[0],
    }


def measure(case: Case, scale: float) -> dict[str, Any]:
    """Time ``case.steps * scale`` agent steps of one env."""
    steps = max(10, int(case.steps * scale))
    env = gym.make(case.env_id, **case.kwargs)
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(10):
        env.step(env.action_space.sample())
    actions = [env.action_space.sample() for _ in range(steps)]
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    seconds = time.perf_counter() - start
    action_repeat = getattr(env.unwrapped, "action_repeat", 1)
    env.close()
    return {
        **asdict(case),
        "steps": steps,
        "seconds": seconds,
        "steps_per_s": steps / seconds,
        "action_repeat": action_repeat,
        "control_steps_per_s": steps * action_repeat / seconds,
    }


def bar_chart(results: list[dict[str, Any]], path: pathlib.Path, machine_info: dict[str, Any]) -> None:
    """Horizontal bar chart of steps/s (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [r["label"] for r in results][::-1]
    values = [r["steps_per_s"] for r in results][::-1]
    colours = ["tab:blue" if "DMC" in lb else "tab:orange" if "Rotate" in lb else "tab:green" for lb in labels]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(labels) + 1.2))
    ax.barh(labels, values, color=colours)
    ax.set_xscale("log")
    ax.set_xlabel("agent steps / s (log scale)")
    for y, value in enumerate(values):
        ax.text(value * 1.05, y, f"{value:,.0f}", va="center", fontsize=8)
    ax.set_title(f"hpg_envs speed, {machine_info['cpu_model']}, {machine_info['logical_cores']} cores", fontsize=9)
    ax.set_xlim(right=max(values) * 4)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every step count (e.g. 0.1 to smoke-test)")
    parser.add_argument("--output-dir", type=pathlib.Path, default=pathlib.Path(__file__).parent / "results")
    args = parser.parse_args()
    machine_info = machine()
    print(
        f"machine: {machine_info['cpu_model']}, {machine_info['logical_cores']} logical cores, MUJOCO_GL={machine_info['MUJOCO_GL']}"
    )
    print(f"{'environment':42s} {'env id':34s} {'steps':>6s} {'steps/s':>9s}")
    results = []
    for case in CASES:
        result = measure(case, args.scale)
        results.append(result)
        print(f"{case.label:42s} {case.env_id:34s} {result['steps']:6d} {result['steps_per_s']:9.1f}", flush=True)
    args.output_dir.mkdir(parents=True, exist_ok=True)
    machine_info["load_average_1min_at_end"] = os.getloadavg()[0]
    report = {"machine": machine_info, "hpg_envs": hpg_envs.__version__, "results": results}
    (args.output_dir / "envs_speed.json").write_text(json.dumps(report, indent=2) + "\n")
    bar_chart(results, args.output_dir / "envs_speed.png", machine_info)
    print(f"wrote {args.output_dir / 'envs_speed.json'} and envs_speed.png")


if __name__ == "__main__":
    main()
