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
    """CPU model (with its bf16 / AVX-512 flags), cores, memory, torch version and threads of this machine."""
    cpu = platform.processor() or "unknown"
    flags: list[str] = []
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and cpu in ("unknown", platform.processor()):
                cpu = line.split(":", 1)[1].strip()
            if line.startswith("flags") and not flags:
                flags = sorted(
                    f for f in line.split(":", 1)[1].split() if "bf16" in f or f.startswith(("amx", "avx512f"))
                )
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
        cpu_flags=" ".join(flags),
        cuda=th.cuda.get_device_name(0) if th.cuda.is_available() else "",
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
