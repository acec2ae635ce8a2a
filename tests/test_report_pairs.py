"""
``sb3-hpg report`` compares arms by what they are: each DHPG arm against its exact ablation (the same algorithm and
hyper-parameters, ``abstract_side=False``, as the runs' ``args.yml`` / ``config.yml`` record them) first, then the
baselines, or the pairs named with ``--pairs``; every interval with its number of runs, a warning below 5 runs, the
successes of envs that report them, and a reason that fits when a folder has no evaluations.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rliable")

from sb3_hpg.cli import main
from sb3_hpg.suite.report import Arm, choose_pairs, load_runs, read_arm

TASK = "MountainCar3D-v0"
STEPS = np.array([1000, 2000])
CONFIG = {"learning_rate": 0.0001, "learning_starts": 2000, "n_timesteps": 100000, "policy": "MlpPolicy"}


def write_run(
    folder: Path,
    label: str,
    seed: int,
    algo: str | None = None,
    config: dict | None = None,
    level: float = 50.0,
    successes: np.ndarray | None = None,
) -> Path:
    """One run as rl-zoo3 writes it: evaluations.npz and, with ``algo``, its args.yml and config.yml."""
    run = folder / label / f"{TASK}_{seed + 1}"
    run.mkdir(parents=True)
    results = level + np.arange(len(STEPS) * 2, dtype=float).reshape(len(STEPS), 2) + seed
    extra = {} if successes is None else {"successes": successes}
    np.savez(run / "evaluations.npz", timesteps=STEPS, results=results, ep_lengths=np.ones_like(results), **extra)
    if algo is not None:
        records = run / TASK
        records.mkdir()
        args = OrderedDict([("algo", algo), ("env", TASK), ("eval_freq", 1000), ("n_timesteps", 2000), ("seed", seed)])
        (records / "args.yml").write_text(yaml.dump(args))
        (records / "config.yml").write_text(yaml.dump(OrderedDict(sorted((config or CONFIG).items()))))
    return run


def readme_grid(folder: Path, seeds: int = 2, ablation_config: dict | None = None) -> None:
    """The README's naming: hpg_td3, hpg_td3_ablation=hpg_td3 with abstract_side:False, td3."""
    for seed in range(seeds):
        write_run(folder, "hpg_td3", seed, "hpg_td3", level=60)
        write_run(folder, "hpg_td3_ablation", seed, "hpg_td3", ablation_config or {**CONFIG, "abstract_side": False})
        write_run(folder, "td3", seed, "td3", level=40)


def report(folder: Path, *extra: str) -> tuple[str, dict]:
    out = folder / "report_out"
    assert main(["report", "-f", str(folder), "--out", str(out), "--reps", "50", *extra]) == 0
    return (out / "report.md").read_text(), json.loads((out / "metrics.json").read_text())


def test_the_readme_naming_pairs_dhpg_with_its_exact_ablation_first(tmp_path, capsys):
    readme_grid(tmp_path)
    text, metrics = report(tmp_path)
    assert list(metrics["improvement"]) == ["hpg_td3,hpg_td3_ablation", "hpg_td3,td3"]  # the ablation is no DHPG arm
    assert metrics["improvement"]["hpg_td3,hpg_td3_ablation"]["kind"] == "exact ablation"
    assert metrics["arms"]["hpg_td3_ablation"] == {"algo": "hpg_td3", "role": "ablation", "read_from": "args.yml"}
    assert "| hpg_td3_ablation | hpg_td3 | the exact ablation of hpg_td3 " in text
    assert (
        "| hpg_td3 | hpg_td3_ablation | exact ablation: hpg_td3 with abstract_side=False, all else equal | 2, 2 |"
        in text
    )
    assert "(DHPG) |" not in text and "Needs a DHPG variant" not in text
    assert "P(hpg_td3 > hpg_td3_ablation) = " in capsys.readouterr().out


def test_dhpg_and_its_ablation_alone_are_compared(tmp_path):
    for seed in range(2):
        write_run(tmp_path, "hpg_td3", seed, "hpg_td3", level=60)
        write_run(tmp_path, "hpg_td3_ablation", seed, "hpg_td3", {**CONFIG, "abstract_side": False})
    text, metrics = report(tmp_path, "--algos", "hpg_td3", "hpg_td3_ablation")
    assert list(metrics["improvement"]) == ["hpg_td3,hpg_td3_ablation"]
    assert "No pair to compare" not in text


def test_an_ablation_with_other_hyper_parameters_is_not_exact(tmp_path):
    readme_grid(tmp_path, ablation_config={**CONFIG, "abstract_side": False, "learning_rate": 0.001})
    _, metrics = report(tmp_path)
    assert list(metrics["improvement"]) == ["hpg_td3,hpg_td3_ablation", "hpg_td3,td3"]
    entry = metrics["improvement"]["hpg_td3,hpg_td3_ablation"]
    assert entry["kind"] == "baseline" and "not hpg_td3's exact ablation: differs in learning_rate" in entry["note"]
    # the run length is not a difference of configuration (-n overrides the yaml's)
    arms = {
        "a": Arm("a", "hpg_sac", {TASK: {**CONFIG}}),
        "b": Arm("b", "hpg_sac", {TASK: {**CONFIG, "abstract_side": False, "n_timesteps": 5}}),
        "c": Arm("c", "hpg_td3", {TASK: {**CONFIG, "abstract_side": False}}),
    }
    pairs = choose_pairs(arms, [TASK])
    assert [(p.x, p.y, p.kind) for p in pairs] == [("a", "b", "exact ablation"), ("a", "c", "baseline")]
    assert "another algorithm (hpg_td3)" in pairs[1].note


def test_named_pairs(tmp_path, capsys):
    readme_grid(tmp_path)
    _, metrics = report(tmp_path, "--pairs", "td3:hpg_td3_ablation", "hpg_td3:td3")
    assert list(metrics["improvement"]) == ["td3,hpg_td3_ablation", "hpg_td3,td3"]
    capsys.readouterr()
    for bad, message in (
        ("hpg_td3:nope", "'nope' is not an arm of the report (hpg_td3, hpg_td3_ablation, td3)"),
        ("hpg_td3", "expected X:Y"),
    ):
        assert main(["report", "-f", str(tmp_path), "--out", str(tmp_path / "x"), "--pairs", bad]) == 2
        error = capsys.readouterr().err
        assert message in error and "Traceback" not in error


def test_arms_without_records_keep_the_name_rule(tmp_path):
    for seed in range(2):
        for label in ("hpg_sac", "sac"):
            write_run(tmp_path, label, seed)
    arm = read_arm("hpg_sac", load_runs(tmp_path, algos=["hpg_sac"]))
    assert (arm.algo, arm.role) == ("hpg_sac", "dhpg") and arm.source.startswith("the folder name")
    _, metrics = report(tmp_path)
    assert list(metrics["improvement"]) == ["hpg_sac,sac"]


def test_every_interval_says_its_runs_and_few_runs_are_warned(tmp_path, capsys):
    readme_grid(tmp_path, seeds=2)
    text, metrics = report(tmp_path)
    assert metrics["runs"] == {"hpg_td3": 2, "hpg_td3_ablation": 2, "td3": 2}
    assert "| hpg_td3 | 2 runs | " in text and "**Few runs** (hpg_td3 2, hpg_td3_ablation 2, td3 2 per task" in text
    assert "warning: fewer than 5 runs per task" in capsys.readouterr().out
    many = tmp_path / "many"
    readme_grid(many, seeds=5)
    text, _ = report(many)
    assert "| td3 | 5 runs | " in text and "Few runs" not in text
    assert "warning: fewer than 5" not in capsys.readouterr().out


def test_successes_per_arm(tmp_path, capsys):
    yes = np.array([[False, False], [True, False]])
    no = np.zeros((2, 2), dtype=bool)
    for seed in range(2):
        write_run(tmp_path, "hpg_sac", seed, "hpg_sac", successes=yes if seed == 0 else no)
        write_run(tmp_path, "hpg_sac_ablation", seed, "hpg_sac", {**CONFIG, "abstract_side": False}, successes=no)
    text, metrics = report(tmp_path)
    assert metrics["successes"]["hpg_sac"][TASK] == {
        "runs": 2,
        "runs_succeeding": 1,
        "episodes": 4,
        "episodes_succeeding": 1,
        "runs_ever_succeeding": 1,
    }
    assert "| hpg_sac | MountainCar3D-v0 | 1 of 2 | 1 of 4 | 1 of 2 |" in text
    assert "No run succeeded in any evaluation up to 2000 steps: hpg_sac_ablation on MountainCar3D-v0 (2 runs)." in text
    out = capsys.readouterr().out
    assert "hpg_sac_ablation on MountainCar3D-v0: 0 of 2 runs succeeded in an evaluation (none)" in out
    # --at 1000: before the success
    text, metrics = report(tmp_path, "--at", "1000")
    assert metrics["successes"]["hpg_sac"][TASK]["runs_ever_succeeding"] == 0
    # an env that reports no success: no section
    plain = tmp_path / "plain"
    readme_grid(plain)
    text, metrics = report(plain)
    assert metrics["successes"] == {} and "## Successes" not in text


def _zoo_run_without_evaluations(folder: Path, eval_freq: int, n: int, done: bool) -> None:
    run = folder / "hpg_sac" / f"{TASK}_1"
    (run / TASK).mkdir(parents=True)
    args = OrderedDict([("algo", "hpg_sac"), ("eval_freq", eval_freq), ("n_timesteps", n)])
    (run / TASK / "args.yml").write_text(yaml.dump(args))
    if done:
        (run / "suite_done.json").write_text(json.dumps({"num_timesteps": n}))


@pytest.mark.parametrize(
    ("eval_freq", "done", "reason"),
    [
        (25000, True, "it evaluates every 25000 steps, after its last step (20000): no evaluation happened"),
        (2000, False, "it has not reached its first evaluation (at step 2000)"),
        (-1, True, "it was trained with --eval-freq -1: no evaluation"),
    ],
)
def test_no_evaluations_says_why(tmp_path, capsys, eval_freq, done, reason):
    _zoo_run_without_evaluations(tmp_path, eval_freq, 20000, done)
    assert main(["report", "-f", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "no rl-zoo3 runs with evaluations" in error and f"1 run(s) (hpg_sac/{TASK}_1): {reason}" in error
    assert "train with --eval-freq > 0" not in error
    assert main(["report", "-f", str(tmp_path), "--algos", "sac"]) == 2
    assert "none of its 1 run folders is of the chosen algorithms / envs (it has hpg_sac on MountainCar3D-v0)" in (
        capsys.readouterr().err
    )


def test_an_empty_folder_says_it_has_no_runs(tmp_path, capsys):
    assert main(["report", "-f", str(tmp_path)]) == 2
    assert "the folder holds no run folders <algo>/<env>_<id>/" in capsys.readouterr().err
