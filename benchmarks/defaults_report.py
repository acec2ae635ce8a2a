"""
The tables and figure of the defaults check (issue 22, item 5), read from ``defaults_check.py``'s JSON files.

For every env (files of the same env are merged) the script lists each arm's final returns by seed, their mean and the
minutes per run; for every ``--pairs A:B`` the mean difference A - B on the seeds both ran (95% CI, bootstrap over
those seeds, rliable) and P(A > B) (rliable's probability of improvement; a per-env Mann-Whitney statistic, so raw
returns of different scales can be averaged over envs), per env and over all envs (stratified bootstrap). Example::

    python benchmarks/defaults_report.py benchmarks/results/defaults_*.json --arms sac hpg_sac hpg_sac_ablation \\
        --pairs hpg_sac:hpg_sac_ablation hpg_sac:sac --out benchmarks/results/defaults_report

Writes ``<out>.md``, ``<out>.json`` and ``<out>.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def load(paths: list[Path]) -> dict[str, dict]:
    """env -> {"steps", "learning_starts", "runs": {"arm/seed": run}} merged over the files of that env."""
    envs: dict[str, dict] = {}
    for path in paths:
        data = json.loads(path.read_text())
        entry = envs.setdefault(data["env"], {"steps": data["steps"], "learning_starts": data["learning_starts"]})
        if (entry["steps"], entry["learning_starts"]) != (data["steps"], data["learning_starts"]):
            raise ValueError(f"{path}: {data['env']} ran with other settings than in another file")
        runs = entry.setdefault("runs", {})
        for key, run in data["runs"].items():
            if key in runs and runs[key] != run:
                raise ValueError(f"{path}: {data['env']} {key} differs from the same run in another file")
            runs[key] = run
    return envs


def by_seed(runs: dict[str, dict], arm: str) -> dict[int, dict]:
    return {int(key.rpartition("/")[2]): run for key, run in runs.items() if key.rpartition("/")[0] == arm}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", nargs="+", type=Path, help="defaults_check.py output files")
    parser.add_argument("--arms", nargs="+", required=True)
    parser.add_argument("--pairs", nargs="+", default=[], help="A:B, reported as A - B and P(A > B)")
    parser.add_argument("--envs", nargs="+", default=None, help="default: every env in the files")
    parser.add_argument("--reps", type=int, default=5000, help="bootstrap replications")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import metrics

    np.random.seed(0)  # rliable's bootstrap draws from numpy's global generator: the same intervals on every run
    envs = load(args.results)
    env_ids = args.envs or sorted(envs)
    missing = [env_id for env_id in env_ids if env_id not in envs]
    if missing:
        raise SystemExit(f"no results for {missing} in {[str(p) for p in args.results]}")
    lines = ["# The defaults a user meets first: each class with its own defaults", ""]
    result: dict = {"envs": {}, "pairs_over_envs": {}}
    fig, axes = plt.subplots(1, len(env_ids), figsize=(4.5 * len(env_ids), 3.8), squeeze=False)
    paired: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {pair: [] for pair in args.pairs}
    for env_index, env_id in enumerate(env_ids):
        entry = envs[env_id]
        runs = entry["runs"]
        lines += [
            f"## {env_id} ({entry['steps']} steps, learning_starts {entry['learning_starts']}, 10 deterministic "
            "evaluation episodes at the end)",
            "",
            "| arm | seeds | final return by seed | mean | minutes per run |",
            "|---|---|---|---:|---:|",
        ]
        env_result: dict = {"arms": {}, "pairs": {}}
        ax = axes[0, env_index]
        for position, arm in enumerate(args.arms):
            seeds = by_seed(runs, arm)
            if not seeds:
                lines.append(f"| {arm} | not run | | | |")
                continue
            order = sorted(seeds)
            finals = np.array([seeds[s]["return_mean"] for s in order])
            minutes = np.array([seeds[s]["minutes"] for s in order])
            env_result["arms"][arm] = dict(seeds=order, finals=finals.tolist(), minutes=minutes.tolist())
            lines.append(
                f"| {arm} | {', '.join(map(str, order))} | {', '.join(f'{v:.0f}' for v in finals)} "
                f"| {finals.mean():.1f} | {minutes.mean():.1f} |"
            )
            ax.bar(position, finals.mean(), color=f"C{position}", alpha=0.35)
            ax.scatter(np.full(len(finals), position), finals, color=f"C{position}", s=14, zorder=3)
        if args.pairs:
            lines += ["", "| pair (A vs B) | common seeds | mean(A) - mean(B) [95% CI] | P(A > B) [95% CI] |"]
            lines += ["|---|---|---:|---:|"]
        for pair in args.pairs:
            a, b = pair.split(":")
            seeds_a, seeds_b = by_seed(runs, a), by_seed(runs, b)
            common = sorted(set(seeds_a) & set(seeds_b))
            if len(common) < 2:
                lines.append(f"| {a} vs {b} | {len(common)} | not enough common seeds | |")
                continue
            xa = np.array([seeds_a[s]["return_mean"] for s in common])[:, None]
            xb = np.array([seeds_b[s]["return_mean"] for s in common])[:, None]
            paired[pair].append((xa, xb))
            diff, diff_ci = rly.get_interval_estimates(
                {pair: (xa, xb)}, lambda x, y: np.array([x.mean() - y.mean()]), reps=args.reps
            )
            prob, prob_ci = rly.get_interval_estimates(
                {pair: (xa, xb)}, metrics.probability_of_improvement, reps=args.reps
            )
            values = dict(
                seeds=common,
                mean_difference=float(np.ravel(diff[pair])[0]),
                mean_difference_ci=[float(c) for c in np.ravel(diff_ci[pair])],
                probability_of_improvement=float(np.ravel(prob[pair])[0]),
                probability_ci=[float(c) for c in np.ravel(prob_ci[pair])],
            )
            env_result["pairs"][pair] = values
            lines.append(
                f"| **{a}** vs {b} | {len(common)} | {values['mean_difference']:+.1f} "
                f"[{values['mean_difference_ci'][0]:+.1f}, {values['mean_difference_ci'][1]:+.1f}] "
                f"| {values['probability_of_improvement']:.2f} [{values['probability_ci'][0]:.2f}, "
                f"{values['probability_ci'][1]:.2f}] |"
            )
        lines.append("")
        result["envs"][env_id] = env_result
        ax.set_xticks(range(len(args.arms)), args.arms, rotation=60, ha="right", fontsize=8)
        ax.set_title(f"{env_id}, {entry['steps']} steps", fontsize=9)
        ax.set_ylabel("final return (dots: seeds)")
    if args.pairs and len(env_ids) > 1:
        lines += [
            "## Over all envs (P(A > B) per env, averaged; stratified bootstrap)",
            "",
            "| pair (A vs B) | envs | P(A > B) [95% CI] |",
            "|---|---|---:|",
        ]
    for pair, per_env in paired.items():
        if len(env_ids) < 2 or len(per_env) < 2:
            continue
        runs_per_env = min(len(xa) for xa, _ in per_env)  # rliable wants (runs, envs) matrices
        xa = np.concatenate([xa[:runs_per_env] for xa, _ in per_env], axis=1)
        xb = np.concatenate([xb[:runs_per_env] for _, xb in per_env], axis=1)
        prob, prob_ci = rly.get_interval_estimates({pair: (xa, xb)}, metrics.probability_of_improvement, reps=args.reps)
        values = dict(
            envs=len(per_env),
            runs_per_env=runs_per_env,
            probability_of_improvement=float(np.ravel(prob[pair])[0]),
            probability_ci=[float(c) for c in np.ravel(prob_ci[pair])],
        )
        result["pairs_over_envs"][pair] = values
        a, b = pair.split(":")
        lines.append(
            f"| **{a}** vs {b} | {len(per_env)} ({runs_per_env} seeds each) | {values['probability_of_improvement']:.2f} "
            f"[{values['probability_ci'][0]:.2f}, {values['probability_ci'][1]:.2f}] |"
        )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out.with_suffix(".png"), dpi=120)
    lines += ["", f"![the defaults check]({args.out.with_suffix('.png').name})", ""]
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=1))
    args.out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
