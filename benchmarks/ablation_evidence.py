"""
DHPG against its exact ablation: the evidence tables of issue 22, read from the run folders (no hand-copied numbers).

Each ``--runs LABEL=FOLDER`` is one arm: an rl-zoo3 algorithm folder (``<FOLDER>/<env>_<seed + 1>/evaluations.npz``, as
``sb3-hpg suite`` / ``sb3-hpg train`` write them). For every env and every ``--pairs A:B`` the script reports the arms'
final returns by seed, IQM [95% CI] of the normalised score (``sb3_hpg.suite.tasks.normalise``), the IQM difference
A - B [95% CI] (stratified bootstrap over runs, rliable) and P(A > B) [95% CI] (rliable's probability of improvement),
on the seeds both arms ran, with the minutes per run (the monitor file's last ``t``; runs resumed after an interruption
are left out of the minutes, as the monitor's clock restarts); and it plots the mean
evaluation curves with 95% bootstrap bands. With ``--success-above X`` it also counts the seeds whose final return
exceeds X (95% Wilson interval), compares the counts of each pair (Fisher's exact test) and plots the fraction of
evaluation episodes past X (3D Mountain Car, X = 0: the goal reached; the paper's 3D Mountain Car figure read as a
rate). With ``--scalars TAG ...`` it reports training-log scalars at the end of each run (what the abstract side did:
``train/lifting_loss``, ``train/value_equivalence_error``, ``train/ent_coef``, ...). With ``--window W`` each run
is scored by the mean of its evaluations in the last W agent steps up to ``--at`` instead of the last one alone. With
``--earlier LABEL=EVIDENCE_JSON[:ARM]`` an arm comes from an earlier ``evidence.json`` of this script, for runs whose
folders are gone (another machine): its scores by seed, minutes and training-log scalars as recorded there, in the
tables and pairs but not in the curves; the file's ``--at`` and ``--window`` must be this call's. Example (cartpole
swingup, states, seeds 10-14)::

    python benchmarks/ablation_evidence.py --envs DMC-cartpole-swingup-v0 --at 20000 \\
        --runs hpg_sac=/work/runs/cartpole_hsac/hpg_sac hpg_sac_ablation=/work/runs/cartpole_ablation/hpg_sac_ablation \\
               sac=/work/runs/cartpole_ablation/sac \\
        --pairs hpg_sac:hpg_sac_ablation hpg_sac:sac hpg_sac_ablation:sac --out benchmarks/results/evidence_cartpole

Writes ``<out>/evidence.json``, ``<out>/evidence.md`` and ``<out>/curves.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from sb3_hpg.suite.report import seeded_random_state
from sb3_hpg.suite.tasks import normalise


def load_arm(folder: Path, env_id: str) -> dict[int, dict]:
    """seed -> evaluation history and wall minutes of the runs of one arm on one env."""
    runs = {}
    for path in sorted(folder.glob(f"{env_id}_*/evaluations.npz")):
        run_id = path.parent.name.rpartition("_")[2]
        if not run_id.isdigit():
            continue
        with np.load(path) as data:
            steps, episodes = np.asarray(data["timesteps"]), np.asarray(data["results"], dtype=float)
        minutes = None
        monitors = sorted(path.parent.glob("*.monitor.csv"))
        resumed = any(path.parent.glob("suite_attempt[2-9]*.log"))  # the monitor's clock restarts on a resume
        if monitors and not resumed:
            with open(monitors[0]) as file:
                rows = [row for row in csv.reader(line for line in file if not line.startswith("#")) if row]
            if len(rows) > 1:
                minutes = float(rows[-1][2]) / 60
        finished = (path.parent / "suite_done.json").is_file()
        runs[int(run_id) - 1] = dict(
            steps=steps,
            returns=episodes.mean(axis=1),
            episodes=episodes,
            minutes=minutes,
            finished=finished,
            folder=path.parent,
        )
    return runs


def final_scalars(run_dir: Path, tags: list[str], last: int = 5) -> dict[str, float]:
    """
    Training-log scalars at the end of a run: the mean of the ``last`` values logged for each tag in the run's
    tensorboard event files (every attempt of a resumed run merged by step, the later attempt winning). Tags the
    run never logged are left out.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points: dict[str, dict[int, float]] = {tag: {} for tag in tags}
    for event in sorted(run_dir.rglob("events.out.tfevents.*"), key=lambda path: path.stat().st_mtime):
        accumulator = EventAccumulator(str(event), size_guidance={"scalars": 0})
        accumulator.Reload()
        available = set(accumulator.Tags()["scalars"])
        for tag in tags:
            if tag in available:
                points[tag].update({e.step: e.value for e in accumulator.Scalars(tag)})
    return {tag: float(np.mean([v[s] for s in sorted(v)[-last:]])) for tag, v in points.items() if v}


def load_earlier(spec: str, env_id: str, at: int, window: int) -> tuple[str, dict[int, dict], dict]:
    """
    An arm from an earlier ``evidence.json`` of this script: ``LABEL=PATH[:ARM]`` (``ARM`` defaults to ``LABEL``).

    :return: the label, seed -> a one-evaluation run (the recorded score at ``at``), and the recorded arm entry
    """
    label, _, source = spec.partition("=")
    path, _, arm = source.partition(":")
    if not label or not path:
        raise SystemExit(f"--earlier {spec!r}: expected LABEL=EVIDENCE_JSON[:ARM]")
    recorded = json.loads(Path(path).read_text())
    if (recorded.get("at"), recorded.get("window", 0)) != (at, window):
        raise SystemExit(
            f"--earlier {spec!r}: {path} scored at {recorded.get('at')} steps with window {recorded.get('window', 0)}, "
            f"this table at {at} with window {window}"
        )
    arms = recorded["envs"].get(env_id, {}).get("arms", {})
    entry = arms.get(arm or label)
    if entry is None:
        raise SystemExit(f"--earlier {spec!r}: no arm {arm or label!r} on {env_id} in {path} (it has {sorted(arms)})")
    runs = {
        int(seed): dict(steps=np.array([at]), returns=np.array([float(score)]), minutes=None)
        for seed, score in zip(entry["seeds"], entry["finals"], strict=True)
    }
    return label, runs, entry


def eval_index(run: dict, at: int) -> int:
    """Index of the last evaluation at or before ``at`` agent steps."""
    index = int(np.searchsorted(run["steps"], at, side="right")) - 1
    if index < 0 or run["steps"][-1] < at:
        raise ValueError(f"a run has not reached {at} steps (last evaluation {run['steps'][-1]})")
    return index


def score_at(run: dict, at: int) -> float:
    return float(run["returns"][eval_index(run, at)])


def final_score(run: dict, at: int, window: int = 0) -> float:
    """The run's score at ``at`` agent steps: its evaluation there, or with ``window`` > 0 the mean of its
    evaluations in the last ``window`` steps up to ``at`` (both ends included; a less noisy score where single
    evaluations swing, e.g. reacher's random targets)."""
    if window <= 0:
        return score_at(run, at)
    index = eval_index(run, at)
    steps = run["steps"][: index + 1]
    return float(run["returns"][: index + 1][steps >= at - window].mean())


def success_rate_at(run: dict, at: int, above: float) -> float:
    """Fraction of the evaluation episodes at ``at`` steps whose return exceeds ``above``."""
    return float((run["episodes"][eval_index(run, at)] > above).mean())


def wilson_interval(successes: int, trials: int) -> list[float]:
    """95% Wilson score interval of a success rate (``scipy.stats.binomtest``)."""
    from scipy.stats import binomtest

    interval = binomtest(successes, trials).proportion_ci(confidence_level=0.95, method="wilson")
    return [float(interval.low), float(interval.high)]


def bootstrap_band(curves: np.ndarray) -> np.ndarray:
    """2.5 and 97.5 percentiles of the mean over seeds (rows), 1000 seeded bootstrap resamples of the seeds."""
    boot = np.random.default_rng(0).choice(len(curves), size=(1000, len(curves)))
    return np.percentile(curves[boot].mean(axis=1), [2.5, 97.5], axis=0)


def iqm(scores: np.ndarray) -> float:
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(scores).ravel(), 0.25))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", nargs="+", required=True, help="LABEL=FOLDER (an algorithm folder of run folders)")
    parser.add_argument("--pairs", nargs="+", default=[], help="A:B, reported as A - B and P(A > B)")
    parser.add_argument("--envs", nargs="+", required=True)
    parser.add_argument("--at", type=int, required=True, help="agent steps of the final scores")
    parser.add_argument("--reps", type=int, default=5000, help="bootstrap replications")
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of every bootstrap (the same runs give the same tables)"
    )
    parser.add_argument(
        "--success-above",
        type=float,
        default=None,
        help="also count the seeds whose final return exceeds this (3D Mountain Car: 0, the goal reached)",
    )
    parser.add_argument(
        "--scalars",
        nargs="+",
        default=[],
        help="training-log tags (e.g. train/lifting_loss) to report at the end of each run: mean of the last 5 "
        "logged values, then mean [min, max] over an arm's seeds",
    )
    parser.add_argument(
        "--window",
        type=int,
        default=0,
        help="score each run by the mean of its evaluations in the last WINDOW agent steps up to --at (default 0: "
        "the evaluation at --at alone); the goal counts of --success-above stay on the evaluation at --at",
    )
    parser.add_argument(
        "--earlier",
        nargs="+",
        default=[],
        help="LABEL=EVIDENCE_JSON[:ARM]: an arm from an earlier evidence.json of this script (its run folders gone): "
        "its scores by seed, minutes and scalars as recorded, in the tables and pairs, not in the curves",
    )
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if args.window < 0 or args.window >= args.at:
        parser.error(f"--window must be in [0, --at), got {args.window}")
    if args.earlier and args.window and args.success_above is not None:
        parser.error("--earlier with --window and --success-above: the goal counts need the final evaluations")

    from rliable import library as rly
    from rliable import metrics

    arms = dict(item.split("=", 1) for item in args.runs)
    args.out.mkdir(parents=True, exist_ok=True)
    result: dict = {"at": args.at, "window": args.window, "envs": {}, "command_runs": arms}
    if args.earlier:
        result["command_earlier"] = args.earlier
    scored = f"mean of the evaluations from {args.at - args.window} to {args.at}" if args.window else "final evaluation"
    lines = [f"# DHPG against its exact ablation ({args.at} agent steps; score: {scored})", ""]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = 1 if args.success_above is None else 2  # the goal-reaching rate below the returns
    fig, axes = plt.subplots(rows, len(args.envs), figsize=(6 * len(args.envs), 4 * rows), squeeze=False)
    for env_index, env_id in enumerate(args.envs):
        data = {label: load_arm(Path(folder), env_id) for label, folder in arms.items()}
        recorded = {}
        for spec in args.earlier:
            label, runs, recorded[label] = load_earlier(spec, env_id, args.at, args.window)
            if label in data:
                raise SystemExit(f"--earlier {spec!r}: the label {label!r} is also in --runs")
            data[label] = runs
        complete = {
            label: {seed: run for seed, run in runs.items() if run["steps"][-1] >= args.at}
            for label, runs in data.items()
        }
        entry: dict = {"arms": {}, "pairs": {}}
        lines += [
            f"## {env_id}",
            "",
            f"| arm | seeds | {'final returns' if not args.window else 'scores'} by seed | mean | IQM [95% CI] (normalised) "
            "| minutes per run |"
            + (
                f" final return > {args.success_above:g} (seeds) [95% Wilson CI] |"
                if args.success_above is not None
                else ""
            ),
        ]
        lines += ["|---|---|---|---:|---:|---:|" + ("---:|" if args.success_above is not None else "")]
        for label, runs in complete.items():
            if not runs:
                lines.append(
                    f"| {label} | none reached {args.at} steps | | | | |"
                    + (" |" if args.success_above is not None else "")
                )
                continue
            seeds = sorted(runs)
            finals = np.array([final_score(runs[s], args.at, args.window) for s in seeds])
            scores = normalise(env_id, finals)[:, None]
            point, ci = rly.get_interval_estimates(
                {label: scores},
                lambda x: np.array([metrics.aggregate_iqm(x)]),
                reps=args.reps,
                random_state=seeded_random_state(args.seed),
            )
            minutes = [runs[s]["minutes"] for s in seeds if runs[s]["minutes"] is not None]
            if label in recorded:
                minutes = list(recorded[label].get("minutes", []))
            entry["arms"][label] = dict(
                seeds=seeds,
                finals=finals.tolist(),
                mean=float(finals.mean()),
                iqm_normalised=float(point[label][0]),
                iqm_ci=[float(c) for c in np.ravel(ci[label])],
                minutes=minutes,
            )
            success = ""
            if args.success_above is not None:
                count = int((np.array([score_at(runs[s], args.at) for s in seeds]) > args.success_above).sum())
                low, high = wilson_interval(count, len(seeds))
                entry["arms"][label].update(successes=count, success_rate_ci=[low, high])
                success = f" {count} of {len(seeds)} [{low:.2f}, {high:.2f}] |"
            minute_text = f"{min(minutes):.1f}-{max(minutes):.1f}" if minutes else "-"
            lines.append(
                f"| {label} | {', '.join(map(str, seeds))} | {', '.join(f'{v:.0f}' for v in finals)} | {finals.mean():.1f} "
                f"| **{point[label][0]:.3f}** [{ci[label][0][0]:.3f}, {ci[label][1][0]:.3f}] | {minute_text} |{success}"
            )
            if label in recorded:  # one recorded score per seed: no curve
                entry["arms"][label]["earlier"] = True
                continue
            steps = runs[seeds[0]]["steps"]
            steps = steps[steps <= args.at]
            curves = np.array([[score_at(runs[s], t) for t in steps] for s in seeds])
            ax = axes[0, env_index]
            ax.plot(steps, curves.mean(axis=0), label=f"{label} ({len(seeds)} seeds)")
            ax.fill_between(steps, *bootstrap_band(curves), alpha=0.2)
            if args.success_above is not None:
                rates = np.array([[success_rate_at(runs[s], t, args.success_above) for t in steps] for s in seeds])
                entry["arms"][label]["episode_success_rate"] = dict(steps=steps.tolist(), mean=rates.mean(0).tolist())
                ax = axes[1, env_index]
                ax.plot(steps, rates.mean(axis=0), label=f"{label} ({len(seeds)} seeds)")
                ax.fill_between(steps, *bootstrap_band(rates), alpha=0.2)
        if recorded:
            lines += ["", "Arms from an earlier evidence file (their run folders gone; no curve):", ""]
            lines += [f"- {spec}" for spec in args.earlier]
        if args.scalars:
            lines += [
                "",
                "Training logs at the end of each run (mean of the last 5 logged values; mean [min, max] over the seeds):",
                "",
                "| arm | " + " | ".join(args.scalars) + " |",
                "|---|" + "---:|" * len(args.scalars),
            ]
            for label, runs in complete.items():
                if not runs:
                    continue
                if label in recorded:  # as recorded in the earlier file
                    summary = recorded[label].get("final_scalars", {})
                else:
                    values = [final_scalars(runs[s]["folder"], args.scalars) for s in sorted(runs)]
                    summary = {}
                    for tag in args.scalars:
                        found = [v[tag] for v in values if tag in v]
                        if found:
                            summary[tag] = dict(
                                mean=float(np.mean(found)), min=min(found), max=max(found), runs=len(found)
                            )
                entry["arms"][label]["final_scalars"] = summary
                cells = [
                    f"{summary[t]['mean']:.3g} [{summary[t]['min']:.3g}, {summary[t]['max']:.3g}]"
                    if t in summary
                    else "-"
                    for t in args.scalars
                ]
                lines.append(f"| {label} | " + " | ".join(cells) + " |")
        goal_header = " seeds past the goal A / B | Fisher exact p |" if args.success_above is not None else ""
        if args.pairs:
            lines += [
                "",
                "| pair (A vs B) | common seeds | IQM(A) - IQM(B) [95% CI] (normalised) | P(A > B) [95% CI] |"
                + goal_header,
            ]
            lines += ["|---|---|---:|---:|" + ("---:|---:|" if goal_header else "")]
        for pair in args.pairs:
            a, b = pair.split(":")
            common = sorted(set(complete.get(a, {})) & set(complete.get(b, {})))
            if len(common) < 2:
                lines.append(
                    f"| {a} vs {b} | {len(common)} | not enough common seeds | |" + (" | |" if goal_header else "")
                )
                continue
            xa = normalise(env_id, np.array([final_score(complete[a][s], args.at, args.window) for s in common]))
            xb = normalise(env_id, np.array([final_score(complete[b][s], args.at, args.window) for s in common]))
            xa, xb = xa[:, None], xb[:, None]
            diff, diff_ci = rly.get_interval_estimates(
                {pair: (xa, xb)},
                lambda x, y: np.array([metrics.aggregate_iqm(x) - metrics.aggregate_iqm(y)]),
                reps=args.reps,
                random_state=seeded_random_state(args.seed),
            )
            prob, prob_ci = rly.get_interval_estimates(
                {pair: (xa, xb)},
                metrics.probability_of_improvement,
                reps=args.reps,
                random_state=seeded_random_state(args.seed),
            )
            entry["pairs"][pair] = dict(
                seeds=common,
                iqm_difference=float(np.ravel(diff[pair])[0]),
                iqm_difference_ci=[float(c) for c in np.ravel(diff_ci[pair])],
                probability_of_improvement=float(np.ravel(prob[pair])[0]),
                probability_ci=[float(c) for c in np.ravel(prob_ci[pair])],
            )
            d, p = entry["pairs"][pair], entry["pairs"][pair]
            goals = ""
            if args.success_above is not None:
                from scipy.stats import fisher_exact

                na = int((np.array([score_at(complete[a][s], args.at) for s in common]) > args.success_above).sum())
                nb = int((np.array([score_at(complete[b][s], args.at) for s in common]) > args.success_above).sum())
                p_value = float(fisher_exact([[na, len(common) - na], [nb, len(common) - nb]])[1])
                d.update(successes=[na, nb], fisher_p=p_value)
                goals = f" {na} / {nb} | {p_value:.3g} |"
            lines.append(
                f"| **{a}** vs {b} | {len(common)} | {d['iqm_difference']:+.3f} [{d['iqm_difference_ci'][0]:+.3f}, "
                f"{d['iqm_difference_ci'][1]:+.3f}] | {p['probability_of_improvement']:.2f} "
                f"[{p['probability_ci'][0]:.2f}, {p['probability_ci'][1]:.2f}] |{goals}"
            )
        lines.append("")
        result["envs"][env_id] = entry
        ax = axes[0, env_index]
        ax.set_title(env_id)
        ax.set_xlabel("agent steps")
        ax.set_ylabel("evaluation return (mean over seeds, 95% band)")
        ax.legend(fontsize=8)
        if args.success_above is not None:
            ax = axes[1, env_index]
            ax.set_xlabel("agent steps")
            ax.set_ylabel(f"evaluation episodes with return > {args.success_above:g}\n(mean over seeds, 95% band)")
            ax.set_ylim(-0.02, 1.02)
    fig.tight_layout()
    fig.savefig(args.out / "curves.png", dpi=120)
    lines += ["![curves](curves.png)", ""]
    (args.out / "evidence.json").write_text(json.dumps(result, indent=1))
    (args.out / "evidence.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
