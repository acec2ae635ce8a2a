"""
The command lines of README.md and the docs pages (``sb3-hpg train`` / ``suite`` / ``report``) as a user runs them:

- quick: every such command parses, its grid and hyper-parameters pass the suite's checks, and every run it makes
  evaluates before its last step (the suite chooses a frequency when ``--eval-freq`` is not given: rl-zoo3's every
  25,000 steps gave a ``-n 20000`` grid no evaluation, and the report nothing to read);
- ``-m slow``: the README's suite + report example end to end at a tiny size (its step counts scaled down, every
  other flag as written), in a fresh folder, through ``python -m sb3_hpg.zoo`` as a user runs ``sb3-hpg``.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray")

from sb3_hpg.suite.report import build_parser
from sb3_hpg.suite.runner import (
    _check_configs,
    build_grid,
    parse_algo_params,
    parse_algos,
    parse_args,
    run_length,
    with_default_evaluation,
)
from sb3_hpg.suite.tasks import task_set
from sb3_hpg.zoo.cli import evaluation_note
from sb3_hpg.zoo.helpers import ZOO_EVAL_FREQ, peek_flag

ROOT = Path(__file__).resolve().parents[1]
PAGES = (ROOT / "README.md", ROOT / "docs" / "cli.rst", ROOT / "docs" / "guide" / "quickstart.rst")
PAGES += (ROOT / "docs" / "experiments.rst",)


def bash_blocks(path: Path) -> list[str]:
    """The bash examples of a Markdown or reST page."""
    text = path.read_text()
    if path.suffix == ".md":
        return re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M)
    blocks, lines = [], text.splitlines()
    for number, line in enumerate(lines):
        match = re.match(r"^(\s*)\.\. code-block:: bash\s*$", line)
        if match:
            body = []
            for following in lines[number + 1 :]:
                if following.strip() and len(following) - len(following.lstrip()) <= len(match.group(1)):
                    break
                body.append(following)
            blocks.append("\n".join(body))
    return blocks


def commands(path: Path, command: str) -> list[list[str]]:
    """The ``sb3-hpg COMMAND`` lines of a page's bash examples, as argument lists (optional ``[...]`` parts out)."""
    found = []
    for block in bash_blocks(path):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\[[^\]]*\]", " ", line.strip())
            if line.startswith(f"sb3-hpg {command} "):
                found.append(shlex.split(line, comments=True)[2:])
    return found


def test_the_pages_hold_commands() -> None:
    assert commands(ROOT / "README.md", "suite") and commands(ROOT / "README.md", "report")
    assert commands(ROOT / "docs" / "cli.rst", "suite") and commands(
        ROOT / "docs" / "guide" / "quickstart.rst", "train"
    )


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_suite_command_of_the_docs_evaluates_its_runs(page: Path) -> None:
    for argv in commands(page, "suite"):
        args, train_args = parse_args(argv)
        envs = list(task_set(args.task_set)) if args.task_set else list(args.envs)
        labels = [label for label, _ in parse_algos(args.algos)]
        grid = build_grid(args.algos, envs, args.seeds, parse_algo_params(args.algo_params, labels))
        _check_configs(grid, train_args)
        grid, notes = with_default_evaluation(grid, train_args)
        assert not any(note.startswith("warning") for note in notes), (argv, notes)
        for spec in grid:
            run_args = spec.train_args(train_args)
            freq = int(peek_flag(run_args, "--eval-freq") or ZOO_EVAL_FREQ)
            n = run_length(spec, train_args)
            assert n is not None and 0 < freq <= n, f"{page.name}: {' '.join(argv)}: {spec.name} evaluates every {freq}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_train_and_report_command_of_the_docs_parses(page: Path) -> None:
    for argv in commands(page, "train"):
        assert evaluation_note(argv) is None, f"{page.name}: {' '.join(argv)}: no evaluation before its last step"
    for argv in commands(page, "report"):
        build_parser().parse_args(argv)


def scaled(argv: list[str], factor: int) -> list[str]:
    """``argv`` with every step count (``-n``, ``--eval-freq``, ``--save-freq``) divided by ``factor``."""
    out = list(argv)
    for i, arg in enumerate(out[:-1]):
        if arg in ("-n", "--n-timesteps", "--eval-freq", "--save-freq"):
            out[i + 1] = str(max(int(out[i + 1]) // factor, 1))
    return out


def sb3_hpg(argv: list[str], cwd: Path, home: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "RAY_USAGE_STATS_ENABLED": "0", "HOME": str(home)}
    paths = [str(ROOT), str(ROOT / "envs"), env.get("PYTHONPATH", "")]
    env["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
    return subprocess.run(
        [sys.executable, "-m", "sb3_hpg.zoo", *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=1800
    )


@pytest.mark.slow
def test_the_readme_suite_and_report_run_end_to_end(tmp_path: Path) -> None:
    """The README's grid (3 arms x 3 seeds) at ~300 steps per run instead of 20000: the suite evaluates every run
    (no --eval-freq in the README), the report compares DHPG with its exact ablation first and counts the goal's
    successes (3D Mountain Car reports them), and no Ray token is left in the user's home."""
    suite, report = commands(ROOT / "README.md", "suite")[0], commands(ROOT / "README.md", "report")[0]
    tiny = scaled(suite, int(peek_flag(suite, "-n")) // 300)
    n = int(peek_flag(tiny, "-n"))
    home = tmp_path / "home"
    home.mkdir()
    result = sb3_hpg(["suite", *tiny, "--no-progress"], tmp_path, home)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert f"no --eval-freq given: the runs of {n} steps evaluate every {n // 10} steps" in result.stdout
    result = sb3_hpg(["report", *report, "--reps", "200"], tmp_path, home)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    out = tmp_path / report[report.index("--out") + 1]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == n // 10 * 10 and set(metrics["runs"].values()) == {3}
    assert next(iter(metrics["improvement"])) == "hpg_sac,hpg_sac_ablation"
    assert metrics["improvement"]["hpg_sac,hpg_sac_ablation"]["kind"] == "exact ablation"
    assert set(metrics["successes"]) == {"hpg_sac", "hpg_sac_ablation", "sac"}
    text = (out / "report.md").read_text()
    assert "## Successes" in text and "**Few runs**" in text
    assert not (home / ".ray").exists()
