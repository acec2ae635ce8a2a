"""
``sb3-hpg suite`` for real: a local Ray with 2 CPUs, a two-node Ray cluster started on this machine, and a Ray
worker killed in the middle of a run; tiny rl-zoo3 runs of ``MountainCar3D-v0`` (20-step episodes, a few hundred
steps). The suite runs in a subprocess (``python -m sb3_hpg.zoo suite``), as a user runs it.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from suite_helpers import ENV_ID, tiny_train_flags

pytest.importorskip("ray")

from sb3_hpg.cli import main
from sb3_hpg.suite.run import CHECKPOINT_DIR, DONE_FILE, PID_FILE
from sb3_hpg.suite.runner import TOKEN_FILE, WORKER_PID_FILE, RunState, SuiteError, _Display, check_shared_folder

REPO = Path(__file__).resolve().parents[1]
ALGOS = ("hpg_td3", "td3")
SEEDS = (0, 1)
EVAL_FREQ = 50
TINY_TRAIN = tiny_train_flags(EVAL_FREQ)


def suite_env() -> dict[str, str]:
    env = dict(os.environ)
    paths = [str(REPO), str(REPO / "envs"), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    env.setdefault("MUJOCO_GL", "egl")
    env["OMP_NUM_THREADS"] = "1"
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    return env


def suite_command(folder: Path, n: int, *extra: str, progress: bool = False) -> list[str]:
    return [
        sys.executable,
        "-m",
        "sb3_hpg.zoo",
        "suite",
        "--algos",
        *ALGOS,
        "--envs",
        ENV_ID,
        "--seeds",
        *map(str, SEEDS),
        "-f",
        str(folder),
        "-n",
        str(n),
        *([] if progress else ["--no-progress"]),
        *extra,
        *TINY_TRAIN,
    ]


def run_suite(folder: Path, n: int, *extra: str, progress: bool = False) -> subprocess.CompletedProcess:
    command = suite_command(folder, n, *extra, progress=progress)
    return subprocess.run(command, capture_output=True, text=True, env=suite_env(), timeout=900)


def run_dir(folder: Path, algo: str, seed: int) -> Path:
    return folder / algo / f"{ENV_ID}_{seed + 1}"


def assert_complete(folder: Path, n: int) -> None:
    """Every run of the grid finished, in rl-zoo3's layout, with an evaluation at every EVAL_FREQ steps up to n."""
    for algo in ALGOS:
        for seed in SEEDS:
            path = run_dir(folder, algo, seed)
            assert json.loads((path / DONE_FILE).read_text())["num_timesteps"] == n
            assert (path / f"{ENV_ID}.zip").is_file()
            assert (path / ENV_ID / "config.yml").is_file()
            args = dict(yaml.load((path / ENV_ID / "args.yml").read_text(), Loader=yaml.UnsafeLoader))
            assert args["seed"] == seed and args["n_timesteps"] == n
            evaluations = np.load(path / "evaluations.npz")
            np.testing.assert_array_equal(evaluations["timesteps"], np.arange(EVAL_FREQ, n + 1, EVAL_FREQ))
            assert np.isfinite(evaluations["results"]).all()
            assert not (path / CHECKPOINT_DIR).exists()  # deleted once done


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    folder = tmp_path_factory.mktemp("suite_local")
    result = run_suite(folder, 150, "--num-cpus", "2", "--save-freq", "50", progress=True)
    return folder, result


def test_local_grid_completes(local_grid):
    folder, result = local_grid
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "4 of 4 runs done, 0 failed" in result.stdout
    # the bars: overall (runs done / failed / running, steps per second) and one per running run
    assert "suite: 100%" in result.stderr and "done 4 failed 0 running 0" in result.stderr
    assert "hpg_td3/MountainCar3D-v0/seed0" in result.stderr and " frames/s" in result.stderr
    assert_complete(folder, 150)
    for algo in ALGOS:
        for seed in SEEDS:
            log = (run_dir(folder, algo, seed) / "suite_attempt1.log").read_text()
            assert "[sb3-hpg suite] " in log and "Resuming" not in log
    assert "value_equivalence_error" in (run_dir(folder, "hpg_td3", 0) / "suite_attempt1.log").read_text()


def test_second_invocation_does_nothing_new(local_grid):
    folder, _ = local_grid
    models = {p: p.stat().st_mtime_ns for p in folder.glob(f"*/*/{ENV_ID}.zip")}
    assert len(models) == 4
    result = run_suite(folder, 150, "--num-cpus", "2", "--save-freq", "50")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert result.stdout.count("already done") == 4
    assert {p: p.stat().st_mtime_ns for p in folder.glob(f"*/*/{ENV_ID}.zip")} == models
    assert not list(folder.glob("*/*/suite_attempt2.log"))
    # asked for more steps: still skipped (the marker decides), and said so
    result = run_suite(folder, 300, "--num-cpus", "2")
    assert result.returncode == 0 and result.stdout.count("with 150 steps, not -n 300") == 4
    # a run without its marker is trained again by the next invocation, whose log does not replace the first one's
    first_log = (run_dir(folder, "td3", 1) / "suite_attempt1.log").read_text()
    (run_dir(folder, "td3", 1) / DONE_FILE).unlink()
    result = run_suite(folder, 150, "--num-cpus", "2", "--save-freq", "50")
    assert result.returncode == 0 and result.stdout.count("already done") == 3, result.stdout[-2000:]
    assert (run_dir(folder, "td3", 1) / "suite_attempt1.log").read_text() == first_log
    assert "[sb3-hpg suite] " in (run_dir(folder, "td3", 1) / "suite_attempt2.log").read_text()
    assert_complete(folder, 150)


def test_report_on_suite_runs(local_grid, tmp_path):
    folder, _ = local_grid
    assert main(["report", "-f", str(folder), "--out", str(tmp_path), "--reps", "200"]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["algos"] == sorted(ALGOS) and metrics["tasks"] == [ENV_ID] and metrics["steps"] == 150
    from sb3_hpg.suite.report import load_runs

    assert {run.action_repeat for run in load_runs(folder)} == {1}  # 3D Mountain Car: no action repeat
    assert set(metrics["improvement"]) == {"hpg_td3,td3"}
    text = (tmp_path / "report.md").read_text()
    assert "| hpg_td3 | 2 |" in text and "| td3 | 2 |" in text
    # --finished: a run still in progress (no completion marker) is left out
    import shutil

    copy = tmp_path / "grid"
    shutil.copytree(folder, copy)
    (run_dir(copy, "td3", 1) / DONE_FILE).unlink()
    assert len(load_runs(copy)) == 4 and len(load_runs(copy, finished_only=True)) == 3
    assert main(["report", "-f", str(copy), "--out", str(tmp_path / "finished"), "--reps", "50", "--finished"]) == 0
    assert "| td3 | 1 |" in (tmp_path / "finished" / "report.md").read_text()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as stat:  # a zombie is dead
        return stat.read().split(") ")[1][0] != "Z"


def test_killed_worker_is_retried_and_resumed(tmp_path):
    """SIGKILL the Ray worker of one run mid-run: it is retried from its checkpoint, every run completes."""
    n = 600
    process = subprocess.Popen(
        suite_command(tmp_path, n, "--num-cpus", "2", "--save-freq", "100", "--max-retries", "2"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=suite_env(),
    )
    victim = run_dir(tmp_path, "hpg_td3", 0)
    state = victim / CHECKPOINT_DIR / "state.json"
    try:
        deadline = time.time() + 600
        steps = 0
        while time.time() < deadline:
            if state.is_file():
                with_steps = json.loads(state.read_text())["num_timesteps"]
                if 200 <= with_steps <= 300:  # well before the end: the worker is still this run's
                    steps = with_steps
                    break
            assert process.poll() is None, process.stdout.read()[-3000:]
            time.sleep(0.05)
        assert steps, "no checkpoint mid-run"
        worker, trainer = int((victim / WORKER_PID_FILE).read_text()), int((victim / PID_FILE).read_text())
        os.kill(worker, signal.SIGKILL)
        output, _ = process.communicate(timeout=900)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, output[-4000:]
    assert "hpg_td3/MountainCar3D-v0/seed0: attempt 1 failed" in output
    assert "4 of 4 runs done, 0 failed" in output
    assert not _alive(trainer)  # the training subprocess died with its worker
    resumed = (victim / "suite_attempt2.log").read_text()
    assert "Resuming from" in resumed and "Loading replay buffer" in resumed
    progress = [
        json.loads(line.split("] ", 1)[1]) for line in resumed.splitlines() if line.startswith("[sb3-hpg suite] ")
    ]
    assert progress and {p["start_steps"] for p in progress} == {progress[0]["start_steps"]}
    assert progress[0]["start_steps"] >= steps > 0  # the attempt counts from its checkpoint (the live rates too)
    assert_complete(tmp_path, n)
    assert not list(tmp_path.glob("td3/*/suite_attempt2.log"))  # the other runs were not touched
    from sb3_hpg import HomomorphicTD3

    model = HomomorphicTD3.load(victim / f"{ENV_ID}.zip", device="cpu")
    # the exploration noise schedule went on from the checkpoint (one call per step, n in all), not from scratch
    assert model.num_timesteps == n and model.action_noise.n_calls == n


def test_failing_run_is_reported_with_its_log(tmp_path, capsys):
    """
    A bad shared ``-params`` key stops the suite before any run (it used to fail each run's every attempt); an error
    that shows only when a run starts is reported failed at once with its log, never retried; a run that trains
    runs at the user's priority (not Ray's worker nice 15); Ctrl-C stops the grid with a status file.
    """
    base = ["suite", "--algos", "td3", "--envs", ENV_ID, "--seeds", "0", "-f", str(tmp_path), "-n", "50"]
    assert main([*base, "--no-progress", "-params", "batch_sise:8"]) == 2
    assert "Unknown td3 hyper-parameter in -params: 'batch_sise'" in capsys.readouterr().err
    assert main([*base, "--no-progress", "-params", "learning_rate:'fast'"]) == 2
    assert "learning_rate='fast' in -params: expected a number" in capsys.readouterr().err
    assert not (tmp_path / "td3").exists()

    # the good run cannot end before the Ctrl-C (10^6 steps), whatever the machine's load: the test waits for it
    # to train, never for a number of steps
    command = suite_command(tmp_path, 1_000_000, "--num-cpus", "2", "--max-retries", "2")
    command[command.index("--algos") + 1 : command.index("--envs")] = ["td3", "bad=td3"]
    command[command.index("--seeds") + 1 : command.index("-f")] = ["0"]
    command += ["--algo-params", "bad", "policy_kwargs:dict(net_arch='x')"]  # fails when the model is built
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=suite_env())
    good, bad = run_dir(tmp_path, "td3", 0), run_dir(tmp_path, "bad", 0)
    try:
        deadline = time.time() + 600
        while time.time() < deadline:  # the good run trains, the bad one has failed
            log, bad_log = good / "suite_attempt1.log", bad / "suite_attempt1.log"
            trains = log.is_file() and log.read_text().count("[sb3-hpg suite] ") >= 2
            if trains and bad_log.is_file() and "# ended" in bad_log.read_text():
                break
            assert process.poll() is None, process.stdout.read()[-3000:]
            time.sleep(0.2)
        else:
            pytest.fail(f"the good run did not train or the bad one did not end in 600 s:\n{process_tree()}")
        time.sleep(1.0)
        process.send_signal(signal.SIGINT)  # Ctrl-C of the driver
        stopped = time.time()
        try:
            output, _ = process.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            pytest.fail(
                f"the suite did not stop within 300 s of the Ctrl-C; its processes:\n{process_tree()}\n"
                f"the driver's stack:\n{python_stack(process.pid)}"
            )
        print(f"the suite stopped {time.time() - stopped:.1f} s after the Ctrl-C")
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 130, output[-4000:]
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output[-4000:]
    assert "bad/MountainCar3D-v0/seed0: FAILED, not retried" in output and "retrying" not in output, output[-4000:]
    assert "interrupted: 0 of 2 runs done, 1 failed, 1 stopped" in output
    assert not (bad / "suite_attempt2.log").exists()
    status = json.loads((tmp_path / ".sb3_hpg_suite" / "status.json").read_text())
    assert status["bad/MountainCar3D-v0/seed0"]["state"] == "failed"
    assert status["bad/MountainCar3D-v0/seed0"]["attempts"] == 1
    assert (
        "max_episode_steps" in status["bad/MountainCar3D-v0/seed0"]["error"]
        or "Error" in status["bad/MountainCar3D-v0/seed0"]["error"]
    )
    assert status["td3/MountainCar3D-v0/seed0"]["state"] == "interrupted"
    # the user's priority: the driver's niceness (0 here), not Ray's worker niceness 15
    header = (good / "suite_attempt1.log").read_text()
    assert f"# training nice {os.getpriority(os.PRIO_PROCESS, 0)} " in header, header[:600]
    assert not (tmp_path / ".sb3_hpg_suite" / "driver.lock").read_text()  # released
    # and the good run's training process is gone (it would train 10^6 steps)
    pid = int((good / "suite_run.pid").read_text().split()[0])
    deadline = time.time() + 30
    while Path(f"/proc/{pid}").exists() and time.time() < deadline:
        time.sleep(0.5)
    assert not Path(f"/proc/{pid}").exists(), process_tree()


def process_tree() -> str:
    """The machine's process tree (for a failure message)."""
    return subprocess.run(["ps", "-eo", "pid,ppid,etime,args", "--forest"], capture_output=True, text=True).stdout[
        -6000:
    ]


def python_stack(pid: int) -> str:
    """The Python stacks of process ``pid`` where py-spy is installed (for a failure message)."""
    if shutil.which("py-spy") is None:
        return "(py-spy is not installed)"
    dump = subprocess.run(["py-spy", "dump", "--pid", str(pid)], capture_output=True, text=True, timeout=60)
    return (dump.stdout + dump.stderr)[-6000:]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def two_node_cluster(tmp_path):
    """
    A Ray head (1 CPU) and a second node (1 CPU) on this machine, each a ``ray start --block`` process in its own
    process group, stopped by SIGTERM to those groups: never ``ray stop``, which would stop every Ray instance on
    the machine (a user's running suite included).
    """
    ray = str(Path(sys.executable).parent / "ray")
    if not Path(ray).is_file():
        pytest.skip(f"no ray command next to {sys.executable}")
    port = _free_port()
    env = suite_env()
    common = ["--num-cpus", "1", "--num-gpus", "0", "--disable-usage-stats", "--block"]
    nodes: list[subprocess.Popen] = []

    def start(*args: str) -> None:
        logs = open(tmp_path / f"ray_node{len(nodes)}.log", "w")  # noqa: SIM115 (closed with the process)
        nodes.append(
            subprocess.Popen([ray, "start", *args, *common], env=env, stdout=logs, stderr=logs, start_new_session=True)
        )

    alive = f"import ray; ray.init(address='127.0.0.1:{port}', log_to_driver=False); print(sum(n['Alive'] for n in ray.nodes()))"
    try:
        start("--head", "--port", str(port), "--include-dashboard", "false")
        deadline = time.time() + 120
        while True:  # the head's GCS port answers
            with contextlib.suppress(OSError):
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            assert time.time() < deadline and nodes[0].poll() is None, (tmp_path / "ray_node0.log").read_text()
            time.sleep(0.5)
        start("--address", f"127.0.0.1:{port}")
        while True:  # both nodes registered, so that the grid is spread over them
            result = subprocess.run([sys.executable, "-c", alive], capture_output=True, text=True, env=env, timeout=120)
            if result.stdout.strip().endswith("2"):
                break
            assert time.time() < deadline and all(n.poll() is None for n in nodes), result.stderr[-2000:]
            time.sleep(1)
        yield f"127.0.0.1:{port}"
    finally:
        for node in reversed(nodes):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(node.pid, signal.SIGTERM)
        for node in nodes:
            try:
                node.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(node.pid, signal.SIGKILL)
                node.wait(timeout=60)
        # `ray start --head` named this cluster the machine's current one (what `ray stop` would have removed)
        current = Path("/tmp/ray/ray_current_cluster")
        with contextlib.suppress(OSError):
            if current.read_text().strip().endswith(f":{port}"):
                current.unlink()


def test_two_node_cluster_through_address(two_node_cluster, tmp_path):
    result = run_suite(tmp_path, 100, "--address", two_node_cluster, "--save-freq", "50")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert_complete(tmp_path, 100)
    nodes = {
        (run_dir(tmp_path, algo, seed) / "suite_attempt1.log").read_text().split("node ")[1].split()[0]
        for algo in ALGOS
        for seed in SEEDS
    }
    assert len(nodes) == 2  # both nodes ran runs (1 CPU each, 4 runs submitted at once)


def test_display_counts_from_where_runs_resume(capsys):
    """The overall bar starts at the runs already done and a resumed run's bar at its checkpoint: rates and ETAs
    count this invocation's work only."""
    from sb3_hpg.suite.runner import build_grid

    grid = build_grid(["td3"], [ENV_ID], [0, 1, 2], {})
    runs = {spec.name: RunState(spec) for spec in grid}
    done, resumed, fresh = runs.values()
    done.state, done.steps = "skipped", 1000
    resumed.state, fresh.state = "running", "running"
    display = _Display(len(runs), quiet=False)
    try:
        display.refresh(runs, 1000)
        assert display.bar.initial == 1 and display.bar.n == 1
        assert display.lines[resumed.spec.name].initial == 0  # started, nothing reported yet
        resumed.steps, resumed.start_steps, fresh.steps = 820, 800, 30
        display.refresh(runs, 1000)
        line = display.lines[resumed.spec.name]
        assert (line.initial, line.n) == (800, 820)
        assert display.lines[fresh.spec.name].initial == 0
        resumed.state = "done"
        display.refresh(runs, 1000)
        assert resumed.spec.name not in display.lines and display.bar.n == 2
    finally:
        display.close()


def test_bad_input_messages(tmp_path, capsys):
    base = ["suite", "-f", str(tmp_path), "--seeds", "0"]
    cases = [
        (["--algos", "hpg_td4", "--envs", ENV_ID], "unknown algorithm 'hpg_td4'"),
        (["--algos", "td3", "--envs", "MountainCar4D-v0"], "not a registered gymnasium env id"),
        (["--algos", "td3", "--task-set", "paper-dmc"], "unknown task set 'paper-dmc'"),
        (["--algos", "td3", "--envs", ENV_ID, "--address", "127.0.0.1:1"], "no Ray cluster reachable"),
        (["--algos", "td3", "--envs", ENV_ID, "--env", ENV_ID], "--env is set by the suite"),
    ]
    assert main(["suite", "-h"]) == 0
    assert "--max-retries" in capsys.readouterr().out
    for args, message in cases:
        assert main([*base, *args]) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(SuiteError, match="shared path"):
        check_shared_folder(tmp_path, "token")
    (tmp_path / TOKEN_FILE).parent.mkdir(exist_ok=True)
    (tmp_path / TOKEN_FILE).write_text("token")
    check_shared_folder(tmp_path, "token")


def test_paper_task_set():
    import gymnasium as gym

    import hpg_envs  # noqa: F401
    from sb3_hpg.suite.tasks import task_set

    tasks = task_set("paper-dmc-pixels")
    assert len(tasks) == 17 and len(task_set("paper-dmc-pixels-aggregate")) == 15
    assert all(task in gym.registry for task in tasks)
    for algo_file in (REPO / "zoo_hyperparams").glob("*.yml"):
        text = algo_file.read_text()
        assert all(f"\n{task}:" in text for task in tasks), algo_file


def test_variants_and_algo_params_unit():
    from sb3_hpg.suite.runner import build_grid, merge_params, parse_algo_params, parse_algos

    assert merge_params(["-n", "5"], ()) == ["-n", "5"]
    assert merge_params(["-params", "a:1", "b:2", "-n", "5"], ("b:3",)) == ["-n", "5", "-params", "a:1", "b:2", "b:3"]
    assert merge_params(["--hyperparams", "a:1"], ("c:'x'",)) == ["-params", "a:1", "c:'x'"]
    assert parse_algos(["td3", "fast=td3"]) == [("td3", "td3"), ("fast", "td3")]
    for tokens, message in [(["td3", "td3"], "given twice"), (["a/b=td3"], "LABEL=ALGO"), (["x="], "LABEL=ALGO")]:
        with pytest.raises(SuiteError, match=message):
            parse_algos(tokens)
    assert parse_algo_params([["fast", "a:1"], ["fast", "b:2"]], ["td3", "fast"]) == {"fast": ("a:1", "b:2")}
    with pytest.raises(SuiteError, match="not one of --algos"):
        parse_algo_params([["sac", "a:1"]], ["td3"])
    with pytest.raises(SuiteError, match="not KEY:VALUE"):
        parse_algo_params([["td3", "learning_rate"]], ["td3"])
    grid = build_grid(["td3", "fast=td3"], [ENV_ID], [0, 1], {"fast": ("learning_rate:0.002",)})
    # seed by seed: both algorithms on seed 0 before either on seed 1
    assert [spec.name for spec in grid] == [f"{a}/{ENV_ID}/seed{s}" for s in (0, 1) for a in ("td3", "fast")]
    assert grid[1].algo == "td3" and grid[1].run_dir(Path("/r")) == Path(f"/r/fast/{ENV_ID}_1")
    assert grid[1].train_args(["-params", "batch_size:8"]) == ["-params", "batch_size:8", "learning_rate:0.002"]
    assert grid[0].train_args(["-params", "batch_size:8"]) == ["-params", "batch_size:8"]


def test_algo_params_bad_input(tmp_path, capsys):
    base = ["suite", "-f", str(tmp_path), "--seeds", "0", "--envs", ENV_ID]
    cases = [
        (["--algos", "td3", "sac", "--algo-params", "sac", "mixed_precision:'bf16'"], "Unknown sac hyper-parameter"),
        (["--algos", "td3", "--algo-params", "hpg_td3", "mixed_precision:'bf16'"], "not one of --algos"),
        (["--algos", "td3", "td3"], "given twice"),
        (["--algos", "sac=td3"], "another algorithm's name"),
    ]
    for args, message in cases:
        assert main([*base, *args]) == 2
        assert message in capsys.readouterr().err


def test_variant_runs_in_its_own_folder_with_its_params(tmp_path):
    command = [
        sys.executable, "-m", "sb3_hpg.zoo", "suite", "--algos", "td3", "td3_fast=td3",
        "--algo-params", "td3_fast", "learning_rate:0.002", "--envs", ENV_ID, "--seeds", "0", "-f", str(tmp_path),
        "-n", "60", "--num-cpus", "2", "--no-progress", *tiny_train_flags(30),
    ]  # fmt: skip
    # local mode starts its own Ray, whatever cluster the environment names (here a dead one)
    env = {**suite_env(), "RAY_ADDRESS": "127.0.0.1:1"}
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "2 of 2 runs done, 0 failed" in result.stdout
    rates = {}
    for label in ("td3", "td3_fast"):
        config = yaml.load((run_dir(tmp_path, label, 0) / ENV_ID / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
        rates[label] = dict(config)["learning_rate"]
        assert dict(config)["batch_size"] == 8  # the shared -params still apply
    assert rates == {"td3": 0.0001, "td3_fast": 0.002}
    out = tmp_path / "report"
    assert main(["report", "-f", str(tmp_path), "--out", str(out), "--reps", "50"]) == 0
    assert json.loads((out / "metrics.json").read_text())["algos"] == ["td3", "td3_fast"]


def test_gpus_per_run_is_a_ray_resource(tmp_path):
    """
    ``--gpus-per-run`` reserves Ray GPUs: with one (logical) GPU offered and one per run, two runs on two free CPUs
    go one after the other, each told its GPU (``CUDA_VISIBLE_DEVICES``). No CUDA here: torch falls back to the CPU.
    """
    command = suite_command(tmp_path, 60, "--num-cpus", "2", "--num-gpus", "1", "--gpus-per-run", "1")
    command[command.index("--algos") + 1 : command.index("--envs")] = ["td3"]
    result = subprocess.run(command, capture_output=True, text=True, env=suite_env(), timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    spans = []
    for seed in SEEDS:
        log = (run_dir(tmp_path, "td3", seed) / "suite_attempt1.log").read_text()
        assert "gpus [0] CUDA_VISIBLE_DEVICES=0" in log.splitlines()[0]
        started = float(log.split("# started ")[1].split()[0])
        ended = float(log.split("# ended ")[1].split()[0])
        spans.append((started, ended))
    first, second = sorted(spans)
    assert first[1] <= second[0], f"runs overlapped on one GPU: {spans}"


def _fake_train_run(folder: Path, algo: str = "td3", seed: int = 42) -> Path:
    """A folder as ``sb3-hpg train`` leaves it (rl-zoo3's first run id, ``<env>_1``): model, evaluations, args.yml."""
    path = folder / algo / f"{ENV_ID}_1"
    (path / ENV_ID).mkdir(parents=True)
    (path / f"{ENV_ID}.zip").write_bytes(b"a model")
    np.savez(path / "evaluations.npz", timesteps=[50, 100], results=np.ones((2, 1)), ep_lengths=np.ones((2, 1)))
    (path / ENV_ID / "args.yml").write_text(
        f"!!python/object/apply:collections.OrderedDict\n- - - algo\n    - {algo}\n  - - seed\n    - {seed}\n"
    )
    return path


def _files(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_suite_never_writes_into_a_folder_of_another_run(tmp_path, capsys):
    """Seed 0 is rl-zoo3's run <env>_1: a `sb3-hpg train` run there is refused, named, and left as it was."""
    train_run = _fake_train_run(tmp_path)
    before = _files(train_run)
    base = [
        "suite",
        "--algos",
        "td3",
        "--envs",
        ENV_ID,
        "--seeds",
        "0",
        "-f",
        str(tmp_path),
        "-n",
        "50",
        "--no-progress",
    ]
    assert main([*base, *TINY_TRAIN]) == 2
    error = capsys.readouterr().err
    assert f"{train_run} holds a run of another command (args.yml: algo td3, seed 42)" in error, error
    assert "Use another -f, a variant label" in error
    assert _files(train_run) == before
    assert not (tmp_path / ".sb3_hpg_suite" / "token").exists()


def test_resuming_with_other_settings_is_refused(tmp_path, capsys):
    """A run folder of the suite records its identity: another yaml entry or other train flags are refused."""
    from sb3_hpg.suite.runner import build_grid, check_run_folders, yaml_entry
    from sb3_hpg.suite.state import IDENTITY_FILE, run_identity

    grid = build_grid(["td3"], [ENV_ID], [0], {})
    flags = ["-n", "100", *TINY_TRAIN]
    identities, notes = check_run_folders(grid, tmp_path, flags)  # nothing there yet
    assert notes == [] and identities[grid[0].name]["train_args"] == TINY_TRAIN  # -n is not part of it
    path = grid[0].run_dir(tmp_path)
    path.mkdir(parents=True)
    (path / IDENTITY_FILE).write_text(json.dumps(identities[grid[0].name]))
    check_run_folders(grid, tmp_path, ["-n", "300", *TINY_TRAIN])  # another -n: the same run, trained further
    with pytest.raises(SuiteError, match=r"started with other settings: train flags .*learning_starts:10.*now"):
        check_run_folders(grid, tmp_path, [*flags, "-params", "learning_starts:20"])
    # the same hyper-parameters in another order are the same run; another value of one of them is not
    params = ["-params", "batch_size:8", "gamma:0.9", "tau:0.01"]
    (path / IDENTITY_FILE).write_text(json.dumps({**identities[grid[0].name], "train_args": [*TINY_TRAIN, *params]}))
    check_run_folders(grid, tmp_path, [*flags, "-params", "tau:0.01", "batch_size:8", "gamma:0.9"])
    with pytest.raises(SuiteError, match=r"started with other settings: train flags .*gamma:0.9.*now"):
        check_run_folders(grid, tmp_path, [*flags, "-params", "tau:0.01", "batch_size:8", "gamma:0.8"])
    with pytest.raises(SuiteError, match=r"started with other settings"):
        check_run_folders(grid, tmp_path, [*flags, "-params", "tau:0.01", "batch_size:8"])
    (path / IDENTITY_FILE).write_text(json.dumps(identities[grid[0].name]))
    entry = yaml_entry("td3", ENV_ID, [])
    other = {**entry, "entry": {**entry["entry"], "learning_rate": 0.5}}
    recorded = run_identity("td3", "td3", ENV_ID, 0, TINY_TRAIN, other)
    (path / IDENTITY_FILE).write_text(json.dumps(recorded))
    with pytest.raises(SuiteError, match=r"yaml entry changed \(learning_rate: 0.5 -> "):
        check_run_folders(grid, tmp_path, flags)
    assert main(["suite", "--algos", "td3", "--envs", ENV_ID, "--seeds", "0", "-f", str(tmp_path), *flags]) == 2
    error = capsys.readouterr().err
    assert "1 run folder(s) of this grid hold other runs" in error and "started with other settings" in error
    # a folder of an earlier suite version (its files, no identity): taken as this run, and said so
    (path / IDENTITY_FILE).unlink()
    (path / "suite_attempt1.log").write_text("# an earlier suite\n")
    _, notes = check_run_folders(grid, tmp_path, flags)
    assert len(notes) == 1 and "an earlier suite version" in notes[0]


def test_one_driver_per_results_folder(tmp_path, capsys):
    """A second driver on a folder is refused (it corrupted runs), and a failing one leaves the token alone."""
    from sb3_hpg.suite.runner import acquire_driver_lock

    base = ["suite", "--algos", "td3", "--envs", ENV_ID, "--seeds", "0", "-f", str(tmp_path), "-n", "50"]
    (tmp_path / TOKEN_FILE).parent.mkdir(parents=True)
    (tmp_path / TOKEN_FILE).write_text("the running grid's token")
    assert main([*base, "--address", "127.0.0.1:1"]) == 2  # fails by itself: the running grid's token stays
    assert "no Ray cluster reachable" in capsys.readouterr().err
    assert (tmp_path / TOKEN_FILE).read_text() == "the running grid's token"
    lock = acquire_driver_lock(tmp_path)
    try:
        assert main([*base, *TINY_TRAIN]) == 2
        error = capsys.readouterr().err
        assert f"is in use by another sb3-hpg suite (pid {os.getpid()} on host {socket.gethostname()}" in error
        assert "one driver per results folder" in error
        assert (tmp_path / TOKEN_FILE).read_text() == "the running grid's token"
        assert not (tmp_path / "td3").exists()
    finally:
        lock.release()


def test_steps_and_folder_checked_before_anything(tmp_path, capsys):
    base = ["suite", "--algos", "td3", "--envs", ENV_ID, "--seeds", "0"]
    for n in ("0", "-5"):
        assert main([*base, "-f", str(tmp_path), "-n", n]) == 2
        assert f"-n {n}: the steps per run must be > 0" in capsys.readouterr().err
    a_file = tmp_path / "results"
    a_file.write_text("")
    assert main([*base, "-f", str(a_file), "-n", "50"]) == 2
    assert "not a folder (a file of that name exists)" in capsys.readouterr().err
    assert main([*base, "-f", str(a_file / "below"), "-n", "50"]) == 2
    assert "cannot create the results folder" in capsys.readouterr().err


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            with contextlib.suppress(OSError, ValueError, IndexError):
                ppid = int(Path(f"/proc/{name}/stat").read_text().rsplit(")", 1)[1].split()[1])
                children.setdefault(ppid, []).append(int(name))
    found, stack = set(), [pid]
    while stack:
        for child in children.get(stack.pop(), []):
            if child not in found:
                found.add(child)
                stack.append(child)
    return found


def test_killed_driver_leaves_no_ray_processes(tmp_path):
    """SIGKILL of the driver: its local Ray's processes (GCS, raylet, agents, workers) go within seconds."""
    command = suite_command(tmp_path, 5000, "--num-cpus", "1")
    command[command.index("--algos") + 1 : command.index("--envs")] = ["td3"]
    command[command.index("--seeds") + 1 : command.index("-f")] = ["0"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=suite_env())
    log = run_dir(tmp_path, "td3", 0) / "suite_attempt1.log"
    try:
        deadline = time.time() + 300
        while not (log.is_file() and "[sb3-hpg suite] " in log.read_text()):
            assert process.poll() is None and time.time() < deadline
            time.sleep(0.2)
        ray_processes = _descendants(process.pid)
        assert len(ray_processes) >= 3, ray_processes  # GCS, raylet, a worker, its training ...
        process.kill()
        process.wait(timeout=30)
        deadline = time.time() + 20
        while time.time() < deadline and any(_alive(pid) for pid in ray_processes):
            time.sleep(0.5)
        left = sorted(pid for pid in ray_processes if _alive(pid))
        assert not left, [Path(f"/proc/{pid}/cmdline").read_bytes()[:120] for pid in left if _alive(pid)]
    finally:
        if process.poll() is None:
            process.kill()
    # the lock died with the driver: the next invocation takes the folder (and resumes nothing: no checkpoint)
    from sb3_hpg.suite.runner import acquire_driver_lock

    acquire_driver_lock(tmp_path).release()


def test_a_local_ray_that_times_out_is_started_again(monkeypatch, capsys):
    """Ray waits a fixed 30 s for its raylet; on an overloaded machine the suite starts it again, then gives up."""
    import ray

    from sb3_hpg.suite.runner import init_local_ray

    calls = []

    def fake_init(**kwargs):
        calls.append(kwargs)
        if len(calls) < 3:
            raise Exception("The current node timed out during startup. This could happen ...")

    monkeypatch.setattr(ray, "init", fake_init)
    monkeypatch.setattr(ray, "shutdown", lambda: None)
    init_local_ray(2, None, attempts=3)
    assert len(calls) == 3 and calls[0]["address"] == "local" and calls[0]["num_cpus"] == 2
    assert capsys.readouterr().out.count("did not start (The current node timed out during startup") == 2
    calls.clear()
    with pytest.raises(SuiteError, match=r"did not start in 2 tries \(The current node timed out"):
        init_local_ray(2, None, attempts=2)


def test_stop_request_sets_a_flag_then_stops() -> None:
    """The driver's first Ctrl-C / SIGTERM only sets a flag (read by its loop, never raised inside Ray); a second one
    stops at once."""
    from sb3_hpg.suite.runner import _Stop, _StopRequest

    stop = _StopRequest()
    assert not stop
    stop(signal.SIGINT, None)
    assert stop and stop.signal == "SIGINT"
    with pytest.raises(_Stop):
        stop(signal.SIGTERM, None)


def test_a_suite_without_eval_freq_evaluates_and_leaves_no_ray_token(tmp_path: Path) -> None:
    """Ray 2.61 writes a new token to ~/.ray/auth_token when it starts a local instance, and leaves it there."""
    home = tmp_path / "home"
    home.mkdir()
    env = {**suite_env(), "HOME": str(home)}
    env.pop("RAY_AUTH_TOKEN", None)
    command = [sys.executable, "-m", "sb3_hpg.zoo", "suite", "--algos", "td3", "--envs", ENV_ID, "-n", "40"]
    command += ["-f", str(tmp_path / "runs"), "--num-cpus", "1", "--no-progress", "--eval-episodes", "1"]
    command += ["--env-kwargs", "max_episode_steps:10", "-params", "learning_starts:10"]
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "the runs of 40 steps evaluate every 4 steps (10 evaluations of 1 episode;" in result.stdout
    evaluations = np.load(tmp_path / "runs" / "td3" / f"{ENV_ID}_1" / "evaluations.npz")
    np.testing.assert_array_equal(evaluations["timesteps"], np.arange(4, 41, 4))
    assert "successes" in evaluations.files  # 3D Mountain Car reports info["is_success"]
    assert not (home / ".ray").exists() and "auth_token" not in result.stdout + result.stderr
