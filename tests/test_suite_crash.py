"""
The promises of a suite run folder after a crash (``docs/experiments.rst``, "Fault tolerance"), tested by
killing a run's training process at the worst moments: during a checkpoint write (between the model and the
replay buffer, between the two renames) and after the final model, before the completion marker. The training
is ``python -m sb3_hpg.suite.run`` (what each Ray task of the suite runs), without Ray; the kills are SIGKILLs
that the process sends itself at named points (``SB3_HPG_SUITE_TEST_CRASH``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from suite_helpers import ENV_ID, tiny_train_flags

from sb3_hpg.suite.run import CHECKPOINT_DIR, CONFIG_STATUS, CRASH_ENV, DONE_FILE, PROGRESS_PREFIX
from sb3_hpg.suite.state import RUN_LOCK_FILE, FolderLock

REPO = Path(__file__).resolve().parents[1]
N, SAVE_FREQ, EVAL_FREQ = 200, 50, 50


def run_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), str(REPO / "envs"), env.get("PYTHONPATH", "")) if p)
    env.update(OMP_NUM_THREADS="1", MUJOCO_GL=env.get("MUJOCO_GL", "egl"), **extra)
    return env


def train(run_dir: Path, *extra: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    args = ["--algo", "td3", "--env", ENV_ID, "--seed", "0", "-f", str(run_dir.parent.parent), "-n", str(N)]
    command = [sys.executable, "-u", "-m", "sb3_hpg.suite.run", str(run_dir), str(SAVE_FREQ), "--", *args]
    command += [*tiny_train_flags(EVAL_FREQ), *extra]
    return subprocess.run(command, capture_output=True, text=True, env=env or run_env(), timeout=600)


def read_monitor(path: Path) -> pd.DataFrame:
    from stable_baselines3.common.monitor import load_results

    return load_results(str(path.parent))


def test_killed_at_the_worst_moments_resumes_to_a_clean_run(tmp_path):
    run_dir = tmp_path / "td3" / f"{ENV_ID}_1"
    flags = tmp_path / "flags"
    flags.mkdir()
    points = ["checkpoint-after-model@2", "checkpoint-between-renames", "final-after-model"]
    outputs = []
    for attempt, point in enumerate(points):  # each attempt dies at the next point
        result = train(run_dir, env=run_env(**{CRASH_ENV: f"{point}:{flags / point.split('@')[0]}"}))
        outputs.append(result.stdout)
        assert result.returncode == -signal.SIGKILL, result.stdout[-2000:] + result.stderr[-3000:]
        assert not (run_dir / DONE_FILE).exists()
        assert (flags / points[attempt].split("@")[0]).is_file()
    # killed between model and buffer of the checkpoint at 100: the one at 50 was complete and stays in place
    assert "Resuming from" in outputs[1] and "(50 steps done)" in outputs[1]
    # killed between the renames of the checkpoint at 100 (the old one renamed away): the new one is found
    assert "(100 steps done)" in outputs[2]
    result = train(run_dir)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    # killed after the final model, before the marker: resumed from the last checkpoint (at the last step)
    assert "(200 steps done)" in result.stdout
    assert json.loads((run_dir / DONE_FILE).read_text())["num_timesteps"] == N
    assert not (run_dir / CHECKPOINT_DIR).exists() and not list(run_dir.glob("*.tmp*")) + list(run_dir.glob("*.old"))
    assert not list(run_dir.glob("*partial*"))
    # evaluations: every step once, in order
    with np.load(run_dir / "evaluations.npz") as data:
        np.testing.assert_array_equal(data["timesteps"], np.arange(EVAL_FREQ, N + 1, EVAL_FREQ))
    # monitor: the episodes after a checkpoint that a resume trains again are counted once, and the time column
    # goes on (SB3's load_results orders the episodes by it)
    monitor = pd.read_csv(run_dir / "0.monitor.csv", skiprows=1)
    assert monitor["l"].sum() <= N, monitor
    assert monitor["t"].is_monotonic_increasing, monitor
    assert (read_monitor(run_dir / "0.monitor.csv")["l"].to_numpy() == monitor["l"].to_numpy()).all()
    header = (run_dir / "0.monitor.csv").read_text().splitlines()
    assert sum(line.startswith("#") for line in header) == 1 and all(line.strip() for line in header)


def test_a_second_writer_of_a_run_folder_waits_then_gives_up(tmp_path):
    run_dir = tmp_path / "td3" / f"{ENV_ID}_1"
    lock = FolderLock(run_dir / RUN_LOCK_FILE, what="the test").acquire()
    try:
        result = train(run_dir, env=run_env(SB3_HPG_SUITE_LOCK_WAIT="1"))
    finally:
        lock.release()
    assert result.returncode == CONFIG_STATUS, result.stdout[-2000:] + result.stderr[-2000:]
    assert f"is being written by pid {os.getpid()}" in result.stdout and "(the test)" in result.stdout
    assert "still being written by another process" in result.stderr
    assert not (run_dir / "evaluations.npz").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["-params", "learning_rate:'fast'"], "learning_rate='fast' in -params: expected a number"),
        (["--env-kwargs", "max_episode_steps:'x'"], "Error"),
    ],
)
def test_errors_before_training_are_reported_as_deterministic(tmp_path, extra, message):
    """An error that the next attempt would repeat: exit status 2 and a progress line that says so."""
    run_dir = tmp_path / "td3" / f"{ENV_ID}_1"
    result = train(run_dir, *extra)
    assert result.returncode == CONFIG_STATUS, result.stdout[-2000:] + result.stderr[-2000:]
    errors = [
        json.loads(line[len(PROGRESS_PREFIX) :])
        for line in result.stdout.splitlines()
        if line.startswith(PROGRESS_PREFIX) and '"error"' in line
    ]
    assert len(errors) == 1 and errors[0]["deterministic"] is True and message in errors[0]["error"], errors
