"""
``sb3-hpg suite``: a grid of rl-zoo3 training runs (algorithms x envs x seeds) executed as Ray tasks.

::

    sb3-hpg suite --algos hpg_td3 drqv2 --task-set paper-dmc-pixels --seeds 0 1 2 -f logs --save-freq 50000 \\
        [--address HOST:PORT] [--cpus-per-run 1] [--gpus-per-run 0.25] [--max-retries 2] [sb3-hpg train flags]
    sb3-hpg suite --algos hpg_sac hpg_sac_fp32=hpg_sac sac --envs DMC-cartpole-swingup-pixels-v0 --seeds 0 1 2 \\
        -params batch_size:128 --algo-params hpg_sac mixed_precision:"'bf16'" ...

- Each run is ``sb3-hpg train --algo A --env E --seed S -f FOLDER [-n N] [other flags]`` in a subprocess
  (:mod:`sb3_hpg.suite.run`) that a Ray task with ``--cpus-per-run`` CPUs and ``--gpus-per-run`` GPUs waits on;
  it writes rl-zoo3's layout in ``FOLDER/A/E_{S+1}/`` (``evaluations.npz``, models, ``config.yml`` ...), its
  output to ``FOLDER/A/E_{S+1}/suite_attempt{K}.log`` (K: the first number no earlier attempt's log has).
- Variants: ``--algos LABEL=ALGO`` runs the zoo algorithm ``ALGO`` (its yaml) in ``FOLDER/LABEL/``, so one grid can
  hold an algorithm in several configurations (``sb3-hpg report`` shows each folder as one algorithm);
  ``--algo-params LABEL KEY:VALUE ...`` adds hyper-parameters to that label's runs only (after the shared
  ``-params``, which they override), e.g. ``mixed_precision`` for the algorithms that have it.
- Evaluation: without ``--eval-freq`` each run evaluates 10 times (every ``n / 10`` steps of its ``-n`` or yaml
  ``n_timesteps``, at most every 25,000 steps: rl-zoo3's default, which gives a run of fewer steps no evaluation
  at all), and the suite says so; ``--eval-episodes`` as rl-zoo3 (default 5). :func:`with_default_evaluation`.
- Order: runs start seed by seed (every algorithm and env on seed 0, then seed 1, ...), so a grid stopped half-way
  has every algorithm on the same seeds.
- Ray: a new local Ray instance by default (``ray.init(address="local")``, even when ``ray start`` runs a cluster on
  the machine; ``--num-cpus`` / ``--num-gpus`` limit what it offers),
  ``--address`` joins a running cluster (``ray start --head`` / ``ray start --address ...``). A local instance
  runs without Ray's dashboard, with an authentication token of the driver process only (nothing written to
  ``~/.ray``), and is shut down at the end.
- Results on a cluster: ``FOLDER`` must be a **shared path**, mounted at the same absolute path on every node (NFS,
  a cluster file system). The suite writes a token in ``FOLDER/.sb3_hpg_suite/token`` and each task checks it before
  training: a task on a node that does not see the driver's folder fails at once, naming the node and the folder.
- Faults: with ``--save-freq N`` each run checkpoints model, replay buffer and evaluation history every ``N`` steps;
  a run whose subprocess or Ray worker dies is started again from its last checkpoint, up to ``--max-retries``
  times, then reported failed with its log path (the other runs go on). Started again, the suite skips the runs
  with a completion marker (``suite_done.json``) and resumes the others from their checkpoints.
- Progress: an overall bar (runs done / failed / running, total frames per second) and a line per running run
  (steps, frames per second: env steps x action repeat).
- Safety (:mod:`sb3_hpg.suite.state`): everything that can be checked is checked before the folder is written to;
  one driver per folder (``-f/.sb3_hpg_suite/driver.lock``) and one writer per run folder; each run folder records
  its identity (``suite_run.json``) and the suite never trains into a folder of another run; state files are
  written atomically; an error that another attempt would repeat is not retried; Ctrl-C / SIGTERM stop the grid
  with ``status.json`` written (exit status 130); a local Ray's processes die with the driver, even on SIGKILL
  (:func:`start_reaper`); runs train at the driver's niceness (``RAY_worker_niceness=0``), not Ray's 15.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import ctypes
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from sb3_hpg.suite.run import CONFIG_STATUS, DONE_FILE, PROGRESS_PREFIX, checkpoint_dirs, read_done
from sb3_hpg.suite.state import (
    IDENTITY_FILE,
    FolderLock,
    LockedError,
    atomic_write_text,
    describe_holder,
    folder_state,
    identity_difference,
    read_identity,
    run_identity,
)
from sb3_hpg.suite.tasks import TASK_SETS, task_set
from sb3_hpg.zoo.exp_manager import ZooConfigError
from sb3_hpg.zoo.helpers import ZOO_EVAL_FREQ

PROG = "sb3-hpg suite"
STATE_DIR = Path(".sb3_hpg_suite")
TOKEN_FILE = STATE_DIR / "token"
DRIVER_LOCK_FILE = STATE_DIR / "driver.lock"
STATUS_FILE = STATE_DIR / "status.json"
WORKER_PID_FILE = "suite_worker.pid"
#: Ray's niceness of its worker processes (added to the raylet's); Ray's default is 15, which a run's training
#: subprocess would inherit: with any other work on the machine the grid starves
WORKER_NICENESS_ENV = "RAY_worker_niceness"
#: flags that the suite sets for each run itself
RESERVED_TRAIN_FLAGS = ("--algo", "--env", "--seed", "-f", "--log-folder", "-i", "--trained-agent", "-optimize")


class SuiteError(ZooConfigError):
    """Bad suite input (unknown algo / env / task set, unreachable cluster, folder not shared); the message says why."""


@dataclass(frozen=True)
class RunSpec:
    """
    One run of the grid: zoo algorithm ``algo`` on ``env_id`` with ``seed``, in
    ``<folder>/<label>/<env_id>_<seed + 1>`` (``label`` defaults to ``algo``; a variant has its own), with the extra
    hyper-parameters ``params`` (``KEY:VALUE`` items of rl-zoo3's ``-params``).
    """

    algo: str
    env_id: str
    seed: int
    label: str = ""
    params: tuple[str, ...] = ()
    #: flags the suite adds to this run's (the evaluation frequency it chooses, see :func:`with_default_evaluation`)
    extra_args: tuple[str, ...] = ()

    @property
    def folder_name(self) -> str:
        return self.label or self.algo

    @property
    def name(self) -> str:
        return f"{self.folder_name}/{self.env_id}/seed{self.seed}"

    def run_dir(self, folder: Path) -> Path:
        return Path(folder) / self.folder_name / f"{self.env_id}_{self.seed + 1}"

    def train_args(self, shared: Sequence[str]) -> list[str]:
        """``sb3-hpg train`` flags of this run: :attr:`extra_args`, then ``shared`` with :attr:`params` merged into
        its ``-params``."""
        return [*self.extra_args, *merge_params(shared, self.params)]


#: rl-zoo3's flag for hyper-parameter overrides (``-params KEY:VALUE ...``) and its long form
PARAMS_FLAGS = ("-params", "--hyperparams")


def merge_params(train_args: Sequence[str], extra: Sequence[str]) -> list[str]:
    """
    ``train_args`` with the ``KEY:VALUE`` items ``extra`` appended to its ``-params`` (one ``-params`` flag at the
    end; rl-zoo3 keeps only the last one given, so items of several are merged here, later ones winning).
    """
    if not extra:
        return list(train_args)
    rest: list[str] = []
    items: list[str] = []
    args = list(train_args)
    i = 0
    while i < len(args):
        if args[i] in PARAMS_FLAGS:
            i += 1
            while i < len(args) and not args[i].startswith("-"):
                items.append(args[i])
                i += 1
        else:
            rest.append(args[i])
            i += 1
    return [*rest, "-params", *items, *extra]


@dataclass
class RunState:
    """What the driver knows about one run."""

    spec: RunSpec
    state: str = "pending"  # pending, queued (submitted to Ray), running, retrying, done, skipped, failed
    attempts: int = 0
    steps: int = 0
    start_steps: int = 0  # where this attempt started (a resumed run starts at its checkpoint)
    fps: float = 0.0
    frames_per_s: float = 0.0
    error: str = ""
    log: str = ""
    history: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------- the Ray side


def _die_with_parent() -> None:
    """``preexec_fn`` of a run's subprocess: SIGKILL it when its Ray worker dies (Linux ``PR_SET_PDEATHSIG``)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)


def _set_niceness(target: int) -> None:
    """Set this process's niceness to ``target`` where the system allows it (raising it always is; lowering it
    needs privileges): a run trains at the priority of the user who started the suite, not at Ray's worker's."""
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, target)


def _preexec(niceness: int | None) -> Any:
    def preexec() -> None:
        _die_with_parent()
        if niceness is not None:
            _set_niceness(niceness)

    return preexec


def check_shared_folder(folder: Path, token: str) -> None:
    """
    Raise :class:`SuiteError` unless ``folder`` holds the driver's token (the folder is shared with this node).

    :param folder: the results folder (absolute path)
    :param token: the token the driver wrote in ``folder/.sb3_hpg_suite/token``
    """
    path = Path(folder) / TOKEN_FILE
    found = path.read_text().strip() if path.is_file() else None
    if found != token:
        raise SuiteError(
            f"node {socket.gethostname()}: the results folder {folder} is not the driver's "
            f"({path} {'missing' if found is None else 'holds another token'}); on a Ray cluster -f must be a "
            "shared path mounted at the same absolute path on every node"
        )


def run_attempt(
    spec: RunSpec,
    folder: str,
    token: str,
    attempt: int,
    save_freq: int,
    train_args: list[str],
    board: Any,
    threads: int,
    niceness: int | None = None,
) -> dict[str, Any]:
    """
    The body of a run's Ray task: check the shared folder, start :mod:`sb3_hpg.suite.run` in a subprocess (at the
    driver's ``niceness`` where the system allows), copy its output to the log file, report its progress lines to
    the ``board`` actor, return its exit status and the error it reported, if any.
    """
    import ray

    check_shared_folder(Path(folder), token)
    run_dir = spec.run_dir(Path(folder))
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / WORKER_PID_FILE, str(os.getpid()))
    index = attempt  # a later invocation of the suite (resuming the run) keeps the earlier attempts' logs
    while (run_dir / f"suite_attempt{index}.log").exists():
        index += 1
    log_path = run_dir / f"suite_attempt{index}.log"
    args = ["--algo", spec.algo, "--env", spec.env_id, "--seed", str(spec.seed), "-f", folder]
    args += spec.train_args(train_args)
    command = [sys.executable, "-u", "-m", "sb3_hpg.suite.run", str(run_dir), str(save_freq), "--", *args]
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    with open(log_path, "w") as log:
        node = ray.get_runtime_context().get_node_id()
        gpus = f"gpus {ray.get_gpu_ids()} CUDA_VISIBLE_DEVICES={os.environ.get('CUDA_VISIBLE_DEVICES', '')}"
        log.write(f"# host {socket.gethostname()} node {node} pid {os.getpid()} {gpus}: {' '.join(command)}\n")
        log.write(f"# started {time.time():.3f}\n")
        log.flush()
        process = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            preexec_fn=_preexec(niceness),
        )
        nice = os.getpriority(os.PRIO_PROCESS, process.pid)
        log.write(f"# training nice {nice} (worker {os.nice(0)}, driver {niceness})\n")
        if niceness is not None and nice > niceness:
            log.write(
                f"# warning: the training runs at nice {nice}, below the driver's priority ({niceness}): the Ray "
                f"cluster's workers are niced; start its nodes with {WORKER_NICENESS_ENV}=0 ray start ...\n"
            )
        log.flush()
        board.update.remote(
            spec.name,
            state="running",
            attempt=attempt,
            log=str(log_path),
            steps=0,
            start_steps=0,
            fps=0.0,
            frames_per_s=0.0,
        )
        assert process.stdout is not None
        error: dict[str, Any] = {}
        for line in process.stdout:
            log.write(line)
            if line.startswith(PROGRESS_PREFIX):
                with contextlib.suppress(ValueError):
                    fields = json.loads(line[len(PROGRESS_PREFIX) :])
                    if "error" in fields:
                        error = fields
                    else:
                        board.update.remote(spec.name, **fields)
        returncode = process.wait()
        log.write(f"# ended {time.time():.3f} exit status {returncode}\n")
    return {
        "returncode": returncode,
        "log": str(log_path),
        "host": socket.gethostname(),
        "error": str(error.get("error", "")),
        "deterministic": bool(error.get("deterministic", False)) or returncode == CONFIG_STATUS,
    }


class ProgressBoard:
    """Ray actor: the latest state / steps / fps each run's task reported (polled by the driver)."""

    def __init__(self) -> None:
        self.runs: dict[str, dict[str, Any]] = {}

    def update(self, name: str, **fields: Any) -> None:
        self.runs.setdefault(name, {}).update(fields)

    def snapshot(self) -> dict[str, dict[str, Any]]:
        return self.runs


# ---------------------------------------------------------------------------- the driver


def _check_address(address: str) -> None:
    """Fail fast, with a clear message, when ``--address HOST:PORT`` does not answer."""
    if address in ("auto", "local") or address.startswith("ray://"):
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise SuiteError(f"--address {address!r}: expected HOST:PORT of a Ray head node (ray start --head), or 'auto'")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as error:
        raise SuiteError(
            f"--address {address}: no Ray cluster reachable there ({error}); start one with "
            "`ray start --head --port PORT` and pass HOST:PORT"
        ) from error


def parse_algos(tokens: Sequence[str]) -> list[tuple[str, str]]:
    """
    ``(label, algo)`` of each ``--algos`` token: ``ALGO`` (its own label) or ``LABEL=ALGO`` (a variant).

    :raises SuiteError: an empty or repeated label, or one that is not a plain folder name
    """
    pairs: list[tuple[str, str]] = []
    for token in tokens:
        label, sep, algo = token.partition("=")
        if not sep:
            algo = label
        if not label or not algo or "/" in label or label.startswith(".") or label in ("..",):
            raise SuiteError(f"--algos {token!r}: expected ALGO or LABEL=ALGO, LABEL a folder name (no '/')")
        if label in {lab for lab, _ in pairs}:
            raise SuiteError(f"--algos: {label!r} given twice (name a variant LABEL=ALGO)")
        pairs.append((label, algo))
    return pairs


def parse_algo_params(groups: Sequence[Sequence[str]], labels: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """
    The ``--algo-params LABEL KEY:VALUE ...`` groups as ``{label: items}`` (a label given twice: items joined).

    :raises SuiteError: a label that is not in ``--algos``, or an item that is not ``KEY:VALUE``
    """
    params: dict[str, tuple[str, ...]] = {}
    for group in groups:
        label, items = group[0], tuple(group[1:])
        if label not in labels:
            raise SuiteError(f"--algo-params {label}: not one of --algos ({', '.join(labels)})")
        if not items:
            raise SuiteError(f"--algo-params {label}: no KEY:VALUE items")
        for item in items:
            if ":" not in item or item.startswith(":"):
                raise SuiteError(f"--algo-params {label}: {item!r} is not KEY:VALUE (rl-zoo3 -params syntax)")
        params[label] = params.get(label, ()) + items
    return params


def build_grid(
    algos: Sequence[str],
    envs: Sequence[str],
    seeds: Sequence[int],
    algo_params: dict[str, tuple[str, ...]] | None = None,
) -> list[RunSpec]:
    """
    The runs of ``algos x envs x seeds``, seed by seed (all algorithms and envs on the first seed, then the next),
    checked: known rl-zoo3 algorithms, registered env ids, a yaml entry in the default hyper-parameter file,
    seeds >= 0.

    :param algos: ``--algos`` tokens, ``ALGO`` or ``LABEL=ALGO``
    :param algo_params: extra ``-params`` items per label
    :raises SuiteError: the first problem found
    """
    import rl_zoo3.utils

    from sb3_hpg.zoo.helpers import check_env_id
    from sb3_hpg.zoo.registration import register

    register()
    pairs = parse_algos(algos)
    for label, algo in pairs:
        if algo not in rl_zoo3.utils.ALGOS:
            raise SuiteError(f"--algos: unknown algorithm {algo!r}; valid: {', '.join(sorted(rl_zoo3.utils.ALGOS))}")
        if label != algo and label in rl_zoo3.utils.ALGOS:
            raise SuiteError(
                f"--algos {label}={algo}: {label!r} is another algorithm's name (its runs would be reported as "
                f"{label}); choose a label such as {algo}_{label}"
            )
    for env_id in envs:
        try:
            check_env_id(env_id)
        except ZooConfigError as error:
            raise SuiteError(str(error)) from error
    for seed in seeds:
        if seed < 0:
            raise SuiteError(f"--seeds: {seed} is negative (the run folder is <env>_<seed + 1>)")
    params = algo_params or {}
    return [
        RunSpec(algo, env_id, seed, label="" if label == algo else label, params=params.get(label, ()))
        for seed in seeds
        for env_id in envs
        for label, algo in pairs
    ]


def _check_configs(grid: Sequence[RunSpec], train_args: Sequence[str]) -> None:
    """
    Fail before any run starts on what would fail every attempt of a run: a default yaml file without the env,
    and hyper-parameters (the yaml entry with the shared ``-params`` and each label's ``--algo-params``) that the
    algorithm does not take or that have the wrong type (see :func:`sb3_hpg.zoo.exp_manager.check_hyperparams`).
    """
    from sb3_hpg.zoo.exp_manager import check_config_has_env
    from sb3_hpg.zoo.helpers import has_flag
    from sb3_hpg.zoo.registration import default_config

    if has_flag(train_args, "-conf", "--conf-file"):
        return
    for spec in {(s.algo, s.env_id) for s in grid}:
        path = default_config(spec[0])
        if path is not None:
            try:
                check_config_has_env(str(path), spec[0], spec[1], is_atari=False)
            except ZooConfigError as error:
                raise SuiteError(str(error)) from error
    for spec in sorted({(s.folder_name, s.algo, s.env_id, s.params) for s in grid}):
        _check_params(*spec, train_args)


def params_items(args: Sequence[str]) -> list[str]:
    """The ``KEY:VALUE`` items of every ``-params`` / ``--hyperparams`` flag in ``args``, in order."""
    items: list[str] = []
    args = list(args)
    for i, arg in enumerate(args):
        if arg in PARAMS_FLAGS:
            for item in args[i + 1 :]:
                if item.startswith("-"):
                    break
                items.append(item)
    return items


def yaml_entry(algo: str, env_id: str, train_args: Sequence[str]) -> dict[str, Any] | None:
    """
    ``{"file": path, "entry": {...}}``: the yaml entry a run of ``algo`` on ``env_id`` takes its hyper-parameters
    from (``-conf`` or the default file; the env's entry, else ``default``), or ``None`` when there is none.
    """
    import yaml

    from sb3_hpg.zoo.helpers import peek_flag
    from sb3_hpg.zoo.registration import default_config

    conf = peek_flag(train_args, "-conf", "--conf-file")
    path = Path(conf) if conf else default_config(algo)
    if path is None or path.suffix not in (".yml", ".yaml") or not path.is_file():
        return None if path is None else {"file": str(path), "entry": None}
    try:
        entries = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError:
        return {"file": str(path), "entry": None}
    entry = entries.get(env_id, entries.get("default")) if isinstance(entries, dict) else None
    return {"file": str(path.resolve()), "entry": entry}


def _check_params(label: str, algo: str, env_id: str, params: tuple[str, ...], train_args: Sequence[str]) -> None:
    """Fail before any run starts when the ``-params`` of a label (shared and its own) do not fit ``algo``."""
    from sb3_hpg.zoo.exp_manager import check_hyperparams
    from sb3_hpg.zoo.registration import default_config

    path = default_config(algo)
    found = yaml_entry(algo, env_id, [])
    if path is None or found is None or not isinstance(found["entry"], dict):
        return
    entry = dict(found["entry"])
    overrides = dict(item.partition(":")[::2] for item in params_items(merge_params(train_args, params)))
    for key, value in overrides.items():  # rl-zoo3 evaluates the values; literals are enough for the checks
        try:
            entry[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            entry[key] = value
    try:
        check_hyperparams(algo, entry, f"{path} ({env_id})", overrides=list(overrides))
    except ZooConfigError as error:
        where = f"--algo-params {label} ({algo})" if params else f"{label} on {env_id}"
        raise SuiteError(f"{where}: {error}") from error


#: rl-zoo3's evaluation episodes when ``--eval-episodes`` is not given
ZOO_EVAL_EPISODES = 5
#: evaluations per run that the suite's default frequency gives (``--eval-freq`` not given)
EVALUATIONS_PER_RUN = 10


def default_eval_freq(n_timesteps: int) -> int:
    """The suite's evaluation frequency for a run of ``n_timesteps`` steps: :data:`EVALUATIONS_PER_RUN` evaluations,
    never less often than rl-zoo3's every :data:`ZOO_EVAL_FREQ` steps."""
    return max(1, min(ZOO_EVAL_FREQ, int(n_timesteps) // EVALUATIONS_PER_RUN))


def run_length(spec: RunSpec, train_args: Sequence[str]) -> int | None:
    """The steps a run trains: ``-n``, else ``n_timesteps`` of its ``-params``, else its yaml entry's; ``None``
    when not known (a yaml entry that cannot be read)."""
    from sb3_hpg.zoo.helpers import peek_flag

    args = spec.train_args(train_args)
    n = peek_flag(args, "-n", "--n-timesteps")
    if n is not None and int(n) > 0:
        return int(n)
    items = dict(item.partition(":")[::2] for item in params_items(args))
    value: Any = items.get("n_timesteps")
    if value is None:
        found = yaml_entry(spec.algo, spec.env_id, train_args)
        entry = found.get("entry") if found else None
        value = entry.get("n_timesteps") if isinstance(entry, dict) else None
    try:
        return int(float(value)) if value is not None else None
    except (TypeError, ValueError):
        return None


def with_default_evaluation(grid: Sequence[RunSpec], train_args: Sequence[str]) -> tuple[list[RunSpec], list[str]]:
    """
    The grid with an evaluation frequency fit for each run's length when ``--eval-freq`` is not given: rl-zoo3's
    default (every 25,000 steps) gives no evaluation at all to a run of fewer steps, and ``sb3-hpg report`` has
    nothing to read. Each run of ``n`` steps evaluates every :func:`default_eval_freq` ``(n)`` steps (the flag is
    added where that differs from rl-zoo3's default). With ``--eval-freq`` given: notes on the runs it leaves
    without an evaluation.

    :return: the grid and the lines to print
    """
    from sb3_hpg.zoo.helpers import has_flag, peek_flag

    lengths = {spec: run_length(spec, train_args) for spec in grid}
    if has_flag(train_args, "--eval-freq"):
        freq = int(peek_flag(train_args, "--eval-freq"))
        short = sorted({n for n in lengths.values() if n is not None and (freq <= 0 or freq > n)})
        notes = []
        if short:
            what = "no evaluation" if freq <= 0 else f"an evaluation every {freq} steps, after their last step"
            notes.append(
                f"warning: --eval-freq {freq} gives the runs of {', '.join(map(str, short))} steps {what}: "
                "sb3-hpg report will have nothing to read of them"
            )
        return list(grid), notes
    episodes = peek_flag(train_args, "--eval-episodes") or ZOO_EVAL_EPISODES
    chosen: list[RunSpec] = []
    said: dict[tuple[int, int], None] = {}
    unknown: list[str] = []
    for spec in grid:
        n = lengths[spec]
        if n is None:
            unknown.append(spec.name)
            chosen.append(spec)
            continue
        freq = default_eval_freq(n)
        said[(n, freq)] = None
        chosen.append(spec if freq == ZOO_EVAL_FREQ else replace(spec, extra_args=("--eval-freq", str(freq))))
    notes = [
        f"no --eval-freq given: the runs of {n} steps evaluate every {freq} steps ({n // freq} evaluations of "
        f"{episodes} episode{'s' * (str(episodes) != '1')}"
        + (
            f"; rl-zoo3's default, every {ZOO_EVAL_FREQ} steps, would give {n // ZOO_EVAL_FREQ or 'none'})"
            if freq != ZOO_EVAL_FREQ
            else ", rl-zoo3's default)"
        )
        + "; pass --eval-freq N to choose"
        for n, freq in said
    ]
    if unknown:
        notes.append(
            f"no --eval-freq given and the length of {len(unknown)} run(s) is not known ({unknown[0]} ...): they "
            f"evaluate every {ZOO_EVAL_FREQ} steps (rl-zoo3's default); pass --eval-freq N to choose"
        )
    return chosen, notes


def keep_started_evaluation(
    grid: Sequence[RunSpec], folder: Path, train_args: Sequence[str]
) -> tuple[list[RunSpec], list[str]]:
    """
    A run folder started with another evaluation frequency of the suite's choosing (an earlier ``-n``, or a suite
    version that chose none) goes on as it was started: its run keeps the recorded ``--eval-freq`` (or none), so
    that its identity matches and it resumes. Frequencies the user gives are never replaced.

    :return: the grid and the notes to print
    """
    from sb3_hpg.zoo.helpers import peek_flag

    def identity(s: RunSpec) -> dict[str, Any]:
        entry = yaml_entry(s.algo, s.env_id, train_args)
        return run_identity(s.algo, s.folder_name, s.env_id, s.seed, s.train_args(train_args), entry)

    kept: list[RunSpec] = []
    notes: list[str] = []
    for spec in grid:
        run_dir = spec.run_dir(folder)
        if spec.extra_args and folder_state(run_dir, spec.env_id) == "suite":
            recorded = read_identity(run_dir) or {}
            if identity_difference(recorded, identity(spec)) is not None:
                started = peek_flag(recorded.get("train_args") or [], "--eval-freq")
                candidate = replace(spec, extra_args=("--eval-freq", str(started)) if started else ())
                if identity_difference(recorded, identity(candidate)) is None:
                    how = f"every {started} steps" if started else f"rl-zoo3's default (every {ZOO_EVAL_FREQ} steps)"
                    notes.append(f"{spec.name}: started with evaluations {how}: goes on so")
                    spec = candidate
        kept.append(spec)
    return kept, notes


def parse_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Run algos x envs x seeds rl-zoo3 trainings as Ray tasks (flags not listed go to sb3-hpg train)",
        allow_abbrev=False,
    )
    parser.add_argument(
        "--algos", nargs="+", required=True, help="rl-zoo3 algorithm names (hpg_td3, drqv2, ...); LABEL=ALGO: a variant"
    )
    parser.add_argument(
        "--algo-params",
        nargs="+",
        action="append",
        default=[],
        metavar="LABEL KEY:VALUE",
        help="extra -params for one label's runs only (repeatable)",
    )
    envs = parser.add_mutually_exclusive_group(required=True)
    envs.add_argument("--envs", nargs="+", help="env ids")
    envs.add_argument("--task-set", help=f"a named set of env ids: {', '.join(TASK_SETS)}")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (run folder <env>_<seed + 1>)")
    parser.add_argument("-f", "--folder", default="logs", help="results folder (shared path on a cluster)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=None, help="steps per run (default: the yaml's)")
    parser.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N steps (model + replay buffer)")
    parser.add_argument("--address", default=None, help="Ray cluster address HOST:PORT or 'auto' (default: local)")
    parser.add_argument("--num-cpus", type=int, default=None, help="local Ray: CPUs it may use (default: all)")
    parser.add_argument("--num-gpus", type=int, default=None, help="local Ray: GPUs it may use (default: all)")
    parser.add_argument("--cpus-per-run", type=float, default=1.0, help="Ray CPUs reserved per run (default 1)")
    parser.add_argument("--gpus-per-run", type=float, default=0.0, help="Ray GPUs per run, a fraction allowed")
    parser.add_argument("--max-retries", type=int, default=2, help="restarts of a failed run before giving up")
    parser.add_argument("--no-progress", action="store_true", help="no bars: one line per state change")
    args, train_args = parser.parse_known_args(list(argv))
    for flag in RESERVED_TRAIN_FLAGS:
        if any(a == flag or a.startswith(flag + "=") for a in train_args):
            raise SuiteError(f"{flag} is set by the suite for each run (use --algos / --envs / --seeds / -f)")
    if args.n_timesteps is not None and args.n_timesteps <= 0:
        raise SuiteError(
            f"-n {args.n_timesteps}: the steps per run must be > 0 (leave -n out for the yaml's n_timesteps)"
        )
    if args.n_timesteps is None:
        args.n_timesteps = -1
    else:
        train_args = ["-n", str(args.n_timesteps), *train_args]
    if args.max_retries < 0 or args.cpus_per_run <= 0 or args.gpus_per_run < 0:
        raise SuiteError("--max-retries and --gpus-per-run must be >= 0, --cpus-per-run > 0")
    return args, train_args


class _Display:
    """The overall tqdm bar and one bar per running run (or plain lines with ``--no-progress``)."""

    def __init__(self, total: int, quiet: bool) -> None:
        from tqdm import tqdm

        self.tqdm = tqdm
        self.quiet = quiet
        self.total = total
        self.bar: Any = None  # made at the first refresh, starting from the runs already done (rates and ETA)
        self.lines: dict[str, Any] = {}

    def message(self, text: str) -> None:
        if self.quiet:
            print(f"{PROG}: {text}", flush=True)
        else:
            self.tqdm.write(f"{PROG}: {text}")

    def refresh(self, runs: dict[str, RunState], n_timesteps: int) -> None:
        counts = {
            s: sum(r.state == s for r in runs.values()) for s in ("done", "skipped", "failed", "running", "queued")
        }
        frames_per_s = sum(r.frames_per_s for r in runs.values() if r.state == "running")
        if self.quiet:
            return
        if self.bar is None:
            self.bar = self.tqdm(
                total=self.total,
                initial=counts["skipped"],
                desc="suite",
                unit="run",
                position=0,
                dynamic_ncols=True,
            )
        self.bar.n = counts["done"] + counts["skipped"] + counts["failed"]
        self.bar.set_postfix_str(
            f"done {counts['done'] + counts['skipped']} failed {counts['failed']} running {counts['running']} "
            f"queued {counts['queued']} {frames_per_s:.0f} frames/s",
            refresh=False,
        )
        self.bar.refresh()
        for name, run in runs.items():
            if name in self.lines and self.lines[name].initial != run.start_steps:  # a resumed run has reported
                self.lines.pop(name).close()
            if run.state == "running" and name not in self.lines:
                self.lines[name] = self.tqdm(
                    total=n_timesteps if n_timesteps > 0 else None,
                    initial=run.start_steps,  # steps/s and ETA count this attempt's steps only
                    desc=name,
                    unit="step",
                    position=min(set(range(1, len(self.lines) + 2)) - {abs(line.pos) for line in self.lines.values()}),
                    leave=False,
                    dynamic_ncols=True,
                )
            if name in self.lines:
                line = self.lines[name]
                if run.state != "running":
                    line.close()
                    del self.lines[name]
                    continue
                line.n = run.steps
                line.set_postfix_str(f"attempt {run.attempts} {run.frames_per_s:.0f} frames/s", refresh=False)
                line.refresh()

    def close(self) -> None:
        for line in self.lines.values():
            line.close()
        if self.bar is not None:
            self.bar.close()


def _check_folder(folder: Path) -> None:
    """``-f`` must be a folder that exists or can be made."""
    if folder.exists() and not folder.is_dir():
        raise SuiteError(f"-f {folder}: not a folder (a file of that name exists)")
    try:
        (folder / STATE_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise SuiteError(f"-f {folder}: cannot create the results folder ({error.strerror or error})") from error


def acquire_driver_lock(folder: Path) -> FolderLock:
    """
    Take the one-driver lock of a results folder (``-f/.sb3_hpg_suite/driver.lock``).

    :raises SuiteError: another driver holds it (named in the message)
    """
    lock = FolderLock(folder / DRIVER_LOCK_FILE, what=f"{PROG} driver")
    try:
        return lock.acquire()
    except LockedError as error:
        raise SuiteError(
            f"-f {folder} is in use by another {PROG} ({describe_holder(error.holder)}): one driver per results "
            "folder; wait for it to finish, or use another -f"
        ) from None


def _describe_foreign(run_dir: Path, env_id: str) -> str:
    import yaml

    args_file = run_dir / env_id / "args.yml"
    try:
        args = dict(yaml.load(args_file.read_text(), Loader=yaml.UnsafeLoader))
        return f"a run of another command (args.yml: algo {args.get('algo')}, seed {args.get('seed')})"
    except (OSError, ValueError, TypeError, yaml.YAMLError):
        return "files the suite did not write"


def check_run_folders(
    grid: Sequence[RunSpec], folder: Path, train_args: Sequence[str]
) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """
    The identity of each run of the grid (:func:`sb3_hpg.suite.state.run_identity`), checked against its folder.

    :return: the identities by run name, and the notes to show (folders of an earlier suite version, adopted)
    :raises SuiteError: folders that hold another run: a run of ``sb3-hpg train`` (seed S of the suite is rl-zoo3's
        run ``<env>_{S+1}``), or a suite run started with other settings (resuming it would mix two configurations)
    """
    identities: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    problems: list[str] = []
    for spec in grid:
        run_dir = spec.run_dir(folder)
        identity = run_identity(
            spec.algo,
            spec.folder_name,
            spec.env_id,
            spec.seed,
            spec.train_args(train_args),
            yaml_entry(spec.algo, spec.env_id, train_args),
        )
        identities[spec.name] = identity
        state = folder_state(run_dir, spec.env_id)
        if state == "foreign":
            problems.append(f"{run_dir} holds {_describe_foreign(run_dir, spec.env_id)}")
        elif state == "suite":
            recorded = read_identity(run_dir)
            difference = identity_difference(recorded or {}, identity) if recorded is not None else "unreadable"
            if difference is not None:
                problems.append(f"{run_dir} was started with other settings: {difference}")
        elif state == "suite-legacy":
            notes.append(f"{spec.name}: {run_dir} has no {IDENTITY_FILE} (an earlier suite version): taken as this run")
    if problems:
        shown = "; ".join(problems[:3]) + (f"; and {len(problems) - 3} more" if len(problems) > 3 else "")
        raise SuiteError(
            f"-f {folder}: {len(problems)} run folder(s) of this grid hold other runs, which the suite does not "
            f"overwrite: {shown}. Use another -f, a variant label (--algos LABEL=ALGO), or move those folders"
        )
    return identities, notes


def _write_identity(run_dir: Path, identity: dict[str, Any]) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    if read_identity(run_dir) != identity:
        atomic_write_text(run_dir / IDENTITY_FILE, json.dumps(identity, indent=1))


#: Ray's authentication settings: a token in the environment, or the path of a token file (default ~/.ray/auth_token)
RAY_TOKEN_ENV = ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")
_private_ray_token: str | None = None


def use_private_ray_token() -> None:
    """
    Give the local Ray instance the suite starts a token of this process (``RAY_AUTH_TOKEN`` in its environment,
    which Ray's processes inherit) unless the user set Ray's authentication: Ray would otherwise write a new token
    to ``~/.ray/auth_token`` and leave it there. The token is the same for every instance this process starts (Ray
    keeps the first one a process uses).
    """
    global _private_ray_token
    if any(os.environ.get(name) for name in RAY_TOKEN_ENV) or os.environ.get("RAY_AUTH_MODE", "") == "disabled":
        return
    if _private_ray_token is None:
        import secrets

        _private_ray_token = secrets.token_hex(32)
    os.environ["RAY_AUTH_TOKEN"] = _private_ray_token


#: Starts of a local Ray instance before the suite gives up: Ray waits a fixed 30 s for its raylet to register,
#: which an overloaded machine can exceed once
RAY_START_ATTEMPTS = 3


def init_local_ray(num_cpus: int | None, num_gpus: int | None, attempts: int = RAY_START_ATTEMPTS) -> None:
    """
    ``ray.init(address="local", ...)``, started again (up to ``attempts`` times) when the node times out during
    startup.

    :raises SuiteError: it did not start
    """
    import ray

    for attempt in range(1, attempts + 1):
        try:
            ray.init(
                address="local",
                num_cpus=num_cpus,
                num_gpus=num_gpus,
                include_dashboard=False,
                log_to_driver=False,
            )
            return
        except Exception as error:  # Ray raises a bare Exception when its node does not start
            with contextlib.suppress(Exception):
                ray.shutdown()
            first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            if attempt == attempts:
                raise SuiteError(
                    f"the local Ray instance did not start in {attempts} tries ({first}); on an overloaded machine "
                    "start the command again, or lower --num-cpus"
                ) from error
            print(f"{PROG}: the local Ray instance did not start ({first}); starting it again", flush=True)


def run_suite(argv: Sequence[str]) -> int:
    """
    Entry point of ``sb3-hpg suite``; returns 0 when every run is done, 1 when some failed, 130 when interrupted.

    Everything that can be checked is checked before the results folder is touched: the flags, the grid, the
    hyper-parameters, ``--address``; then the driver takes the folder's lock (one driver per folder), checks every
    run folder's identity and only then writes the folder's token and starts Ray.
    """
    try:
        args, train_args = parse_args(argv)
    except SystemExit as exit_:  # -h, or an argparse error (already printed)
        return int(exit_.code or 0)
    try:
        envs = list(task_set(args.task_set)) if args.task_set else list(args.envs)
    except ValueError as error:
        raise SuiteError(f"--task-set: {error}") from error
    labels = [label for label, _ in parse_algos(args.algos)]
    grid = build_grid(args.algos, envs, args.seeds, parse_algo_params(args.algo_params, labels))
    _check_configs(grid, train_args)
    grid, evaluation_notes = with_default_evaluation(grid, train_args)

    try:
        import ray
    except ImportError as error:
        raise SuiteError(f"Ray is not installed ({error}): pip install 'sb3_hpg[suite]' (or -e '.[suite]')") from error
    if args.address is not None:
        _check_address(args.address)

    folder = Path(args.folder).resolve()
    _check_folder(folder)
    lock = acquire_driver_lock(folder)
    try:
        grid, kept_notes = keep_started_evaluation(grid, folder, train_args)
        identities, notes = check_run_folders(grid, folder, train_args)
        for note in [*evaluation_notes, *kept_notes, *notes]:
            print(f"{PROG}: {note}", flush=True)
        token = uuid.uuid4().hex
        atomic_write_text(folder / TOKEN_FILE, token)
        started = False
        if args.address is not None:
            try:
                ray.init(address=args.address, log_to_driver=False)
            except (ConnectionError, RuntimeError) as error:
                raise SuiteError(f"--address {args.address}: cannot join the Ray cluster ({error})") from error
        else:
            # address="local": a new Ray instance of this process, never a cluster that `ray start` left on the
            # machine (ray.init() alone would join the one named in /tmp/ray/ray_current_cluster, even a dead one).
            # Its workers at the driver's priority, not Ray's nice 15
            os.environ.setdefault(WORKER_NICENESS_ENV, "0")
            use_private_ray_token()
            init_local_ray(args.num_cpus, args.num_gpus)
            started = True
        reaper = start_reaper() if started else None
        try:
            return _drive(grid, folder, token, args, train_args, identities)
        finally:
            if started or ray.is_initialized():
                ray.shutdown()
            if reaper is not None and reaper.stdin is not None:
                reaper.stdin.close()  # the reaper cleans up what shutdown left, then exits
    finally:
        lock.release()


#: The program of the reaper process (see :func:`start_reaper`)
_REAPER = r"""
import os, signal, sys, threading, time


def table():
    # pid -> (parent pid, start time): the start time tells a process from a later one with its pid
    found = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as file:
                    fields = file.read().rsplit(")", 1)[1].split()
                found[int(name)] = (int(fields[1]), fields[19])
            except (OSError, ValueError, IndexError):
                continue
    return found


def descendants(roots, processes):
    children = {}
    for pid, (ppid, _) in processes.items():
        children.setdefault(ppid, []).append(pid)
    found, stack = set(roots), list(roots)
    while stack:
        for child in children.get(stack.pop(), []):
            if child not in found:
                found.add(child)
                stack.append(child)
    return found


roots = {int(pid) for pid in sys.argv[1:]}
closed = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), closed.set()), daemon=True).start()
known = {}  # every process of the Ray instance seen so far: children are re-parented when their parent dies
while True:
    processes = table()
    tracked = {pid for pid in roots | set(known) if pid in processes and known.get(pid, processes[pid][1]) == processes[pid][1]}
    for pid in descendants(tracked, processes):
        if known.get(pid, processes[pid][1]) == processes[pid][1]:
            known[pid] = processes[pid][1]
    if closed.wait(0.5):
        break
time.sleep(float(os.environ.get("SB3_HPG_REAPER_GRACE", "2")))
for sig in (signal.SIGTERM, signal.SIGKILL):
    processes = table()
    alive = [pid for pid, start in known.items() if pid in processes and processes[pid][1] == start]
    for pid in alive:
        try:
            os.kill(pid, sig)
        except OSError:
            pass
    if not alive:
        break
    time.sleep(1)
"""


def start_reaper() -> subprocess.Popen | None:
    """
    A small process that outlives the driver of a local Ray instance: when the driver exits or dies (its pipe
    closes), it kills the Ray processes the driver started (GCS, raylet, agents, monitors) and their children
    (workers), which otherwise linger for a minute or two after a SIGKILL of the driver. ``None`` if Ray's process
    table is not available (the driver then relies on Ray's own clean-up).
    """
    import ray

    try:
        node = ray._private.worker._global_node
        pids = [str(info.process.pid) for infos in node.all_processes.values() for info in infos]
    except (AttributeError, TypeError):
        return None
    if not pids:
        return None
    return subprocess.Popen(
        [sys.executable, "-c", _REAPER, *pids],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # not in the driver's process group: a Ctrl-C of the driver leaves it be
    )


class _Stop(Exception):
    """A second Ctrl-C / SIGTERM of the driver while the first is being handled."""


class _StopRequest:
    """
    The driver's SIGINT / SIGTERM handler: the first signal only sets a flag, which the driver's loop reads between
    Ray calls (every 0.5 s at most), so that no exception is raised inside Ray's own code (a KeyboardInterrupt there
    could leave the driver hung in a later Ray call, seen under load); a second signal raises :class:`_Stop`.
    """

    def __init__(self) -> None:
        self.signal: str | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        if self.signal is not None:
            raise _Stop
        self.signal = signal.Signals(signum).name

    def __bool__(self) -> bool:
        return self.signal is not None


def _drive(
    grid: list[RunSpec],
    folder: Path,
    token: str,
    args: argparse.Namespace,
    train_args: list[str],
    identities: dict[str, dict[str, Any]] | None = None,
) -> int:
    import ray

    board = ray.remote(num_cpus=0)(ProgressBoard).remote()
    task = ray.remote(run_attempt).options(
        num_cpus=args.cpus_per_run, num_gpus=args.gpus_per_run, max_retries=0, retry_exceptions=False
    )
    threads = max(int(args.cpus_per_run), 1)
    niceness = os.getpriority(os.PRIO_PROCESS, 0)
    runs = {spec.name: RunState(spec) for spec in grid}
    display = _Display(len(grid), args.no_progress)
    pending: dict[Any, RunState] = {}

    def submit(run: RunState) -> None:
        run.attempts += 1
        run.state = "queued"  # "running" once its task reports that it started
        ref = task.remote(
            run.spec, str(folder), token, run.attempts, args.save_freq, train_args, board, threads, niceness
        )
        pending[ref] = run

    stop = _StopRequest()
    previous = {signum: signal.signal(signum, stop) for signum in (signal.SIGINT, signal.SIGTERM)}
    interrupted = False
    try:
        for run in runs.values():
            run_dir = run.spec.run_dir(folder)
            marker = read_done(run_dir)
            if marker is not None:
                run.state, run.steps = "skipped", int(marker.get("num_timesteps", 0))
                path = run_dir / DONE_FILE
                other = f" with {run.steps} steps, not -n {args.n_timesteps}: delete it to train again" * (
                    args.n_timesteps > 0 and run.steps != args.n_timesteps
                )
                display.message(f"{run.spec.name}: already done ({path}{other}), skipped")
                for stale in checkpoint_dirs(run_dir):  # a run killed after its marker, before the cleanup
                    shutil.rmtree(stale, ignore_errors=True)
                if identities is not None and read_identity(run_dir) is None:  # an earlier version's run
                    _write_identity(run_dir, identities[run.spec.name])
            else:
                if identities is not None:
                    _write_identity(run_dir, identities[run.spec.name])
                submit(run)
        while pending and not stop:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                run = pending.pop(ref)
                _finish(run, ref, folder, display)
                if run.state == "retrying":
                    if run.attempts <= args.max_retries:
                        display.message(f"{run.spec.name}: attempt {run.attempts} failed ({run.error}); retrying")
                        submit(run)
                    else:
                        run.state = "failed"
                        display.message(
                            f"{run.spec.name}: FAILED after {run.attempts} attempts ({run.error}); log {run.log}"
                        )
            try:
                snapshot = ray.get(board.snapshot.remote(), timeout=30)
            except ray.exceptions.GetTimeoutError:  # an overloaded node: the display waits for the next one
                snapshot = {}
            for name, fields in snapshot.items():
                run = runs[name]
                if run.state in ("queued", "running") and fields.get("attempt") == run.attempts:
                    run.steps, run.fps = int(fields.get("steps", 0)), float(fields.get("fps", 0.0))
                    run.start_steps = int(fields.get("start_steps", 0))
                    run.frames_per_s = float(fields.get("frames_per_s", run.fps))
                    run.log = fields.get("log", run.log)
                    run.state = "running"
            display.refresh(runs, args.n_timesteps)
        if stop:
            raise _Stop
    except (KeyboardInterrupt, _Stop):
        interrupted = True
        for run in runs.values():
            if run.state in ("pending", "queued", "running", "retrying"):
                run.state, run.error = "interrupted", "the suite was stopped (Ctrl-C / SIGTERM)"
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        display.close()
        _write_status(folder, runs)
    failed = [r for r in runs.values() if r.state == "failed"]
    done = sum(r.state in ("done", "skipped") for r in runs.values())
    if interrupted:
        stopped = sum(r.state == "interrupted" for r in runs.values())
        print(
            f"{PROG}: interrupted: {done} of {len(runs)} runs done, {len(failed)} failed, {stopped} stopped (results in "
            f"{folder}; the same command resumes them from their last checkpoints)",
            flush=True,
        )
        return 130
    print(f"{PROG}: {done} of {len(runs)} runs done, {len(failed)} failed (results in {folder})")
    for run in failed:
        print(f"{PROG}: failed: {run.spec.name}: {run.error}; log: {run.log}")
    return 1 if failed else 0


def _finish(run: RunState, ref: Any, folder: Path, display: _Display) -> None:
    """
    Set a run's state from its finished Ray task: done (exit 0 and a completion marker), failed (an error that
    another attempt would repeat: bad input, an exception before training started, the folder held by another
    process) or retrying (a crash, a killed process or worker, an exception during training).
    """
    import ray

    try:
        result = ray.get(ref)
    except ray.exceptions.RayError as error:  # the worker died, or the task raised (e.g. the folder check)
        run.state, run.error = "retrying", f"{type(error).__name__}: {str(error).splitlines()[0][:300]}"
        if isinstance(error, ray.exceptions.RayTaskError) and isinstance(error.cause, SuiteError):
            run.state, run.error = "failed", str(error.cause)  # a folder that is not shared will not become shared
            display.message(f"{run.spec.name}: FAILED: {run.error}")
        return
    run.log = result["log"]
    if result["returncode"] == 0 and read_done(run.spec.run_dir(folder)) is not None:
        run.state = "done"
        display.message(f"{run.spec.name}: done on {result['host']} (attempt {run.attempts})")
    elif result.get("deterministic"):
        reason = result.get("error") or f"exit status {result['returncode']}"
        run.state, run.error = "failed", f"exit status {result['returncode']}: {reason}"
        display.message(f"{run.spec.name}: FAILED, not retried (another attempt would fail the same way): {reason}")
    else:
        reason = f": {result['error']}" if result.get("error") else ""
        run.state, run.error = "retrying", f"exit status {result['returncode']}{reason}"


def _write_status(folder: Path, runs: dict[str, RunState]) -> None:
    status = {
        name: {"state": r.state, "attempts": r.attempts, "error": r.error, "log": r.log, "steps": r.steps}
        for name, r in runs.items()
    }
    atomic_write_text(folder / STATUS_FILE, json.dumps(status, indent=1))
