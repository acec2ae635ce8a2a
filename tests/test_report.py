"""
``sb3-hpg report`` on a fixture of known scores: its numbers are rliable's, called directly with the same seed;
the IQM is also checked against its definition (scipy's 25% trimmed mean).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

pytest.importorskip("rliable")

from rliable import library as rly
from rliable import metrics

from sb3_hpg.cli import main
from sb3_hpg.suite.report import _x_axis, load_runs, score_table
from sb3_hpg.suite.tasks import normalise, score_range

TASKS = ("DMC-cartpole-swingup-v0", "DMC-pendulum-swingup-v0", "DMC-walker-walk-v0")
ALGOS = ("drqv2", "hpg_sac", "hpg_td3", "sac")
SEEDS = 5
STEPS = np.array([1000, 2000, 3000, 4000])
REPS, SEED = 300, 7


def known_returns() -> dict[tuple[str, str, int], np.ndarray]:
    """Returns (steps, 2 episodes) of each run: algorithm- and task-dependent levels plus noise."""
    rng = np.random.RandomState(0)
    out = {}
    for a, algo in enumerate(ALGOS):
        for t, task in enumerate(TASKS):
            for seed in range(SEEDS):
                level = 150.0 * (a + 1) + 80.0 * t
                out[algo, task, seed] = level * STEPS[:, None] / STEPS[-1] + rng.normal(0, 40, (len(STEPS), 2))
    return out


@pytest.fixture(scope="module")
def fixture_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report_fixture")
    for (algo, task, seed), results in known_returns().items():
        run = folder / algo / f"{task}_{seed + 1}"
        run.mkdir(parents=True)
        np.savez(run / "evaluations.npz", timesteps=STEPS, results=results, ep_lengths=np.full(results.shape, 1000))
    # a task that only one algorithm ran: left out, and said so
    extra = folder / "sac" / "DMC-cheetah-run-v0_1"
    extra.mkdir()
    np.savez(extra / "evaluations.npz", timesteps=STEPS, results=np.ones((4, 1)), ep_lengths=np.ones((4, 1)))
    (folder / ".sb3_hpg_suite").mkdir()  # the suite's own folder is not a run
    return folder


@pytest.fixture(scope="module")
def report(fixture_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("report_out")
    assert main(["report", "-f", str(fixture_folder), "--out", str(out), "--reps", str(REPS), "--seed", str(SEED)]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def expected_final() -> dict[str, np.ndarray]:
    returns = known_returns()
    return {
        algo: np.array([[returns[algo, task, s][-1].mean() / 1000.0 for task in TASKS] for s in range(SEEDS)])
        for algo in ALGOS
    }


def test_report_reproduces_rliable(report):
    _, result = report
    assert result["algos"] == list(ALGOS) and result["tasks"] == list(TASKS) and result["steps"] == 4000
    scores = expected_final()

    def aggregate(x):
        return np.array(
            [
                metrics.aggregate_iqm(x),
                metrics.aggregate_mean(x),
                metrics.aggregate_median(x),
                metrics.aggregate_optimality_gap(x),
            ]
        )

    np.random.seed(SEED)
    point, ci = rly.get_interval_estimates(scores, aggregate, reps=REPS, random_state=np.random.RandomState(SEED))
    for algo in ALGOS:
        for i, name in enumerate(("IQM", "Mean", "Median", "Optimality Gap")):
            entry = result["aggregate"][algo][name]
            assert entry["value"] == pytest.approx(point[algo][i], abs=1e-12)
            assert entry["ci"] == pytest.approx(ci[algo][:, i].tolist(), abs=1e-12)
        iqm = result["aggregate"][algo]["IQM"]
        assert iqm["value"] == pytest.approx(scipy.stats.trim_mean(scores[algo].ravel(), 0.25))
        assert iqm["ci"][0] < iqm["value"] < iqm["ci"][1]
    # the levels grow with the algorithm's index: the order is recovered
    iqms = [result["aggregate"][algo]["IQM"]["value"] for algo in ALGOS]
    assert iqms == sorted(iqms)

    pairs = {f"{x},{y}": (scores[x], scores[y]) for x in ("hpg_sac", "hpg_td3") for y in ("drqv2", "sac")}
    np.random.seed(SEED)
    prob, prob_ci = rly.get_interval_estimates(
        pairs, metrics.probability_of_improvement, reps=REPS, random_state=np.random.RandomState(SEED)
    )
    assert set(result["improvement"]) == set(pairs)
    for pair in pairs:
        assert result["improvement"][pair]["value"] == pytest.approx(prob[pair])
        assert result["improvement"][pair]["ci"] == pytest.approx(np.ravel(prob_ci[pair]).tolist())
    assert result["improvement"]["hpg_td3,drqv2"]["value"] > 0.9  # 450 higher level, noise 40
    assert result["improvement"]["hpg_sac,sac"]["value"] < 0.1


def test_report_files(report, fixture_folder):
    out, _ = report
    text = (out / "report.md").read_text()
    for name in (
        "aggregate_metrics.png",
        "performance_profiles.png",
        "probability_of_improvement.png",
        "sample_efficiency_iqm.png",
        "per_task_curves.png",
    ):
        assert f"]({name})" in text
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert "Left out (not run by every algorithm): sac/DMC-cheetah-run-v0." in text
    assert "| hpg_td3 | 5 | 5 | 5 |" in text
    assert f"(0, 1000): {', '.join(TASKS)})" in text  # each task's normalisation range, named
    assert "Runs per algorithm differ" not in text and "One run only" not in text


def test_score_table_curves(fixture_folder):
    table = score_table(load_runs(fixture_folder))
    np.testing.assert_array_equal(table.curve_steps, STEPS)
    # hpg_envs dm_control envs repeat each action twice: the curves' x axis is in frames
    assert table.frames_per_step == 2
    x, label = _x_axis(table)
    np.testing.assert_array_equal(x, 2 * STEPS)
    assert label == "Frames (2 per agent step)"
    returns = known_returns()
    assert table.curves["hpg_sac"].shape == (SEEDS, len(TASKS), len(STEPS))
    np.testing.assert_allclose(table.curves["hpg_sac"][2, 1], returns["hpg_sac", TASKS[1], 2].mean(axis=1) / 1000)
    # --at: the last evaluation at or before
    early = score_table(load_runs(fixture_folder), at=2500)
    assert early.steps == 2500
    np.testing.assert_allclose(early.final["sac"][0, 0], returns["sac", TASKS[0], 0][1].mean() / 1000)


def test_curves_of_runs_with_other_evaluation_steps(tmp_path):
    """Evaluations at other steps: the curve steps are all of them, each run at its last evaluation before."""
    for algo, steps in (("hpg_td3", [1000, 2000, 3000]), ("td3", [1500, 3000])):
        run = tmp_path / algo / "DMC-cartpole-swingup-v0_1"
        run.mkdir(parents=True)
        results = np.array(steps, dtype=float)[:, None] / 10  # return = steps / 10
        np.savez(run / "evaluations.npz", timesteps=steps, results=results, ep_lengths=np.ones_like(results))
    table = score_table(load_runs(tmp_path))
    np.testing.assert_array_equal(table.curve_steps, [1500, 2000, 3000])
    np.testing.assert_allclose(table.returns["hpg_td3"][0, 0], [100, 200, 300])
    np.testing.assert_allclose(table.returns["td3"][0, 0], [150, 150, 300])
    assert main(["report", "-f", str(tmp_path), "--reps", "100", "--out", str(tmp_path / "one")]) == 0
    text = (tmp_path / "one" / "report.md").read_text()
    assert "One run only (hpg_td3, td3)" in text and "Runs per algorithm differ" not in text
    second = tmp_path / "td3" / "DMC-cartpole-swingup-v0_2"
    second.mkdir()
    np.savez(second / "evaluations.npz", timesteps=[1500, 3000], results=np.ones((2, 1)), ep_lengths=np.ones((2, 1)))
    assert main(["report", "-f", str(tmp_path), "--reps", "100", "--out", str(tmp_path / "two")]) == 0
    text = (tmp_path / "two" / "report.md").read_text()
    assert "Runs per algorithm differ (1 to 2)" in text and "One run only (hpg_td3)" in text
    shutil.rmtree(second)
    # a run with action_repeat 4 in its args.yml: no common frame count, the x axis stays in agent steps
    (tmp_path / "td3" / "DMC-cartpole-swingup-v0_1" / "DMC-cartpole-swingup-v0").mkdir()
    args = tmp_path / "td3" / "DMC-cartpole-swingup-v0_1" / "DMC-cartpole-swingup-v0" / "args.yml"
    args.write_text("!!python/object/apply:collections.OrderedDict\n- - - env_kwargs\n    - action_repeat: 4\n")
    table = score_table(load_runs(tmp_path))
    assert table.frames_per_step is None and _x_axis(table)[1] == "Agent steps (action repeats differ)"


def test_normalisation():
    assert score_range("DMC-cheetah-run-pixels-v0") == (0.0, 1000.0)
    assert normalise("Rotate-box-easy-v0", -250.0) == pytest.approx(0.75)
    assert normalise("MountainCar3D-v0", 50.0) == pytest.approx(0.5)
    with pytest.raises(KeyError, match="SCORE_RANGES"):
        score_range("CartPole-v1")


def test_report_errors(tmp_path, capsys):
    assert main(["report", "-f", str(tmp_path)]) == 2
    assert "no rl-zoo3 runs with evaluations" in capsys.readouterr().err
    assert main(["report", "-f", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err
    run = tmp_path / "td3" / "CartPole-v1_1"
    run.mkdir(parents=True)
    np.savez(run / "evaluations.npz", timesteps=STEPS, results=np.ones((4, 1)), ep_lengths=np.ones((4, 1)))
    assert main(["report", "-f", str(tmp_path)]) == 2
    assert "no score normalisation for CartPole-v1" in capsys.readouterr().err


def test_report_reads_a_path(fixture_folder):
    assert isinstance(load_runs(Path(fixture_folder), algos=["sac"])[0].path, Path)
    assert {r.env_id for r in load_runs(fixture_folder, envs=["DMC-walker-walk-v0"])} == {"DMC-walker-walk-v0"}


def _two_algos(folder: Path, last: dict[str, int], results: dict[str, np.ndarray] | None = None) -> None:
    """hpg_td3 and td3 on one task, one run each, evaluated every 1000 steps up to ``last[algo]``."""
    for algo in ("hpg_td3", "td3"):
        run = folder / algo / "DMC-cartpole-swingup-v0_1"
        run.mkdir(parents=True, exist_ok=True)
        steps = np.arange(1000, last[algo] + 1, 1000)
        values = (results or {}).get(algo, steps[:, None] / 10.0)
        np.savez(run / "evaluations.npz", timesteps=steps, results=values, ep_lengths=np.ones_like(values))


def test_at_past_a_runs_last_evaluation_is_refused(tmp_path, capsys):
    """--at past a run's last evaluation: its score there is not known (it used to take the last one)."""
    _two_algos(tmp_path, {"hpg_td3": 4000, "td3": 2000})
    assert score_table(load_runs(tmp_path)).steps == 2000  # the default: the last step every run reached
    assert score_table(load_runs(tmp_path), at=2000).steps == 2000
    for at, count in ((3000, 1), (99999, 2)):
        assert main(["report", "-f", str(tmp_path), "--at", str(at), "--reps", "50"]) == 2
        error = capsys.readouterr().err
        assert f"--at {at}: past the last evaluation of {count} run(s) (td3/DMC-cartpole-swingup-v0_1 at 2000" in error
        assert "The last step every run reached is 2000" in error and "Traceback" not in error
    assert not (tmp_path / "report").exists()
    with pytest.raises(Exception, match="before the first evaluation"):
        score_table(load_runs(tmp_path), at=500)


@pytest.mark.parametrize("bad", [np.inf, -np.inf, np.nan])
def test_non_finite_returns_name_the_run(tmp_path, capsys, bad):
    """An inf return gave finite, plausible metrics and a NaN one nan everywhere: the report names the run instead."""
    values = np.array([[100.0], [bad], [300.0]])
    _two_algos(tmp_path, {"hpg_td3": 3000, "td3": 3000}, {"td3": values})
    assert main(["report", "-f", str(tmp_path), "--reps", "50"]) == 2
    error = capsys.readouterr().err
    path = tmp_path / "td3" / "DMC-cartpole-swingup-v0_1" / "evaluations.npz"
    assert f"{path}: non-finite evaluation returns ({bad})" in error and "at step 2000" in error
    # the run left out, the others are reported
    assert main(["report", "-f", str(tmp_path), "--reps", "50", "--algos", "hpg_td3"]) == 0


def test_truncated_or_empty_evaluations_file(tmp_path, capsys):
    _two_algos(tmp_path, {"hpg_td3": 3000, "td3": 3000})
    path = tmp_path / "td3" / "DMC-cartpole-swingup-v0_1" / "evaluations.npz"
    data = path.read_bytes()
    for content in (data[: len(data) // 2], b""):
        path.write_bytes(content)
        assert main(["report", "-f", str(tmp_path), "--reps", "50"]) == 2
        error = capsys.readouterr().err
        assert f"{path}: not a readable evaluations file" in error and "Traceback" not in error
