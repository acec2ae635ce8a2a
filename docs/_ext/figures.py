"""
The cost figures the README and the documentation quote, computed from the measurements in ``benchmarks/results``
so that no page can drift from them: Sphinx pages use them as substitutions (``|pixel_hours_100k_fp32|``, set in
``conf.py``'s ``rst_epilog``), and ``tests/test_docs.py`` checks that the README quotes the same strings.

    python docs/_ext/figures.py      # prints every figure, its value and its source
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: figure -> (results file, section, arm, what was measured)
SOURCES: dict[str, tuple[str, str, str, str]] = {
    "fp32": (
        "benchmarks/results/fps_cpu_channels_last_zen3.json",
        "standard",
        "HomomorphicTD3",
        "HomomorphicTD3 end to end on cartpole swingup pixels, fp32, 2-core AMD EPYC Zen 3 (AVX2)",
    ),
    "bf16": (
        "benchmarks/results/fps_cpu.json",
        "standard",
        "HomomorphicTD3 bf16",
        "HomomorphicTD3 end to end, bf16, 2-core AMD EPYC with AMX (bf16 instructions)",
    ),
}
FRAMES_100K = 200_000  # 100k agent steps at action repeat 2
FRAMES_500K = 1_000_000  # the paper's 500k agent steps (1M frames)


@cache
def figures() -> dict[str, str]:
    """Every quoted figure, as the text the pages print."""
    out: dict[str, str] = {}
    for precision, (path, section, arm, _) in SOURCES.items():
        fps = json.loads((ROOT / path).read_text())[section][arm]["frames_per_second"]
        out[f"pixel_fps_{precision}"] = f"{fps:.2f}"
        out[f"pixel_hours_100k_{precision}"] = f"{FRAMES_100K / fps / 3600:.0f}"
        out[f"pixel_hours_500k_{precision}"] = f"{FRAMES_500K / fps / 3600:.0f}"
    return out


def rst_substitutions() -> str:
    """``rst_epilog`` lines defining every figure as a substitution."""
    return "\n".join(f".. |{name}| replace:: {value}" for name, value in figures().items())


#: the strings the README must contain (its text quotes the figures as written here)
def readme_quotes() -> list[str]:
    f = figures()
    return [
        f"~{f['pixel_hours_100k_fp32']} h on 2 AMD EPYC cores in fp32 (measured: {f['pixel_fps_fp32']} frames/s)",
        f'~{f["pixel_hours_100k_bf16"]} h with `mixed_precision="bf16"`',
        f"(measured: {f['pixel_fps_bf16']} frames/s;",
        f"~{f['pixel_hours_500k_fp32']} h per pixel run on 2 CPU cores in fp32",
    ]


if __name__ == "__main__":
    for name, value in figures().items():
        print(f"{name:26s} {value}")
    for precision, (path, _, arm, what) in SOURCES.items():
        print(f"{precision}: {what} ({path}, {arm!r})")
