"""Helpers shared by the benchmark scripts (machine description, result files)."""

import contextlib
import json
import os
import platform
import subprocess
from pathlib import Path

import torch as th

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict[str, str | int]:
    """CPU model, cores, memory, torch version and threads of this machine."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory_gib = 0.0
    try:
        pages = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        memory_gib = round(pages / 2**30, 1)
    except (ValueError, OSError):
        pass
    commit = ""
    with contextlib.suppress(OSError):
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
    return dict(
        cpu=cpu,
        cores=os.cpu_count() or 0,
        memory_gib=memory_gib,
        torch=th.__version__,
        torch_threads=th.get_num_threads(),
        python=platform.python_version(),
        commit=commit,
    )


def write_json(name: str, data: dict) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / name
    path.write_text(json.dumps(data, indent=2))
    return path
