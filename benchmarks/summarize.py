"""
Markdown tables (and optional plots) from the JSON files of ``learning_curves.py`` (for RESULTS.md).

    python benchmarks/summarize.py benchmarks/results/learning_cartpole_swingup_sac.json
    python benchmarks/summarize.py results/screen.partial.json results/old.json --rename hpg_sac=hpg_sac_sep_w100_det \
        --only sac hpg_sac_sep_w100_det hpg_sac_push_grad --plot results/screen.png --diagnostics-plot results/g.png

Reads finished (``<name>.json``) and unfinished (``<name>.partial.json``) result files alike, so a batch that is
still running can be summarised; the IQM over seeds and its 95% CI come from rliable.

For runs of ``sb3-hpg suite`` / ``sb3-hpg train`` (rl-zoo3's layout) use ``sb3-hpg report`` instead.
"""

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from learning_curves import iqm_with_ci, plot

DIAGNOSTICS = [
    "value_equivalence_error",
    "g_image_width",
    "g_jacobian_min_singular_value",
    "abstract_policy_outside_image",
    "saturated_action_fraction",
    "actor_grad_ratio",
    "actor_grad_cosine",
    "lifting_loss",
    "entropy",
    "ent_coef",
]


def load_runs(paths: list[str], rename: dict[str, str]) -> list[dict[str, Any]]:
    """Every run of the files (a finished file holds them under ``runs``), algorithms renamed."""
    runs = []
    for path in paths:
        data = json.loads(Path(path).read_text())
        for run in data["runs"] if isinstance(data, dict) else data:
            runs.append(dict(run, algo=rename.get(run["algo"], run["algo"]), source=Path(path).name))
    return runs


def final_logs(run: dict[str, Any]) -> dict[str, float]:
    """The run's train/ values at its end (the latest value of every key)."""
    logs = {k.removeprefix("train/"): v for k, v in run.get("last_train_logs", {}).items()}
    for entry in run.get("train_logs_at_evaluations", [])[-1:]:
        logs.update(entry)
    return logs


def summarize(runs: list[dict[str, Any]], algos: list[str]) -> str:
    steps = min((r["timesteps"] for r in runs), key=len)
    lines = ["| agent steps | " + " | ".join(f"{s // 1000}k" for s in steps) + " |"]
    lines.append("|---|" + "---:|" * len(steps))
    for algo in algos:
        returns = np.array([r["returns"][: len(steps)] for r in runs if r["algo"] == algo])
        lines.append(f"| {algo}, mean of {len(returns)} | " + " | ".join(f"{v:.0f}" for v in returns.mean(0)) + " |")
    lines += ["", "| | final returns (by seed) | mean | IQM [95% CI] | minutes per run |", "|---|---|---:|---:|---:|"]
    for algo in algos:
        algo_runs = sorted((r for r in runs if r["algo"] == algo), key=lambda r: r["seed"])
        finals = np.array([r["returns"][-1] for r in algo_runs])
        minutes = [r["seconds"] / 60 for r in algo_runs]
        iqm, low, high = iqm_with_ci(finals)
        lines.append(
            f"| {algo} | {', '.join(f'{v:.0f}' for v in finals)} | {finals.mean():.1f} | {iqm:.1f} [{low:.1f}, {high:.1f}] "
            f"| {min(minutes):.1f}-{max(minutes):.1f} |"
        )
    lines += ["", "| at the end (mean over seeds) | " + " | ".join(DIAGNOSTICS) + " |"]
    lines.append("|---|" + "---:|" * len(DIAGNOSTICS))
    for algo in algos:
        logs = [final_logs(r) for r in runs if r["algo"] == algo]
        values = [[log[key] for log in logs if key in log] for key in DIAGNOSTICS]
        lines.append(f"| {algo} | " + " | ".join(f"{np.mean(v):.3g}" if v else "-" for v in values) + " |")
    return "\n".join(lines)


def diagnostics_plot(runs: list[dict[str, Any]], algos: list[str], path: Path, title: str) -> None:
    """g's image width and the acting policy's saturation over training, mean over seeds per algorithm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["g_image_width", "saturated_action_fraction", "actor_grad_ratio"]
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 4))
    for ax, key in zip(axes, keys, strict=True):
        for algo in algos:
            curves = [
                [log.get(key, np.nan) for log in r.get("train_logs_at_evaluations", [])]
                for r in runs
                if r["algo"] == algo
            ]
            curves = [c for c in curves if c and not np.all(np.isnan(c))]
            if not curves:
                continue
            length = min(len(c) for c in curves)
            steps = next(r for r in runs if r["algo"] == algo)["timesteps"][:length]
            ax.plot(steps, np.nanmean([c[:length] for c in curves], axis=0), label=algo)
        ax.set(xlabel="agent steps", title=key)
        if key == "actor_grad_ratio":
            ax.set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+")
    parser.add_argument("--rename", nargs="*", default=[], help="old=new algorithm names")
    parser.add_argument("--only", nargs="*", default=None, help="these algorithms, in this order")
    parser.add_argument("--plot", default=None, help="learning curves (mean and 95%% bootstrap CI) to this PNG")
    parser.add_argument("--diagnostics-plot", default=None, help="g's width, saturation, gradient ratio to this PNG")
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    runs = load_runs(args.files, dict(item.split("=", 1) for item in args.rename))
    algos = args.only or list(dict.fromkeys(r["algo"] for r in runs))
    runs = [r for r in runs if r["algo"] in algos]
    algos = [algo for algo in algos if any(r["algo"] == algo for r in runs)]  # an unfinished batch may lack some
    print(summarize(runs, algos))
    ordered = sorted(runs, key=lambda r: (algos.index(r["algo"]), r["seed"]))
    if args.plot:
        plot(ordered, args.title, Path(args.plot))
    if args.diagnostics_plot:
        diagnostics_plot(ordered, algos, Path(args.diagnostics_plot), args.title)


if __name__ == "__main__":
    main()
