"""
Markdown tables from the JSON files of ``learning_curves.py`` (for RESULTS.md).

    python benchmarks/summarize.py benchmarks/results/learning_cartpole_swingup_sac.json
"""

import json
import sys

import numpy as np


def summarize(path: str) -> str:
    with open(path) as file:
        data = json.load(file)
    runs, summary = data["runs"], data["summary"]
    algos = list(summary)
    steps = runs[0]["timesteps"]
    lines = ["| agent steps | " + " | ".join(f"{s // 1000}k" for s in steps) + " |"]
    lines.append("|---|" + "---:|" * len(steps))
    for algo in algos:
        returns = np.array([r["returns"][: len(steps)] for r in runs if r["algo"] == algo])
        lines.append(f"| {algo}, mean of {len(returns)} | " + " | ".join(f"{v:.0f}" for v in returns.mean(0)) + " |")
    lines += ["", "| | final returns (by seed) | mean | IQM [95% CI] | minutes per run |", "|---|---|---:|---:|---:|"]
    for algo in algos:
        algo_runs = [r for r in runs if r["algo"] == algo]
        finals = ", ".join(f"{r['returns'][-1]:.0f}" for r in algo_runs)
        minutes = [r["seconds"] / 60 for r in algo_runs]
        s = summary[algo]
        lines.append(
            f"| {algo} | {finals} | {s['final_mean']:.1f} | {s['iqm']:.1f} [{s['ci95'][0]:.1f}, {s['ci95'][1]:.1f}] "
            f"| {min(minutes):.1f}-{max(minutes):.1f} |"
        )
    keys = [
        "train/value_equivalence_error",
        "train/lifting_loss",
        "train/entropy",
        "train/abstract_entropy",
        "train/ent_coef",
    ]
    lines += ["", "| | " + " | ".join(k.removeprefix("train/") for k in keys) + " |", "|---|" + "---:|" * len(keys)]
    for algo in algos:
        values = []
        for key in keys:
            logged = [r["last_train_logs"].get(key) for r in runs if r["algo"] == algo]
            logged = [v for v in logged if v is not None]
            values.append(f"{np.mean(logged):.3g}" if logged else "-")
        lines.append(f"| {algo} (mean of the last logged values) | " + " | ".join(values) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    for path in sys.argv[1:]:
        print(f"### {path}\n\n{summarize(path)}\n")
