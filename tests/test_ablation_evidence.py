"""
``benchmarks/ablation_evidence.py``: the evidence tables read from rl-zoo3 run folders (``evaluations.npz`` and the
monitor file, as ``sb3-hpg suite`` writes them): pairs on the seeds both arms ran, the goal count, the minutes of
runs that were never resumed.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "ablation_evidence.py"
ENV = "MountainCar3D-v0"


def write_run(
    folder: Path, seed: int, finals: float, minutes: float, resumed: bool = False, episodes: list[float] | None = None
) -> None:
    run = folder / f"{ENV}_{seed + 1}"
    run.mkdir(parents=True)
    steps = np.array([2000, 4000])
    results = np.array([[-5.0] * 3, episodes or [finals] * 3])
    np.savez(run / "evaluations.npz", timesteps=steps, results=results, ep_lengths=np.ones_like(results))
    (run / "0.monitor.csv").write_text(
        f'#{{"t_start": 0, "env_id": "{ENV}"}}\nr,l,t\n1.0,10,1.0\n2.0,10,{minutes * 60}\n'
    )
    (run / "suite_attempt1.log").write_text("")
    if resumed:
        (run / "suite_attempt2.log").write_text("")


def test_pairs_use_common_seeds_and_count_goals(tmp_path):
    dhpg, ablation = tmp_path / "dhpg", tmp_path / "ablation"
    for seed in (0, 1, 2):
        write_run(dhpg, seed, finals=90.0 + seed, minutes=6.0)
    for seed in (0, 1, 2, 3):  # seed 3 only in the ablation: not in the pair
        write_run(ablation, seed, finals=-1.0 if seed < 2 else 95.0, minutes=3.0, resumed=seed == 1)
    out = tmp_path / "out"
    command = [sys.executable, str(SCRIPT), "--envs", ENV, "--at", "4000", "--success-above", "0", "--reps", "200"]
    command += ["--runs", f"dhpg={dhpg}", f"ablation={ablation}", "--pairs", "dhpg:ablation", "--out", str(out)]
    subprocess.run(command, check=True, capture_output=True)
    entry = json.loads((out / "evidence.json").read_text())["envs"][ENV]
    assert entry["arms"]["dhpg"]["successes"] == 3 and entry["arms"]["ablation"]["successes"] == 2
    assert entry["arms"]["ablation"]["seeds"] == [0, 1, 2, 3]
    assert entry["arms"]["ablation"]["minutes"] == [3.0, 3.0, 3.0]  # the resumed seed 1 is left out
    pair = entry["pairs"]["dhpg:ablation"]
    assert pair["seeds"] == [0, 1, 2]
    # 2 of 3 common seeds: dhpg far ahead, 1 of 3: 92 against 95
    assert np.isclose(pair["probability_of_improvement"], 6 / 9)
    assert "3 of 3" in (out / "evidence.md").read_text() and (out / "curves.png").is_file()
    # the bootstraps are seeded: the same runs give the same tables, every interval included
    again = tmp_path / "again"
    subprocess.run([*command[:-1], str(again)], check=True, capture_output=True)
    assert (again / "evidence.md").read_text() == (out / "evidence.md").read_text()


def test_goal_rates_and_fisher_test(tmp_path):
    """Seeds past the goal with Wilson intervals, Fisher's exact test on a pair, the episode goal rate curve."""
    from scipy.stats import binomtest, fisher_exact

    stochastic, deterministic = tmp_path / "stochastic", tmp_path / "deterministic"
    for seed in range(6):
        # seed 0: 2 of 3 episodes at the goal, mean 60 > 0; seed 5: 1 of 3, mean -0.33 (not counted)
        episodes = {0: [90.0, 91.0, -1.0], 5: [1.0, -1.0, -1.0]}.get(seed, [95.0] * 3)
        write_run(stochastic, seed, finals=0.0, minutes=6.0, episodes=episodes)
        write_run(deterministic, seed, finals=-2.0, minutes=3.0)
    out = tmp_path / "out"
    command = [sys.executable, str(SCRIPT), "--envs", ENV, "--at", "4000", "--success-above", "0", "--reps", "200"]
    command += ["--runs", f"stochastic={stochastic}", f"deterministic={deterministic}"]
    command += ["--pairs", "stochastic:deterministic", "--out", str(out)]
    subprocess.run(command, check=True, capture_output=True)
    entry = json.loads((out / "evidence.json").read_text())["envs"][ENV]
    arm = entry["arms"]["stochastic"]
    assert arm["successes"] == 5
    interval = binomtest(5, 6).proportion_ci(method="wilson")
    assert np.allclose(arm["success_rate_ci"], [interval.low, interval.high])
    # per-episode goal rate: nobody at 2000 steps; at 4000, (2/3 + 4 * 1 + 1/3) / 6
    assert np.allclose(arm["episode_success_rate"]["mean"], [0.0, 5 / 6])
    assert entry["arms"]["deterministic"]["successes"] == 0
    assert entry["arms"]["deterministic"]["episode_success_rate"]["mean"] == [0.0, 0.0]
    pair = entry["pairs"]["stochastic:deterministic"]
    assert pair["successes"] == [5, 0]
    assert np.isclose(pair["fisher_p"], fisher_exact([[5, 1], [0, 6]])[1]) and pair["fisher_p"] < 0.05
    assert "| 5 / 0 |" in (out / "evidence.md").read_text()


def test_final_training_scalars_merge_attempts(tmp_path):
    """``--scalars``: the mean of the last 5 logged values per run, a resumed run's attempts merged by step (the
    later attempt wins), a tag a run never logged left out; mean [min, max] over the seeds in the table."""
    from torch.utils.tensorboard import SummaryWriter

    dhpg, sac = tmp_path / "dhpg", tmp_path / "sac"
    for seed in (0, 1):
        write_run(dhpg, seed, finals=50.0, minutes=1.0)
        write_run(sac, seed, finals=40.0, minutes=1.0)
    first = SummaryWriter(str(dhpg / f"{ENV}_1" / "tb" / "HomomorphicSAC_1"))
    for step in range(10):  # the first attempt stopped at step 9; the second wrote steps 6-11 again
        first.add_scalar("train/lifting_loss", 100.0, step)
    first.close()
    second = SummaryWriter(str(dhpg / f"{ENV}_1" / "tb" / "HomomorphicSAC_2"))
    for step in range(6, 12):
        second.add_scalar("train/lifting_loss", float(step), step)
    second.close()
    other = SummaryWriter(str(dhpg / f"{ENV}_2" / "tb" / "HomomorphicSAC_1"))
    for step in range(3):
        other.add_scalar("train/lifting_loss", 2.0, step)
    other.close()
    out = tmp_path / "out"
    command = [sys.executable, str(SCRIPT), "--envs", ENV, "--at", "4000", "--reps", "50", "--out", str(out)]
    command += ["--runs", f"dhpg={dhpg}", f"sac={sac}", "--scalars", "train/lifting_loss"]
    subprocess.run(command, check=True, capture_output=True)
    arms = json.loads((out / "evidence.json").read_text())["envs"][ENV]["arms"]
    lifting = arms["dhpg"]["final_scalars"]["train/lifting_loss"]
    assert np.isclose(lifting["max"], np.mean([7, 8, 9, 10, 11])) and np.isclose(lifting["min"], 2.0)
    assert lifting["runs"] == 2 and np.isclose(lifting["mean"], (9.0 + 2.0) / 2)
    assert arms["sac"]["final_scalars"] == {}
    assert "| sac | - |" in (out / "evidence.md").read_text()


def test_window_scores_by_the_mean_of_the_last_evaluations(tmp_path):
    """--window W: each run's score is the mean of its evaluations in [at - W, at]; the goal count stays on the
    evaluation at --at; a window that covers the whole run is refused."""
    dhpg, ablation = tmp_path / "dhpg", tmp_path / "ablation"
    steps = np.array([2000, 4000, 6000])
    for folder, history in ((dhpg, [0.0, 10.0, 50.0]), (ablation, [0.0, 90.0, -20.0])):
        for seed in (0, 1):
            run = folder / f"{ENV}_{seed + 1}"
            run.mkdir(parents=True)
            results = np.repeat(np.array(history)[:, None] + seed, 3, axis=1)
            np.savez(run / "evaluations.npz", timesteps=steps, results=results, ep_lengths=np.ones_like(results))
    base = [sys.executable, str(SCRIPT), "--envs", ENV, "--at", "6000", "--reps", "200", "--success-above", "0"]
    base += ["--runs", f"dhpg={dhpg}", f"ablation={ablation}", "--pairs", "dhpg:ablation"]
    final, windowed = tmp_path / "final", tmp_path / "windowed"
    subprocess.run([*base, "--out", str(final)], check=True, capture_output=True)
    subprocess.run([*base, "--window", "2000", "--out", str(windowed)], check=True, capture_output=True)
    final_entry = json.loads((final / "evidence.json").read_text())["envs"][ENV]
    entry = json.loads((windowed / "evidence.json").read_text())["envs"][ENV]
    assert final_entry["arms"]["ablation"]["finals"] == [-20.0, -19.0]
    assert entry["arms"]["dhpg"]["finals"] == [30.0, 31.0] and entry["arms"]["ablation"]["finals"] == [35.0, 36.0]
    # the order of the pair flips with the score: the ablation's late evaluation fell
    assert final_entry["pairs"]["dhpg:ablation"]["probability_of_improvement"] == 1.0
    assert entry["pairs"]["dhpg:ablation"]["probability_of_improvement"] == 0.0
    assert entry["arms"]["ablation"]["successes"] == 0  # the evaluation at 6000 steps: -20, -19
    assert "scores by seed" in (windowed / "evidence.md").read_text()
    refused = subprocess.run([*base, "--window", "6000", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert refused.returncode != 0 and "--window" in refused.stderr


def test_earlier_arm_from_an_evidence_file(tmp_path):
    """--earlier LABEL=EVIDENCE_JSON[:ARM]: an arm whose run folders are gone, read from the evidence.json that was
    made from them, gives the same arm row and pair as its folders did; a file scored at other steps is refused."""
    dhpg, ablation = tmp_path / "dhpg", tmp_path / "ablation"
    for seed in (0, 1, 2):
        write_run(dhpg, seed, finals=90.0 + seed, minutes=6.0)
        write_run(ablation, seed, finals=[80.0, 95.0, 91.0][seed], minutes=3.0)
    base = [sys.executable, str(SCRIPT), "--envs", ENV, "--at", "4000", "--reps", "200", "--success-above", "0"]
    first, both, later = tmp_path / "first", tmp_path / "both", tmp_path / "later"
    subprocess.run([*base, "--runs", f"old={ablation}", "--out", str(first)], check=True, capture_output=True)
    pair = ["--pairs", "dhpg:ablation"]
    subprocess.run(
        [*base, "--runs", f"dhpg={dhpg}", f"ablation={ablation}", *pair, "--out", str(both)],
        check=True,
        capture_output=True,
    )
    earlier = f"ablation={first / 'evidence.json'}:old"
    subprocess.run(
        [*base, "--runs", f"dhpg={dhpg}", "--earlier", earlier, *pair, "--out", str(later)],
        check=True,
        capture_output=True,
    )
    expected = json.loads((both / "evidence.json").read_text())["envs"][ENV]
    entry = json.loads((later / "evidence.json").read_text())["envs"][ENV]
    assert entry["pairs"] == expected["pairs"] and np.isclose(
        entry["pairs"]["dhpg:ablation"]["probability_of_improvement"],
        4.5 / 9,  # 92 vs 91 a win, 91 vs 91 a tie
    )
    recorded = entry["arms"]["ablation"]
    assert recorded["earlier"] is True and recorded["minutes"] == [3.0, 3.0, 3.0]
    for key in ("seeds", "finals", "iqm_normalised", "iqm_ci", "successes"):
        assert recorded[key] == expected["arms"]["ablation"][key]
    assert "episode_success_rate" not in recorded  # no curve from one recorded score per seed
    assert earlier in (later / "evidence.md").read_text()
    refused = subprocess.run(
        [
            *base[:4],
            "--at",
            "2000",
            *base[6:],
            "--runs",
            f"dhpg={dhpg}",
            "--earlier",
            earlier,
            "--out",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
    )
    assert refused.returncode != 0 and "scored at 4000 steps" in refused.stderr
    missing = subprocess.run(
        [*base, "--runs", f"dhpg={dhpg}", "--earlier", f"sac={first / 'evidence.json'}", "--out", str(tmp_path / "y")],
        capture_output=True,
        text=True,
    )
    assert missing.returncode != 0 and "no arm 'sac'" in missing.stderr


def test_kept_run_records_read_as_the_run_folders(tmp_path):
    """benchmarks/keep_run_records.py keeps the small files of the finished runs (no models or checkpoints) in the
    same layout, so the evidence tables read from the records equal those read from the run folders."""
    sys.path.insert(0, str(SCRIPT.parent))
    from keep_run_records import keep_records

    grid = tmp_path / "grid"
    for seed in (0, 1):
        write_run(grid / "dhpg", seed, finals=50.0 + seed, minutes=2.0, resumed=seed == 1)
        write_run(grid / "ablation", seed, finals=45.0, minutes=1.0)
        for algo in ("dhpg", "ablation"):
            run = grid / algo / f"{ENV}_{seed + 1}"
            (run / "suite_done.json").write_text("{}")
            (run / f"{ENV}.zip").write_bytes(b"model")
            (run / "suite_checkpoint").mkdir()
            (run / ENV).mkdir()
            (run / ENV / "config.yml").write_text("[]")
    write_run(grid / "dhpg", 2, finals=99.0, minutes=2.0)  # not finished: no marker
    records = tmp_path / "records"
    kept = keep_records(grid, records)
    assert len(kept) == 4 and not (records / "dhpg" / f"{ENV}_3").exists()
    run = records / "dhpg" / f"{ENV}_2"
    assert (run / "evaluations.npz").is_file() and (run / "suite_attempt2.log").is_file()
    assert (run / ENV / "config.yml").is_file()
    assert not (run / f"{ENV}.zip").exists() and not (run / "suite_checkpoint").exists()
    tables = []
    for root in (grid, records):
        out = tmp_path / f"out_{root.name}"
        command = [sys.executable, str(SCRIPT), "--envs", ENV, "--at", "4000", "--reps", "200"]
        command += ["--runs", f"dhpg={root / 'dhpg'}", f"ablation={root / 'ablation'}", "--pairs", "dhpg:ablation"]
        subprocess.run([*command, "--out", str(out)], check=True, capture_output=True)
        entry = json.loads((out / "evidence.json").read_text())["envs"][ENV]
        entry["arms"]["dhpg"].pop("seeds"), entry["arms"]["dhpg"].pop("finals"), entry["arms"]["dhpg"].pop("mean")
        tables.append(entry)
    assert tables[0]["pairs"] == tables[1]["pairs"]
    assert tables[1]["arms"]["dhpg"]["minutes"] == [2.0]  # the resumed seed stays out of the minutes
