"""
Keep the small records of a suite grid's runs in the repository: what ``ablation_evidence.py`` and ``sb3-hpg report``
read, without the models, checkpoints and replay buffers, so the tables can be made again after the machine that ran
them is gone.

For every run folder ``<grid>/<algo>/<env>_<seed + 1>/`` it copies ``evaluations.npz``, the monitor files, the suite's
markers and logs (``suite_done.json``, ``suite_run.json``, ``suite_attempt*.log``: a resumed run is known by its second
attempt's log), the run's ``config.yml`` / ``args.yml`` / ``command.txt`` and its tensorboard event files, keeping the layout, so
``--runs LABEL=<records>/<algo>`` reads the same as ``--runs LABEL=<grid>/<algo>``::

    python benchmarks/keep_run_records.py benchmarks/runs/dmc_reacher_evidence \\
        benchmarks/results/run_records/dmc_reacher_evidence

Only finished runs are kept unless ``--unfinished``; a record already there is replaced.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

PATTERNS = (
    "evaluations.npz",
    "*.monitor.csv",
    "suite_done.json",
    "suite_run.json",
    "suite_attempt*.log",
    "*/config.yml",
    "*/args.yml",
    "*/command.txt",
    "tb/**/events.out.tfevents.*",
)


def keep_records(grid: Path, out: Path, unfinished: bool = False) -> list[Path]:
    """
    Copy the records of the runs of ``grid`` into ``out`` (same relative layout).

    :param grid: a suite folder (``-f``): ``<algo>/<env>_<seed + 1>/`` run folders
    :param out: where the records go
    :param unfinished: also the runs without a ``suite_done.json``
    :return: the run folders kept, relative to ``grid``
    """
    grid, out = Path(grid), Path(out)
    if not grid.is_dir():
        raise SystemExit(f"{grid}: no such suite folder")
    kept = []
    for evaluations in sorted(grid.glob("*/*/evaluations.npz")):
        run = evaluations.parent
        if not unfinished and not (run / "suite_done.json").is_file():
            continue
        relative = run.relative_to(grid)
        target = out / relative
        shutil.rmtree(target, ignore_errors=True)
        for pattern in PATTERNS:
            for path in run.glob(pattern):
                if path.is_file():
                    destination = target / path.relative_to(run)
                    destination.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(path, destination)
        kept.append(relative)
    return kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("grid", type=Path, help="the suite folder (sb3-hpg suite -f)")
    parser.add_argument("out", type=Path, help="where the records go")
    parser.add_argument("--unfinished", action="store_true", help="also runs without suite_done.json")
    args = parser.parse_args()
    kept = keep_records(args.grid, args.out, args.unfinished)
    size = sum(path.stat().st_size for path in args.out.rglob("*") if path.is_file())
    print(f"kept the records of {len(kept)} runs in {args.out} ({size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
