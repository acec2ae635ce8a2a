"""
``sb3-hpg suite`` evaluates every run by default, at a frequency fit for its length, and says so; a run folder
started with another frequency of its choosing goes on as it was started; ``sb3-hpg train`` warns when ``-n``
ends before the first evaluation (``tests/test_suite.py``: a grid without ``--eval-freq`` for real).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from suite_helpers import ENV_ID

pytest.importorskip("ray")

from sb3_hpg.suite.runner import (
    RunSpec,
    build_grid,
    default_eval_freq,
    keep_started_evaluation,
    with_default_evaluation,
    yaml_entry,
)
from sb3_hpg.suite.state import IDENTITY_FILE, run_identity
from sb3_hpg.zoo.cli import evaluation_note


def test_default_frequency_gives_ten_evaluations_and_never_fewer_than_rl_zoo3() -> None:
    assert [default_eval_freq(n) for n in (5, 300, 20_000, 100_000, 500_000)] == [1, 30, 2000, 10_000, 25_000]


def test_runs_without_eval_freq_get_one_and_the_suite_says_so() -> None:
    grid = build_grid(["hpg_sac", "hpg_sac_ablation=hpg_sac", "sac"], [ENV_ID], [0, 1])
    chosen, notes = with_default_evaluation(grid, ["-n", "20000"])
    assert all(spec.extra_args == ("--eval-freq", "2000") for spec in chosen)
    assert chosen[0].train_args(["-n", "20000"])[:4] == ["--eval-freq", "2000", "-n", "20000"]
    assert notes == [
        "no --eval-freq given: the runs of 20000 steps evaluate every 2000 steps (10 evaluations of 5 episodes; "
        "rl-zoo3's default, every 25000 steps, would give none); pass --eval-freq N to choose"
    ]
    # no -n: the yaml's n_timesteps (3D Mountain Car: 100000); -params n_timesteps too
    chosen, notes = with_default_evaluation(grid, [])
    assert {spec.extra_args for spec in chosen} == {("--eval-freq", "10000")} and "would give 4" in notes[0]
    chosen, _ = with_default_evaluation(grid, ["-params", "n_timesteps:3000"])
    assert {spec.extra_args for spec in chosen} == {("--eval-freq", "300")}
    # the paper's 500k steps: rl-zoo3's default already gives 20 evaluations, no flag added
    pixels = build_grid(["hpg_td3"], ["DMC-cartpole-swingup-pixels-v0"], [0])
    chosen, notes = with_default_evaluation(pixels, [])
    assert (
        chosen[0].extra_args == () and "every 25000 steps (20 evaluations of 5 episodes, rl-zoo3's default)" in notes[0]
    )
    # a run whose length cannot be read (a -conf that is not a yaml file): rl-zoo3's default, said
    chosen, notes = with_default_evaluation(grid, ["-conf", "hyperparams.py"])
    assert chosen == grid and "the length of 6 run(s) is not known" in notes[0]


def test_a_given_eval_freq_is_kept_and_warned_when_past_the_run() -> None:
    grid = build_grid(["td3"], [ENV_ID], [0])
    chosen, notes = with_default_evaluation(grid, ["-n", "2000", "--eval-freq", "500"])
    assert chosen == grid and notes == []
    _, notes = with_default_evaluation(grid, ["-n", "20000", "--eval-freq", "25000"])
    assert notes[0].startswith("warning: --eval-freq 25000 gives the runs of 20000 steps an evaluation every")
    _, notes = with_default_evaluation(grid, ["-n", "20000", "--eval-freq", "-1"])
    assert "no evaluation" in notes[0]


def _record(folder: Path, spec: RunSpec, train_args: list[str]) -> None:
    run_dir = spec.run_dir(folder)
    run_dir.mkdir(parents=True)
    entry = yaml_entry(spec.algo, spec.env_id, train_args)
    identity = run_identity(spec.algo, spec.folder_name, spec.env_id, spec.seed, spec.train_args(train_args), entry)
    (run_dir / IDENTITY_FILE).write_text(json.dumps(identity))


def test_a_run_started_with_another_suite_frequency_goes_on_as_started(tmp_path: Path) -> None:
    grid = build_grid(["td3"], [ENV_ID], [0, 1, 2])
    _record(tmp_path, grid[0], ["-n", "20000"])  # an earlier suite: no --eval-freq
    _record(tmp_path, grid[1], ["--eval-freq", "1000", "-n", "10000"])  # this suite at -n 10000
    chosen, _ = with_default_evaluation(grid, ["-n", "20000"])
    kept, notes = keep_started_evaluation(chosen, tmp_path, ["-n", "20000"])
    assert [spec.extra_args for spec in kept] == [(), ("--eval-freq", "1000"), ("--eval-freq", "2000")]
    assert notes == [
        "td3/MountainCar3D-v0/seed0: started with evaluations rl-zoo3's default (every 25000 steps): goes on so",
        "td3/MountainCar3D-v0/seed1: started with evaluations every 1000 steps: goes on so",
    ]


def test_train_warns_when_n_ends_before_the_first_evaluation() -> None:
    assert "warning: -n 20000 ends before the first evaluation (rl-zoo3's default --eval-freq 25000)" in (
        evaluation_note(["--algo", "hpg_sac", "-n", "20000"]) or ""
    )
    assert "pass --eval-freq 2000" in (evaluation_note(["-n", "20000", "--eval-freq", "30000"]) or "")
    for fine in (["-n", "20000", "--eval-freq", "2000"], ["--algo", "td3"], ["-n", "30000"]):
        assert evaluation_note(fine) is None
