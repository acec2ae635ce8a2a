"""benchmarks/check_cuda.py, the GPU correctness check: its per-algorithm checks pass on the CPU at the tiniest size."""

import json
import sys
from pathlib import Path

import pytest
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import check_cuda

from sb3_hpg.common import precision

CHECKS = ["trains", "losses_finite", "weights_moved", "load_cpu", "predict_cpu", "resume_cpu"]


@pytest.fixture(autouse=True)
def one_torch_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def test_check_algorithm_passes_on_the_cpu(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("DEVICE", "cpu")
    rows = check_cuda.check_algorithm("DrQV2", steps=24, learning_starts=16, workdir=tmp_path, resume_steps=2)
    assert [row["check"] for row in rows] == [f"DrQV2 fp32 {name}" for name in CHECKS]
    assert all(row["status"] == "PASS" for row in rows), rows
    assert (tmp_path / "DrQV2_fp32_cpu.zip").is_file()
    assert rows[4]["max_abs"] == 0.0  # the same weights on the same device: the same actions


def test_bf16_is_skipped_with_its_reason_where_the_cpu_has_none(monkeypatch) -> None:
    monkeypatch.setattr(precision, "cpu_flags", lambda: set())
    (row,) = check_cuda.check_algorithm("DrQV2", "cpu", "bf16", steps=24, learning_starts=16)
    assert (
        row["status"] == "SKIP"
        and "bf16 unsupported on cpu" in row["detail"]
        and "detected bf16 flags" in row["detail"]
    )


def test_main_fails_on_a_failed_check_and_writes_its_json(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(check_cuda, "RESULTS", tmp_path / "results")
    monkeypatch.setenv("OUT", str(tmp_path))
    rows = {"DrQV2": "PASS", "DBC": "FAIL"}
    monkeypatch.setattr(
        check_cuda, "check_algorithm", lambda name, *a, **k: [check_cuda.check(f"{name} fp32 trains", rows[name])]
    )
    argv = ["--device", "cpu", "--algos", "DrQV2", "DBC", "--precisions", "fp32", "--skip-reference", "--smoke"]
    assert check_cuda.main(argv) == 1
    data = json.loads((tmp_path / "gpu_check_cpu_smoke.json").read_text())
    assert data["finished"] and not data["ok"] and data["counts"] == dict(PASS=1, FAIL=1, SKIP=1)
    rows["DBC"] = "PASS"
    assert check_cuda.main(argv) == 0


def test_a_missing_reference_checkout_is_a_failure() -> None:
    row = check_cuda.check_drqv2_reference("cpu", None, "smoke", "unused.json", timeout=1)
    assert row["status"] == "FAIL" and "checkout" in row["detail"]
