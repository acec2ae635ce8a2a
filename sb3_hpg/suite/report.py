"""
``sb3-hpg report -f FOLDER [--out DIR]``: the rliable report of the rl-zoo3 runs in a results folder.

::

    sb3-hpg report -f logs --out logs/report [--at STEPS] [--reps 2000] [--seed 0] [--algos A ..] [--envs E ..] \\
        [--finished] [--pairs X:Y ..]

Reads every ``FOLDER/<algo>/<env>_<id>/evaluations.npz`` (rl-zoo3's ``EvalCallback``: the mean return of each
evaluation is one score), normalises returns per task (:func:`sb3_hpg.suite.tasks.normalise`: dm_control
return / 1000, others documented there), and writes ``DIR/report.md``, ``DIR/metrics.json`` and PNG figures:

- aggregate metrics at ``--at`` steps (default: the last evaluation step that every run reached) -- IQM, mean,
  median, optimality gap -- with stratified-bootstrap 95% confidence intervals
  (``rliable.library.get_interval_estimates``, ``rliable.metrics``), figure by
  ``rliable.plot_utils.plot_interval_estimates``;
- performance profiles (``rliable.library.create_performance_profile``, ``plot_performance_profiles``);
- probability of improvement P(X > Y) (``rliable.metrics.probability_of_improvement``,
  ``plot_probability_of_improvement``) of the pairs of arms (:func:`choose_pairs`): each DHPG arm against its exact
  ablation first, then against each baseline; or the pairs named with ``--pairs X:Y ...``. An arm is a folder
  ``FOLDER/<label>/``; what it is comes from its runs' records (rl-zoo3's ``args.yml`` / ``config.yml``, the suite's
  ``suite_run.json``): a DHPG arm is ``hpg_td3`` / ``hpg_sac`` with the abstract side on, its exact ablation the same
  algorithm with ``abstract_side=False`` and every other hyper-parameter equal;
- sample-efficiency curves: IQM of the normalised score at each evaluation step (of any run, from the latest
  first evaluation to ``--at``; each run contributes its last evaluation at or before the step: the runs'
  own steps when they share an evaluation frequency) (``plot_sample_efficiency_curve``), and per-task curves:
  mean return over seeds with its bootstrap 95% CI.

Every interval is given with the number of runs it rests on, and the report warns below :data:`MIN_RUNS` runs per
task (rliable's authors recommend at least 5--10). Where the env reports success (``info["is_success"]``, e.g. 3D
Mountain Car's goal; rl-zoo3's ``EvalCallback`` keeps it in ``evaluations.npz`` as ``successes``) the report counts
the runs of each arm that succeeded, and says so when none did.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_hpg.suite.run import DONE_FILE
from sb3_hpg.suite.tasks import action_repeat, normalise, score_range
from sb3_hpg.zoo.exp_manager import ZooConfigError
from sb3_hpg.zoo.helpers import trained_env_kwargs

PROG = "sb3-hpg report"
METRIC_NAMES = ("IQM", "Mean", "Median", "Optimality Gap")
#: the zoo algorithms with an abstract side (``abstract_side``, on by default): the DHPG algorithms
DHPG_ALGOS = ("hpg_td3", "hpg_sac")
#: fewer runs per task than this get a warning (rliable's authors recommend at least 5--10)
MIN_RUNS = 5
#: hyper-parameters that do not make two arms other configurations (the yaml's run length; ``-n`` overrides it)
IGNORED_KEYS = frozenset({"n_timesteps"})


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
    #: ``info["is_success"]`` of each evaluation episode ``(evaluations, episodes)``; ``None``: the env reports none
    successes: np.ndarray | None = None

    def _index(self, steps: int) -> int:
        index = int(np.searchsorted(self.timesteps, steps, side="right")) - 1
        if index < 0:
            raise ReportError(f"{self.path}: no evaluation at or before {steps} steps")
        return index

    def score_at(self, steps: int) -> float:
        """Mean return of the last evaluation at or before ``steps``."""
        return float(self.returns[self._index(steps)])

    def successes_at(self, steps: int) -> tuple[int, int, bool] | None:
        """
        Of the last evaluation at or before ``steps``: episodes that succeeded, episodes, and whether any episode of
        any evaluation up to ``steps`` succeeded; ``None`` when the run has no success record.
        """
        if self.successes is None:
            return None
        index = self._index(steps)
        return (
            int(self.successes[index].sum()),
            int(self.successes[index].size),
            bool(self.successes[: index + 1].any()),
        )


@dataclass
class Arm:
    """
    What one label (a folder ``FOLDER/<label>/``) is: its zoo algorithm and, per env, the hyper-parameters its first
    run recorded (rl-zoo3's ``config.yml``: the yaml entry with ``-params``); ``None`` where nothing is recorded.
    """

    label: str
    algo: str
    configs: dict[str, dict[str, Any] | None]
    source: str = ""  # what the algorithm was read from

    @property
    def abstract_side(self) -> bool | None:
        """Whether its abstract side is on (``None``: not a DHPG algorithm; the default, on, where not recorded)."""
        if self.algo not in DHPG_ALGOS:
            return None
        values = {_truthy(config.get("abstract_side", True)) for config in self.configs.values() if config is not None}
        return values != {False}

    @property
    def role(self) -> str:
        """``"dhpg"`` (a DHPG algorithm, abstract side on), ``"ablation"`` (one with it off) or ``"baseline"``."""
        side = self.abstract_side
        return "baseline" if side is None else ("dhpg" if side else "ablation")


def _truthy(value: Any) -> bool:
    if isinstance(value, str):
        return value.strip().strip("'\"").lower() not in ("false", "0", "none", "")
    return bool(value)


def _read_yaml(path: Path) -> dict[str, Any] | None:
    import yaml

    try:
        return dict(yaml.load(path.read_text(), Loader=yaml.UnsafeLoader) or {})
    except (OSError, ValueError, TypeError, yaml.YAMLError):
        return None


def read_arm(label: str, runs: Sequence[EvalRun]) -> Arm:
    """
    The :class:`Arm` of a label from its runs' records: the algorithm from rl-zoo3's ``args.yml`` (else the suite's
    ``suite_run.json``, else the label), the hyper-parameters of the first run on each env from its ``config.yml``.
    """
    algo, source = "", ""
    configs: dict[str, dict[str, Any] | None] = {}
    for run in sorted(runs, key=lambda r: (r.env_id, r.run_id)):
        records = run.path / run.env_id
        if not algo:
            args = _read_yaml(records / "args.yml")
            if args and args.get("algo"):
                algo, source = str(args["algo"]), "args.yml"
            else:
                try:
                    identity = json.loads((run.path / "suite_run.json").read_text())
                    if identity.get("algo"):
                        algo, source = str(identity["algo"]), "suite_run.json"
                except (OSError, ValueError, AttributeError):
                    pass
        if configs.get(run.env_id) is None:
            configs[run.env_id] = _read_yaml(records / "config.yml")
    return Arm(label, algo or label, configs, source or "the folder name (no args.yml)")


def config_difference(x: Arm, y: Arm, tasks: Sequence[str]) -> list[str] | None:
    """
    The hyper-parameters (besides ``abstract_side`` and :data:`IGNORED_KEYS`) in which two arms differ on some of
    ``tasks``, ``["the algorithm"]`` for other algorithms; ``None`` when a task's hyper-parameters are not recorded.
    """
    if x.algo != y.algo:
        return ["the algorithm"]
    keys: set[str] = set()
    for task in tasks:
        a, b = x.configs.get(task), y.configs.get(task)
        if a is None or b is None:
            return None
        keys |= {k for k in set(a) | set(b) if a.get(k) != b.get(k)}
    return sorted(keys - {"abstract_side"} - IGNORED_KEYS)


@dataclass(frozen=True)
class Pair:
    """One probability of improvement P(x > y): ``kind`` ``"exact ablation"`` or ``"baseline"``; ``note`` what y is."""

    x: str
    y: str
    kind: str
    note: str = ""

    @property
    def key(self) -> str:
        return f"{self.x},{self.y}"


def _is_exact_ablation(x: Arm, y: Arm, tasks: Sequence[str]) -> bool:
    return x.role == "dhpg" and y.role == "ablation" and config_difference(x, y, tasks) == []


def _pair(x: Arm, y: Arm, tasks: Sequence[str]) -> Pair:
    if _is_exact_ablation(x, y, tasks):
        return Pair(x.label, y.label, "exact ablation", f"{x.label} with abstract_side=False, all else equal")
    if y.role == "ablation":
        difference = config_difference(x, y, tasks)
        if difference is None:
            why = "hyper-parameters not recorded"
        elif difference == ["the algorithm"]:
            why = f"another algorithm ({y.algo})"
        else:
            why = "differs in " + ", ".join(difference[:4]) + (" ..." if len(difference) > 4 else "")
        return Pair(
            x.label, y.label, "baseline", f"{y.algo} with abstract_side=False, not {x.label}'s exact ablation: {why}"
        )
    if y.role == "dhpg":
        return Pair(x.label, y.label, "baseline", f"another DHPG arm ({y.algo})")
    return Pair(x.label, y.label, "baseline", y.algo if y.algo != y.label else "")


def choose_pairs(
    arms: dict[str, Arm], tasks: Sequence[str], named: Sequence[tuple[str, str]] | None = None
) -> list[Pair]:
    """
    The pairs of the probabilities of improvement: the ``named`` ones (``--pairs``) in their order; else each DHPG
    arm against its exact ablation (the same algorithm and hyper-parameters, ``abstract_side=False``) first, then
    against every arm that is neither a DHPG arm nor the exact ablation of one (labels in sorted order).

    :raises ReportError: a named label that is not an arm
    """
    labels = sorted(arms)
    if named:
        pairs = []
        for x, y in named:
            for label in (x, y):
                if label not in arms:
                    raise ReportError(f"--pairs {x}:{y}: {label!r} is not an arm of the report ({', '.join(labels)})")
            if x == y:
                raise ReportError(f"--pairs {x}:{y}: an arm against itself")
            pairs.append(_pair(arms[x], arms[y], tasks))
        return pairs
    dhpg = [label for label in labels if arms[label].role == "dhpg"]
    exact = [
        _pair(arms[x], arms[y], tasks) for x in dhpg for y in labels if _is_exact_ablation(arms[x], arms[y], tasks)
    ]
    paired = {pair.y for pair in exact}
    others = [
        _pair(arms[x], arms[y], tasks) for x in dhpg for y in labels if arms[y].role != "dhpg" and y not in paired
    ]
    return exact + others


def parse_pairs(tokens: Sequence[str] | None) -> list[tuple[str, str]] | None:
    """``--pairs X:Y ...`` as ``[(X, Y), ...]``; ``None`` when not given."""
    if not tokens:
        return None
    pairs = []
    for token in tokens:
        x, sep, y = token.partition(":")
        if not sep or not x or not y or ":" in y:
            raise ReportError(f"--pairs {token!r}: expected X:Y, two arms (folder labels) of the report")
        pairs.append((x, y))
    return pairs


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
                successes = np.asarray(data["successes"], dtype=bool) if "successes" in data.files else None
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
        if successes is not None and (successes.shape[0] != len(timesteps) or successes.size == 0):
            successes = None  # not one record per evaluation: not read
        if successes is not None:
            successes = successes.reshape(len(timesteps), -1)[order]
        runs.append(
            EvalRun(algo, env_id, int(run_id), path.parent, timesteps[order], returns[order], repeat, successes)
        )
    if not runs:
        raise ReportError(
            f"-f {folder}: no rl-zoo3 runs with evaluations (expected {folder}/<algo>/<env>_<id>/evaluations.npz"
            f"{', algos ' + ' '.join(algos) if algos else ''}{', envs ' + ' '.join(envs) if envs else ''}"
            f"{', finished suite runs only' if finished_only else ''}): "
            + why_no_evaluations(folder, algos, envs, finished_only)
        )
    return runs


def _run_folders(folder: Path) -> list[Path]:
    return sorted(
        p
        for p in folder.glob("*/*")
        if p.is_dir() and not p.parent.name.startswith(".") and p.name.rpartition("_")[2].isdigit()
    )


def _no_evaluation_reason(run_dir: Path) -> str:
    """Why a run folder has no evaluation the report can read, from what it recorded (args.yml, the suite's files)."""
    env_id = run_dir.name.rpartition("_")[0]
    if (run_dir / "evaluations.npz").is_file():
        return "its evaluations.npz holds no evaluation yet"
    args = _read_yaml(run_dir / env_id / "args.yml")
    if args is None:
        if list(run_dir.glob("suite_attempt*.log")):
            return "it stopped before training started (see its suite_attempt*.log)"
        return "no evaluations.npz and no args.yml: not an rl-zoo3 run folder, or one that never started"
    freq = int(args.get("eval_freq", 0) or 0)
    marker = None
    with_marker = run_dir / DONE_FILE
    if with_marker.is_file():
        try:
            marker = json.loads(with_marker.read_text())
        except ValueError:
            marker = None
    steps = int((marker or {}).get("num_timesteps", 0) or 0) or int(args.get("n_timesteps", -1) or -1)
    if steps <= 0:  # no -n: the yaml's run length
        steps = int((_read_yaml(run_dir / env_id / "config.yml") or {}).get("n_timesteps", -1) or -1)
    if freq <= 0:
        return f"it was trained with --eval-freq {freq}: no evaluation"
    if steps > 0 and freq > steps:
        return (
            f"it evaluates every {freq} steps, after its last step ({steps}): no evaluation happened; train with "
            "--eval-freq below -n (sb3-hpg suite chooses one when --eval-freq is not given)"
        )
    if marker is None:
        return f"it has not reached its first evaluation (at step {freq}): still running, or stopped before"
    return "its evaluations.npz is missing"


def why_no_evaluations(
    folder: Path, algos: Sequence[str] | None, envs: Sequence[str] | None, finished_only: bool
) -> str:
    """The reason :func:`load_runs` found nothing to report, said from what is in ``folder``."""
    found = _run_folders(Path(folder))
    if not found:
        return "the folder holds no run folders <algo>/<env>_<id>/ (sb3-hpg train / suite write them with -f FOLDER)"
    chosen = [
        p for p in found if (not algos or p.parent.name in algos) and (not envs or p.name.rpartition("_")[0] in envs)
    ]
    if not chosen:
        labels = sorted({p.parent.name for p in found})
        env_ids = sorted({p.name.rpartition("_")[0] for p in found})
        return (
            f"none of its {len(found)} run folders is of the chosen algorithms / envs (it has {', '.join(labels)} "
            f"on {', '.join(env_ids)})"
        )
    if finished_only:
        done = [p for p in chosen if (p / DONE_FILE).is_file()]
        if not done:
            return f"none of the {len(chosen)} run folders has finished ({DONE_FILE}); leave out --finished"
        chosen = done
    reasons: dict[str, list[str]] = {}
    for run_dir in chosen:
        reasons.setdefault(_no_evaluation_reason(run_dir), []).append(f"{run_dir.parent.name}/{run_dir.name}")
    return "; ".join(
        f"{len(names)} run(s) ({', '.join(names[:3])}{' ...' if len(names) > 3 else ''}): {reason}"
        for reason, names in reasons.items()
    )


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
    arms: dict[str, Arm] = field(default_factory=dict)  # what each algorithm (label) is
    #: per algorithm and task with a success record: (episodes succeeded, episodes, any success so far) of each run
    successes: dict[str, dict[str, list[tuple[int, int, bool] | None]]] = field(default_factory=dict)

    def runs(self, algo: str) -> int:
        """Runs per task of ``algo`` (every task: the same number)."""
        return int(self.final[algo].shape[0])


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
    arms = {algo: read_arm(algo, [r for r in kept if r.algo == algo]) for algo in algos}
    successes: dict[str, dict[str, list[tuple[int, int, bool] | None]]] = {}
    for task in tasks:
        if not any(r.successes is not None for (a, e), rs in by_algo_task.items() if e == task for r in rs):
            continue
        for algo in algos:
            k = final[algo].shape[0]
            successes.setdefault(algo, {})[task] = [r.successes_at(steps) for r in by_algo_task[(algo, task)][:k]]
    return ScoreTable(
        algos, tasks, steps, curve_steps, final, curves, returns, left_out, frames_per_step, arms, successes
    )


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


def compute_metrics(
    table: ScoreTable, reps: int = 2000, seed: int = 0, pairs: Sequence[tuple[str, str]] | None = None
) -> dict[str, Any]:
    """
    Every number of the report, computed by rliable in this order (each estimate seeded with ``seed``):
    aggregate metrics, performance profiles, probabilities of improvement (the pairs of :func:`choose_pairs`, or
    ``pairs``), IQM curves, per-task mean curves.
    """
    from rliable import library as rly
    from rliable import metrics

    out: dict[str, Any] = {"steps": table.steps, "tasks": table.tasks, "algos": table.algos}
    out["runs"] = {algo: table.runs(algo) for algo in table.algos}
    arms = {algo: table.arms.get(algo) or Arm(algo, algo, {}) for algo in table.algos}
    out["arms"] = {algo: {"algo": arm.algo, "role": arm.role, "read_from": arm.source} for algo, arm in arms.items()}
    chosen = choose_pairs(arms, table.tasks, pairs)
    out["_pairs"] = chosen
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
    scores = {pair.key: (table.final[pair.x], table.final[pair.y]) for pair in chosen}
    out["improvement"] = {}
    if scores:
        prob, prob_ci = rly.get_interval_estimates(
            scores, metrics.probability_of_improvement, reps=reps, random_state=seeded_random_state(seed)
        )
        out["improvement"] = {
            pair.key: {
                "value": float(prob[pair.key]),
                "ci": [float(c) for c in np.ravel(prob_ci[pair.key])],
                "kind": pair.kind,
                "note": pair.note,
                "runs": [table.runs(pair.x), table.runs(pair.y)],
            }
            for pair in chosen
        }
        out["_improvement_arrays"] = (prob, prob_ci)
    out["successes"] = {
        algo: {
            task: {
                "runs": sum(r is not None for r in records),
                "runs_succeeding": sum(r is not None and r[0] > 0 for r in records),
                "episodes": sum(r[1] for r in records if r is not None),
                "episodes_succeeding": sum(r[0] for r in records if r is not None),
                "runs_ever_succeeding": sum(r is not None and r[2] for r in records),
            }
            for task, records in by_task.items()
        }
        for algo, by_task in table.successes.items()
    }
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
    named = {algo: _with_runs(table, algo) for algo in table.algos}  # every interval's label says its runs
    handles = [Line2D([], [], color=colors[algo], lw=2, label=named[algo]) for algo in table.algos]
    files = {}
    point, ci = results["_aggregate_arrays"]
    fig, _ = plot_utils.plot_interval_estimates(
        {named[a]: point[a] for a in table.algos},
        {named[a]: ci[a] for a in table.algos},
        metric_names=list(METRIC_NAMES),
        algorithms=[named[a] for a in table.algos],
        colors={named[a]: colors[a] for a in table.algos},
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
        # rliable draws the first pair at the bottom: reversed, the report's first pair (an exact ablation) is on top
        keys = {pair.key: f"{named[pair.x]},{named[pair.y]}" for pair in reversed(results["_pairs"])}
        fig = plt.figure(figsize=(5.5, 0.6 + 0.5 * len(prob)))
        ax = fig.add_subplot(111)
        plot_utils.plot_probability_of_improvement(
            {keys[k]: prob[k] for k in keys}, {keys[k]: prob_ci[k] for k in keys}, ax=ax
        )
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


def _runs_text(table: ScoreTable, algo: str) -> str:
    """``"3 runs"`` on one task, ``"3 runs x 2 tasks"`` on several: what an interval of ``algo`` rests on."""
    k = table.runs(algo)
    return f"{k} run{'s' * (k != 1)}" + (f" x {len(table.tasks)} tasks" if len(table.tasks) > 1 else "")


def _with_runs(table: ScoreTable, algo: str) -> str:
    return f"{algo} (n={table.runs(algo)})"


def _run_count_notes(counts: dict[str, int]) -> list[str]:
    """Lines warning of what the numbers of runs do to the intervals: unequal counts, few runs, single runs."""
    notes = []
    if len(set(counts.values())) > 1:
        notes.append(
            f"Runs per algorithm differ ({min(counts.values())} to {max(counts.values())}): each interval reflects its "
            "own algorithm's number of runs, so comparisons between them are uneven (a grid still running: "
            "`--finished` reports the runs done so far)."
        )
    few = {algo: n for algo, n in counts.items() if 1 < n < MIN_RUNS}
    if few:
        notes.append(
            f"**Few runs** ({', '.join(f'{algo} {n}' for algo, n in few.items())} per task, fewer than {MIN_RUNS}; "
            "rliable's authors recommend at least 5-10): a bootstrap over so few runs can only resample the scores "
            "it has, so its intervals are too narrow (2 runs with the same score give an interval of width 0). "
            "Read these numbers as a description of these runs, not as evidence of a difference."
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


def _arm_text(table: ScoreTable, results: dict[str, Any], algo: str) -> str:
    """What an arm is, for the Arms table."""
    arm = table.arms.get(algo) or Arm(algo, algo, {})
    if arm.role == "dhpg":
        return f"DHPG ({arm.algo}, abstract side on)"
    ablation_of = [p.x for p in results["_pairs"] if p.y == algo and p.kind == "exact ablation"]
    if arm.role == "ablation":
        if ablation_of:
            return (
                f"the exact ablation of {', '.join(ablation_of)} ({arm.algo} with abstract_side=False, all else equal)"
            )
        return f"{arm.algo} with abstract_side=False (no DHPG arm with the same other hyper-parameters here)"
    return f"baseline ({arm.algo})" if arm.algo != algo else "baseline"


def _successes_lines(table: ScoreTable, results: dict[str, Any]) -> list[str]:
    """The Successes section: runs and episodes that met the env's success condition, per arm and task."""
    if not results.get("successes"):
        return []
    lines = [
        "",
        "## Successes",
        "",
        f"Evaluation episodes that met the env's success condition (`info[\"is_success\"]`, e.g. 3D Mountain Car's "
        f"goal) in each run's evaluation at {table.steps} steps (the last at or before it), and the runs that "
        "succeeded in any evaluation up to then.",
        "",
        f"| algorithm | task | runs succeeding at {table.steps} | episodes succeeding | runs succeeding in any evaluation |",
        "|---|---|---|---|---|",
    ]
    never = []
    for algo in table.algos:
        for task, entry in results["successes"].get(algo, {}).items():
            if entry["runs"] == 0:
                lines.append(f"| {algo} | {task} | no success record | | |")
                continue
            lines.append(
                f"| {algo} | {task} | {entry['runs_succeeding']} of {entry['runs']} | "
                f"{entry['episodes_succeeding']} of {entry['episodes']} | {entry['runs_ever_succeeding']} of "
                f"{entry['runs']} |"
            )
            if entry["runs_ever_succeeding"] == 0:
                never.append(f"{algo} on {task} ({entry['runs']} run{'s' * (entry['runs'] != 1)})")
    if never:
        lines += ["", f"No run succeeded in any evaluation up to {table.steps} steps: {'; '.join(never)}."]
    return lines


def _markdown(folder: Path, table: ScoreTable, results: dict[str, Any], files: dict[str, str], reps: int) -> str:
    counts = {algo: table.runs(algo) for algo in table.algos}
    lines = [
        f"# Report: {folder}",
        "",
        f"{len(table.algos)} algorithms x {len(table.tasks)} tasks; scores at {table.steps} agent steps (the last "
        "evaluation at or before it), normalised per task as (return - min) / (max - min) (`sb3_hpg.suite.tasks`: "
        + _ranges_text(table.tasks)
        + "). "
        f"Stratified bootstrap 95% confidence intervals, {reps} replications (rliable); each interval is given with "
        "the runs it rests on (n: runs per task).",
        *_run_count_notes(counts),
        "",
        "## Runs",
        "",
        "| algorithm | " + " | ".join(table.tasks) + " |",
        "|---|" + "---|" * len(table.tasks),
    ]
    lines += [f"| {algo} | " + " | ".join([str(counts[algo])] * len(table.tasks)) + " |" for algo in table.algos]
    if table.left_out:
        lines += ["", f"Left out (not run by every algorithm): {', '.join(table.left_out)}."]
    lines += ["", "## Arms", "", "| arm | algorithm | what it is | read from |", "|---|---|---|---|"]
    for algo in table.algos:
        arm = table.arms.get(algo) or Arm(algo, algo, {}, "the folder name")
        lines.append(f"| {algo} | {arm.algo} | {_arm_text(table, results, algo)} | {arm.source or 'the folder name'} |")
    lines += [
        "",
        "## Aggregate metrics",
        "",
        "| algorithm | runs | " + " | ".join(METRIC_NAMES) + " |",
        "|---|---|---|---|---|---|",
    ]
    for algo in table.algos:
        intervals = " | ".join(_interval(results["aggregate"][algo][m]) for m in METRIC_NAMES)
        lines.append(f"| {algo} | {_runs_text(table, algo)} | {intervals} |")
    lines += ["", f"![aggregate metrics]({files['aggregate']})", "", "## Performance profiles", ""]
    lines += [f"![performance profiles]({files['profiles']})", "", "## Probability of improvement", ""]
    if results["improvement"]:
        lines += [
            "P(X > Y): the probability that a run of X scores higher than a run of Y on a task (rliable). Each DHPG "
            "arm against its exact ablation first: the comparison that isolates the abstract side.",
            "",
            "| X | Y | Y is | runs (X, Y) | P(X > Y) |",
            "|---|---|---|---|---|",
        ]
        for pair in results["_pairs"]:
            entry = results["improvement"][pair.key]
            what = pair.kind + (f": {pair.note}" if pair.note else "")
            runs = f"{counts[pair.x]}, {counts[pair.y]}"
            lines.append(f"| {pair.x} | {pair.y} | {what} | {runs} | {_interval(entry)} |")
        lines += ["", f"![probability of improvement]({files['improvement']})"]
    else:
        lines.append(
            "No pair to compare: needs a DHPG arm (hpg_td3 / hpg_sac with the abstract side on) and another arm "
            "(its exact ablation `abstract_side=False`, or a baseline); or name the pairs with `--pairs X:Y`."
        )
    lines += _successes_lines(table, results)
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
    keys = ("steps", "tasks", "algos", "runs", "arms", "aggregate", "improvement", "successes")
    return {k: v for k, v in results.items() if k in keys}


def make_report(
    folder: Path,
    out_dir: Path | None = None,
    at: int | None = None,
    reps: int = 2000,
    seed: int = 0,
    algos: Sequence[str] | None = None,
    envs: Sequence[str] | None = None,
    finished_only: bool = False,
    pairs: Sequence[tuple[str, str]] | None = None,
) -> Path:
    """
    Write ``report.md``, ``metrics.json`` and the figures of the runs in ``folder`` (see the module docstring).

    :param pairs: the pairs ``(X, Y)`` of the probabilities of improvement (default: :func:`choose_pairs`)
    :return: the path of ``report.md``
    """
    folder = Path(folder)
    out_dir = Path(out_dir) if out_dir is not None else folder / "report"
    table = score_table(load_runs(folder, algos, envs, finished_only), at)
    results = compute_metrics(table, reps=reps, seed=seed, pairs=pairs)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = _figures(table, results, out_dir)
    (out_dir / "metrics.json").write_text(json.dumps(_jsonable(results), indent=1))
    report = out_dir / "report.md"
    report.write_text(_markdown(folder, table, results, files, reps))
    return report


def build_parser() -> argparse.ArgumentParser:
    """The flags of ``sb3-hpg report``."""
    parser = argparse.ArgumentParser(prog=PROG, description="rliable report of the rl-zoo3 runs in a folder")
    parser.add_argument("-f", "--folder", required=True, help="results folder (<algo>/<env>_<id>/evaluations.npz)")
    parser.add_argument("--out", default=None, help="output folder (default FOLDER/report)")
    parser.add_argument("--at", type=int, default=None, help="steps of the final scores (default: last common)")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default 2000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstraps")
    parser.add_argument("--algos", nargs="+", default=None, help="only these algorithms")
    parser.add_argument("--envs", nargs="+", default=None, help="only these env ids")
    parser.add_argument("--finished", action="store_true", help="only finished suite runs (suite_done.json)")
    parser.add_argument(
        "--pairs",
        nargs="+",
        default=None,
        metavar="X:Y",
        help="the pairs of P(X > Y), arms by label (default: each DHPG arm against its exact ablation, then the "
        "baselines)",
    )
    return parser


def main(argv: Sequence[str]) -> int:
    """Entry point of ``sb3-hpg report``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(list(argv))
    except SystemExit as exit_:
        return int(exit_.code or 0)
    pairs = parse_pairs(args.pairs)
    try:
        report = make_report(
            Path(args.folder), args.out, args.at, args.reps, args.seed, args.algos, args.envs, args.finished, pairs
        )
    except KeyError as error:  # a task without a score normalisation
        raise ReportError(str(error.args[0])) from error
    for line in summary_lines(json.loads((report.parent / "metrics.json").read_text())):
        print(f"{PROG}: {line}")
    print(f"{PROG}: wrote {report}")
    return 0


def summary_lines(metrics: dict[str, Any]) -> list[str]:
    """The report's comparisons in a few lines (from its ``metrics.json``): each pair's P(X > Y) with its runs, the
    runs that succeeded where the env reports success, and the warning of too few runs."""
    runs = metrics.get("runs", {})
    lines = []
    for key, entry in metrics.get("improvement", {}).items():
        x, y = key.split(",")
        lines.append(
            f"P({x} > {y}) = {_interval(entry)} ({entry.get('kind', '')}; {runs.get(x)} and {runs.get(y)} runs per task)"
        )
    for algo, by_task in metrics.get("successes", {}).items():
        for task, entry in by_task.items():
            if entry["runs"]:
                lines.append(
                    f"{algo} on {task}: {entry['runs_ever_succeeding']} of {entry['runs']} runs succeeded in an "
                    "evaluation" + (" (none)" if entry["runs_ever_succeeding"] == 0 else "")
                )
    few = sorted(algo for algo, n in runs.items() if n < MIN_RUNS)
    if few:
        lines.append(
            f"warning: fewer than {MIN_RUNS} runs per task ({', '.join(f'{a} {runs[a]}' for a in few)}): the intervals "
            "are too narrow to tell arms apart (rliable's authors recommend at least 5-10 runs)"
        )
    return lines
