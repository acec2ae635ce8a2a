"""
SB3's own tests with our classes (slow, ~10 min on 2 cores): the SAC/TD3 cases of SB3's ``test_save_load.py``,
``test_cnn.py``, ``test_predict.py``, ``test_run.py``, ``test_deterministic.py`` and ``test_train_eval_mode.py``,
from the source distribution of the installed SB3, with ``SAC`` / ``TD3`` rebound to ``HomomorphicSAC`` /
``HomomorphicTD3`` (``tests/sb3_suite/``; the exceptions, strict xfails with their reasons, are listed in
``docs/guide/sb3_compatibility.rst``, "SB3's own tests with these classes"). Needs the sdist: downloaded once
with pip, or ``SB3_SDIST=path``.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

RUNNER = Path(__file__).parent / "sb3_suite" / "run_sb3_tests.py"


@pytest.mark.slow
def test_sb3_tests_pass_with_our_classes(tmp_path: Path) -> None:
    report = tmp_path / "counts.json"
    result = subprocess.run(
        [sys.executable, str(RUNNER), "--json", str(report), "--", "-q"], capture_output=True, text=True
    )
    if result.returncode == 3:
        pytest.skip(result.stderr.strip())
    counts = json.loads(report.read_text())
    assert result.returncode == 0 and counts["failed"] == counts["errors"] == 0, result.stdout[-6000:]
    # every selected case ran: passed, skipped by SB3 itself (CUDA, gSDE with TD3) or a listed exception
    assert counts["passed"] >= 65 and counts["xfailed"] <= 6, counts
