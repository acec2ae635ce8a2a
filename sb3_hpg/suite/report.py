"""
``sb3-hpg report -f FOLDER [--out DIR]``: the rliable report of the rl-zoo3 runs in a results folder.

::

    sb3-hpg report -f logs --out logs/report [--at STEPS] [--reps 2000] [--seed 0] [--algos A ..] [--envs E ..] \\
        [--finished]

Reads every ``FOLDER/<algo>/<env>_<id>/evaluations.npz`` (rl-zoo3's ``EvalCallback``: the mean return of each
evaluation is one score), normalises returns per task (:func:`sb3_hpg.suite.tasks.normalise`: dm_control
return / 1000, others documented there), and writes ``DIR/report.md``, ``DIR/metrics.json`` and PNG figures:

- aggregate metrics at ``--at`` steps (default: the last evaluation step that every run reached) -- IQM, mean,
  median, optimality gap -- with stratified-bootstrap 95% confidence intervals
  (``rliable.library.get_interval_estimates``, ``rliable.metrics``), figure by
  ``rliable.plot_utils.plot_interval_estimates``;
- performance profiles (``rliable.library.create_performance_profile``, ``plot_performance_profiles``);
- probability of improvement of each DHPG variant (an algorithm named ``hpg_*``) over each other algorithm
  (``rliable.metrics.probability_of_improvement``, ``plot_probability_of_improvement``);
- sample-efficiency curves: IQM of the normalised score at each evaluation step (of any run, from the latest
  first evaluation to ``--at``; each run contributes its last evaluation at or before the step: the runs'
  own steps when they share an evaluation frequency) (``plot_sample_efficiency_curve``), and per-task curves:
  mean return over seeds with its bootstrap 95% CI.

The numbers are rliable's: the report only arranges the scores into rliable's ``(runs x tasks [x steps])``
matrices. Tasks are those every algorithm has runs on (others are listed and left out); an algorithm with more
runs on some tasks than on others uses its first ``k`` runs per task (``k`` the smallest count), by run id. The
bootstraps are seeded (``--seed``): rliable draws from NumPy's global generator and ``random_state``, both seeded
before each estimate.
"""

from __future__ import annotations

import argparse
import json
import warnings
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_hpg.suite.run import DONE_FILE
from sb3_hpg.suite.tasks import action_repeat, normalise, score_range
from sb3_hpg.zoo.exp_manager import ZooConfigError
from sb3_hpg.zoo.helpers import trained_env_kwargs

PROG = "sb3-hpg report"
METRIC_NAMES = ("IQM", "Mean", "Median", "Optimality Gap")


class ReportError(ZooConfigError):
    """A folder without runs, or runs that cannot be compared; the message says why."""


@dataclass
class EvalRun:
    """The evaluation history of one rl-zoo3 run: mean return at each evaluation step."""

    algo: str
    env_id: str
    run_id: int
    path: Path
    timesteps: np.ndarray
    returns: np.ndarray
    action_repeat: int = 1

    def score_at(self, steps: int) -> float:
        """Mean return of the last evaluation at or before ``steps``."""
        index = np.searchsorted(self.timesteps, steps, side="right") - 1
        if index < 0:
            raise ReportError(f"{self.path}: no evaluation at or before {steps} steps")
        return float(self.returns[index])


def load_runs(
    folder: Path,
    algos: Sequence[str] | None = None,
    envs: Sequence[str] | None = None,
    finished_only: bool = False,
) -> list[EvalRun]:
    """
    The runs under ``folder`` (``<algo>/<env>_<id>/evaluations.npz``), optionally only some algorithms / envs.

    :param finished_only: only the runs of ``sb3-hpg suite`` that finished (a ``suite_done.json`` marker), e.g. to
        report a grid that is still running without its runs in progress

    :raises ReportError: no run found
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ReportError(f"-f {folder}: no such folder")
    runs = []
    for path in sorted(folder.glob("*/*/evaluations.npz")):
        algo = path.parent.parent.name
        env_id, _, run_id = path.parent.name.rpartition("_")
        if (
            not run_id.isdigit()
            or algo.startswith(".")
            or (algos and algo not in algos)
            or (envs and env_id not in envs)
            or (finished_only and not (path.parent / DONE_FILE).is_file())
        ):
            continue
        try:
            with np.load(path) as data:
                timesteps, results = np.asarray(data["timesteps"]), np.asarray(data["results"], dtype=np.float64)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
            raise ReportError(
                f"{path}: not a readable evaluations file ({type(error).__name__}: {error}); an interrupted write? "
                "Move the run out of the folder, or leave it out with --algos / --envs"
            ) from error
        if len(timesteps) == 0:
            continue
        if results.shape[0] != len(timesteps) or results.size == 0:
            raise ReportError(f"{path}: {len(timesteps)} evaluation steps but results of shape {results.shape}")
        bad = ~np.isfinite(results.reshape(len(timesteps), -1)).all(axis=1)
        if bad.any():
            values = sorted({str(v) for v in results.reshape(len(timesteps), -1)[bad].ravel() if not np.isfinite(v)})
            steps = ", ".join(str(int(t)) for t in timesteps[bad][:5]) + (" ..." if bad.sum() > 5 else "")
            raise ReportError(
                f"{path}: non-finite evaluation returns ({', '.join(values)}) at step {steps}: no metric over this run "
                "would be a number to trust; move the run out of the folder, or leave it out with --algos / --envs"
            )
        order = np.argsort(timesteps, kind="stable")
        returns = results.reshape(len(timesteps), -1).mean(axis=1)
        repeat = action_repeat(env_id, trained_env_kwargs(path.parent / env_id))
        runs.append(EvalRun(algo, env_id, int(run_id), path.parent, timesteps[order], returns[order], repeat))
    if not runs:
        raise ReportError(
            f"-f {folder}: no rl-zoo3 runs with evaluations (expected {folder}/<algo>/<env>_<id>/evaluations.npz"
            f"{', algos ' + ' '.join(algos) if algos else ''}{', envs ' + ' '.join(envs) if envs else ''}"
            f"{', finished suite runs only' if finished_only else ''}; "
            "train with --eval-freq > 0)"
        )
    return runs


@dataclass
class ScoreTable:
    """rliable's input: per algorithm, normalised scores ``(runs, tasks)`` at ``steps`` and ``(runs, tasks, T)``."""

    algos: list[str]
    tasks: list[str]
    steps: int
    curve_steps: np.ndarray
    final: dict[str, np.ndarray]
    curves: dict[str, np.ndarray]
    returns: dict[str, np.ndarray]  # raw returns (runs, tasks, T), for the per-task curves
    left_out: list[str]
    frames_per_step: int | None  # the action repeat shared by every run (None: they differ)


def score_table(runs: Sequence[EvalRun], at: int | None = None) -> ScoreTable:
    """
    Arrange the runs into rliable's matrices (see the module docstring for the tasks and run counts kept).

    :param runs: the runs of :func:`load_runs`
    :param at: steps of the final scores (default: the last evaluation step every run reached)
    :raises ReportError: no task shared by all algorithms
    """
    algos = sorted({r.algo for r in runs})
    by_algo_task: dict[tuple[str, str], list[EvalRun]] = {}
    for run in sorted(runs, key=lambda r: r.run_id):
        by_algo_task.setdefault((run.algo, run.env_id), []).append(run)
    tasks = sorted(set.intersection(*({e for a, e in by_algo_task if a == algo} for algo in algos)))
    left_out = sorted({f"{a}/{e}" for a, e in by_algo_task if e not in tasks})
    if not tasks:
        raise ReportError(f"no env has runs of every algorithm ({', '.join(algos)}): {', '.join(left_out)}")
    kept = [r for (a, e), rs in by_algo_task.items() if e in tasks for r in rs]
    reached = int(min(r.timesteps[-1] for r in kept))
    if at is not None and at > reached:
        short = sorted((int(r.timesteps[-1]), f"{r.algo}/{r.path.name}") for r in kept if r.timesteps[-1] < at)
        names = ", ".join(f"{name} at {last}" for last, name in short[:4]) + (" ..." if len(short) > 4 else "")
        raise ReportError(
            f"--at {at}: past the last evaluation of {len(short)} run(s) ({names}); their score at {at} steps is not "
            f"known. The last step every run reached is {reached} (the default), or leave those runs out "
            "(--algos / --envs / --finished)"
        )
    steps = reached if at is None else int(at)
    early = sorted(f"{r.algo}/{r.path.name}" for r in kept if r.timesteps[0] > steps)
    if early:
        raise ReportError(f"--at {steps}: before the first evaluation of {', '.join(early[:4])}")
    first = max(int(r.timesteps[0]) for r in kept)
    every = sorted(set().union(*(r.timesteps.tolist() for r in kept)))
    curve_steps = np.array([t for t in every if first <= t <= steps] or [steps], dtype=np.int64)
    final, curves, returns = {}, {}, {}
    for algo in algos:
        k = min(len(by_algo_task[(algo, task)]) for task in tasks)
        final[algo] = np.array(
            [[normalise(task, by_algo_task[(algo, task)][i].score_at(steps)) for task in tasks] for i in range(k)]
        )
        raw = np.array(
            [[[by_algo_task[(algo, task)][i].score_at(t) for t in curve_steps] for task in tasks] for i in range(k)]
        ).reshape(k, len(tasks), len(curve_steps))
        returns[algo] = raw
        curves[algo] = np.stack([normalise(task, raw[:, j]) for j, task in enumerate(tasks)], axis=1)
    repeats = {r.action_repeat for r in kept}
    frames_per_step = repeats.pop() if len(repeats) == 1 else None
    return ScoreTable(algos, tasks, steps, curve_steps, final, curves, returns, left_out, frames_per_step)


def seeded_random_state(seed: int) -> np.random.RandomState:
    """Seed NumPy's global generator (rliable's bootstrap indices) and return a ``random_state`` for arch."""
    # arch >= 6 warns that random_state is deprecated; rliable 1.2 still passes it on
    warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
    np.random.seed(seed)
    return np.random.RandomState(seed)


def aggregate_func(scores: np.ndarray) -> np.ndarray:
    """IQM, mean, median and optimality gap of a ``(runs, tasks)`` matrix (rliable's metrics)."""
    from rliable import metrics

    return np.array(
        [
            metrics.aggregate_iqm(scores),
            metrics.aggregate_mean(scores),
            metrics.aggregate_median(scores),
            metrics.aggregate_optimality_gap(scores),
        ]
    )


def per_step(metric: Callable[[np.ndarray], float]) -> Callable[[np.ndarray], np.ndarray]:
    """A rliable metric of ``(runs, tasks)`` applied at each step of ``(runs, tasks, T)``."""
    return lambda scores: np.array([metric(scores[..., t]) for t in range(scores.shape[-1])])


def compute_metrics(table: ScoreTable, reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """
    Every number of the report, computed by rliable in this order (each estimate seeded with ``seed``):
    aggregate metrics, performance profiles, probabilities of improvement, IQM curves, per-task mean curves.
    """
    from rliable import library as rly
    from rliable import metrics

    out: dict[str, Any] = {"steps": table.steps, "tasks": table.tasks, "algos": table.algos}
    point, ci = rly.get_interval_estimates(
        table.final, aggregate_func, reps=reps, random_state=seeded_random_state(seed)
    )
    out["aggregate"] = {
        algo: {
            name: {"value": float(point[algo][i]), "ci": [float(c) for c in ci[algo][:, i]]}
            for i, name in enumerate(METRIC_NAMES)
        }
        for algo in table.algos
    }
    out["_aggregate_arrays"] = (point, ci)
    high = max(1.0, max(float(s.max()) for s in table.final.values()))
    tau = np.linspace(0.0, high, 81)
    seeded_random_state(seed)
    profiles, profile_cis = rly.create_performance_profile(table.final, tau, reps=reps)
    out["profiles"] = {"tau": tau, "profiles": profiles, "cis": profile_cis}
    variants = [a for a in table.algos if a.startswith("hpg_")]
    baselines = [a for a in table.algos if not a.startswith("hpg_")]
    pairs = {f"{x},{y}": (table.final[x], table.final[y]) for x in variants for y in baselines}
    out["improvement"] = {}
    if pairs:
        prob, prob_ci = rly.get_interval_estimates(
            pairs, metrics.probability_of_improvement, reps=reps, random_state=seeded_random_state(seed)
        )
        out["improvement"] = {
            pair: {"value": float(prob[pair]), "ci": [float(c) for c in np.ravel(prob_ci[pair])]} for pair in pairs
        }
        out["_improvement_arrays"] = (prob, prob_ci)
    iqm, iqm_ci = rly.get_interval_estimates(
        table.curves, per_step(metrics.aggregate_iqm), reps=reps, random_state=seeded_random_state(seed)
    )
    out["iqm_curve"] = {"steps": table.curve_steps, "point": iqm, "ci": iqm_ci}
    per_task = {}
    for j, task in enumerate(table.tasks):
        scores = {algo: table.returns[algo][:, j : j + 1, :] for algo in table.algos}
        per_task[task] = rly.get_interval_estimates(
            scores, per_step(metrics.aggregate_mean), reps=reps, random_state=seeded_random_state(seed)
        )
    out["task_curves"] = per_task
    return out


def _figures(table: ScoreTable, results: dict[str, Any], out_dir: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import seaborn as sns
    from matplotlib import pyplot as plt
    from matplotlib.lines import Line2D
    from rliable import plot_utils

    colors = dict(zip(table.algos, sns.color_palette("colorblind", n_colors=len(table.algos)), strict=True))
    handles = [Line2D([], [], color=colors[algo], lw=2, label=algo) for algo in table.algos]
    files = {}
    point, ci = results["_aggregate_arrays"]
    fig, _ = plot_utils.plot_interval_estimates(
        point,
        ci,
        metric_names=list(METRIC_NAMES),
        algorithms=table.algos,
        colors=colors,
        xlabel="Normalised score",
        xlabel_y_coordinate=-0.3,
    )
    files["aggregate"] = "aggregate_metrics.png"
    fig.savefig(out_dir / files["aggregate"], bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    profiles = results["profiles"]
    plot_utils.plot_performance_profiles(
        profiles["profiles"],
        profiles["tau"],
        performance_profile_cis=profiles["cis"],
        colors=colors,
        ax=ax,
        xlabel=r"Normalised score ($\tau$)",
    )
    ax.legend(handles=handles, loc="upper right")
    files["profiles"] = "performance_profiles.png"
    fig.savefig(out_dir / files["profiles"], bbox_inches="tight")
    plt.close(fig)

    if results["improvement"]:
        prob, prob_ci = results["_improvement_arrays"]
        fig = plt.figure(figsize=(4.5, 0.6 + 0.5 * len(prob)))
        ax = fig.add_subplot(111)
        plot_utils.plot_probability_of_improvement(prob, prob_ci, ax=ax)
        files["improvement"] = "probability_of_improvement.png"
        fig.savefig(out_dir / files["improvement"], bbox_inches="tight")
        plt.close(fig)

    curve = results["iqm_curve"]
    x, x_label = _x_axis(table)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    plot_utils.plot_sample_efficiency_curve(
        x,
        curve["point"],
        curve["ci"],
        algorithms=table.algos,
        colors=colors,
        ax=ax,
        xlabel=x_label,
        ylabel="IQM normalised score",
    )
    ax.legend(handles=handles)
    files["sample_efficiency"] = "sample_efficiency_iqm.png"
    fig.savefig(out_dir / files["sample_efficiency"], bbox_inches="tight")
    plt.close(fig)

    n = len(table.tasks)
    cols = min(4, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    for ax, task in zip(axes.flat, table.tasks, strict=False):
        task_point, task_ci = results["task_curves"][task]
        plot_utils.plot_sample_efficiency_curve(
            x,
            task_point,
            task_ci,
            algorithms=table.algos,
            colors=colors,
            ax=ax,
            xlabel=x_label,
            ylabel="Mean return",
            labelsize="medium",
            ticklabelsize="small",
        )
        ax.set_title(task, fontsize="medium")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(handles=handles, fontsize="small")
    files["task_curves"] = "per_task_curves.png"
    fig.tight_layout()
    fig.savefig(out_dir / files["task_curves"], bbox_inches="tight")
    plt.close(fig)
    return files


def _x_axis(table: ScoreTable) -> tuple[np.ndarray, str]:
    """The curves' x values and label: frames when every run has the same action repeat, else agent steps."""
    if table.frames_per_step is None:
        return table.curve_steps, "Agent steps (action repeats differ)"
    if table.frames_per_step == 1:
        return table.curve_steps, "Frames (= agent steps)"
    return table.curve_steps * table.frames_per_step, f"Frames ({table.frames_per_step} per agent step)"


def _interval(entry: dict[str, Any]) -> str:
    return f"{entry['value']:.3f} [{entry['ci'][0]:.3f}, {entry['ci'][1]:.3f}]"


def _run_count_notes(counts: dict[str, int]) -> list[str]:
    """Lines warning of what the numbers of runs do to the intervals: unequal counts, single runs."""
    notes = []
    if len(set(counts.values())) > 1:
        notes.append(
            f"Runs per algorithm differ ({min(counts.values())} to {max(counts.values())}): each interval reflects its "
            "own algorithm's number of runs, so comparisons between them are uneven (a grid still running: "
            "`--finished` reports the runs done so far)."
        )
    single = [algo for algo, n in counts.items() if n == 1]
    if single:
        notes.append(
            f"One run only ({', '.join(single)}): its bracket is that run's score, not a confidence interval, and "
            "its probabilities of improvement are 0, 0.5 or 1."
        )
    return [line for note in notes for line in ("", note)]


def _ranges_text(tasks: Sequence[str]) -> str:
    """The (min, max) return of each task, tasks of one range together: ``"(0, 1000): A, B; (0, 100): C"``."""
    by_range: dict[tuple[float, float], list[str]] = {}
    for task in tasks:
        by_range.setdefault(score_range(task), []).append(task)
    return "; ".join(f"({low:g}, {high:g}): {', '.join(names)}" for (low, high), names in by_range.items())


def _markdown(folder: Path, table: ScoreTable, results: dict[str, Any], files: dict[str, str], reps: int) -> str:
    lines = [
        f"# Report: {folder}",
        "",
        f"{len(table.algos)} algorithms x {len(table.tasks)} tasks; scores at {table.steps} agent steps (the last "
        "evaluation at or before it), normalised per task as (return - min) / (max - min) (`sb3_hpg.suite.tasks`: "
        + _ranges_text(table.tasks)
        + "). "
        f"Stratified bootstrap 95% confidence intervals, {reps} replications (rliable).",
        "",
        "## Runs",
        "",
        "| algorithm | " + " | ".join(table.tasks) + " |",
        "|---|" + "---|" * len(table.tasks),
    ]
    lines += [
        f"| {algo} | " + " | ".join([str(table.final[algo].shape[0])] * len(table.tasks)) + " |" for algo in table.algos
    ]
    if table.left_out:
        lines += ["", f"Left out (not run by every algorithm): {', '.join(table.left_out)}."]
    lines += _run_count_notes({algo: table.final[algo].shape[0] for algo in table.algos})
    lines += [
        "",
        "## Aggregate metrics",
        "",
        "| algorithm | " + " | ".join(METRIC_NAMES) + " |",
        "|---|---|---|---|---|",
    ]
    for algo in table.algos:
        lines.append(f"| {algo} | " + " | ".join(_interval(results["aggregate"][algo][m]) for m in METRIC_NAMES) + " |")
    lines += ["", f"![aggregate metrics]({files['aggregate']})", "", "## Performance profiles", ""]
    lines += [f"![performance profiles]({files['profiles']})", "", "## Probability of improvement", ""]
    if results["improvement"]:
        lines += ["| X (DHPG) | Y | P(X > Y) |", "|---|---|---|"]
        for pair, entry in results["improvement"].items():
            x, y = pair.split(",")
            lines.append(f"| {x} | {y} | {_interval(entry)} |")
        lines += ["", f"![probability of improvement]({files['improvement']})"]
    else:
        lines.append("Needs a DHPG variant (`hpg_*`) and a baseline in the folder.")
    lines += [
        "",
        "## Sample efficiency",
        "",
        "IQM of the normalised score at each evaluation step, each run's last evaluation at or before it; x axis: "
        "frames (agent steps x the action repeat of the runs' envs, when they share one).",
        "",
        f"![sample efficiency]({files['sample_efficiency']})",
        "",
        "## Per-task curves (mean return over runs)",
        "",
        f"![per-task curves]({files['task_curves']})",
        "",
    ]
    return "\n".join(lines)


def _jsonable(results: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in results.items() if k in ("steps", "tasks", "algos", "aggregate", "improvement")}


def make_report(
    folder: Path,
    out_dir: Path | None = None,
    at: int | None = None,
    reps: int = 2000,
    seed: int = 0,
    algos: Sequence[str] | None = None,
    envs: Sequence[str] | None = None,
    finished_only: bool = False,
) -> Path:
    """
    Write ``report.md``, ``metrics.json`` and the figures of the runs in ``folder`` (see the module docstring).

    :return: the path of ``report.md``
    """
    folder = Path(folder)
    out_dir = Path(out_dir) if out_dir is not None else folder / "report"
    table = score_table(load_runs(folder, algos, envs, finished_only), at)
    results = compute_metrics(table, reps=reps, seed=seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = _figures(table, results, out_dir)
    (out_dir / "metrics.json").write_text(json.dumps(_jsonable(results), indent=1))
    report = out_dir / "report.md"
    report.write_text(_markdown(folder, table, results, files, reps))
    return report


def main(argv: Sequence[str]) -> int:
    """Entry point of ``sb3-hpg report``; returns the exit status."""
    parser = argparse.ArgumentParser(prog=PROG, description="rliable report of the rl-zoo3 runs in a folder")
    parser.add_argument("-f", "--folder", required=True, help="results folder (<algo>/<env>_<id>/evaluations.npz)")
    parser.add_argument("--out", default=None, help="output folder (default FOLDER/report)")
    parser.add_argument("--at", type=int, default=None, help="steps of the final scores (default: last common)")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default 2000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstraps")
    parser.add_argument("--algos", nargs="+", default=None, help="only these algorithms")
    parser.add_argument("--envs", nargs="+", default=None, help="only these env ids")
    parser.add_argument("--finished", action="store_true", help="only finished suite runs (suite_done.json)")
    try:
        args = parser.parse_args(list(argv))
    except SystemExit as exit_:
        return int(exit_.code or 0)
    try:
        report = make_report(
            Path(args.folder), args.out, args.at, args.reps, args.seed, args.algos, args.envs, args.finished
        )
    except KeyError as error:  # a task without a score normalisation
        raise ReportError(str(error.args[0])) from error
    print(f"{PROG}: wrote {report}")
    return 0
