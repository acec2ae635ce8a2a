"""
The decisive grid's pilot against its acceptance rules (``plans/decisive_grid_plan.md``, "Pilot"): per task and
ablation arm, each pilot seed's final return, return averaged over the evaluations and whether it reached the goal
(3D Mountain Car: final return > 0), and the plan's verdict for the setting — accepted, rejected (try the next
budget) or not decided yet (seeds missing). Only the ablation arms decide; DHPG arms are listed for item 0 only.

    python benchmarks/pilot_summary.py            # -> results/pilot_summary.md

Reads the suite folders under ``benchmarks/runs/`` or, where they are gone, the kept records under
``results/run_records/``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from ablation_evidence import load_arm

BENCHMARKS = Path(__file__).resolve().parent
SEEDS = (900, 901, 902, 903)
RANDOM_CARTPOLE = 30.0  # a random policy's return on cartpole swingup (~27-32 measured; the plan's "~30")
#: (task, env id, grid folder, ablation arms, DHPG arms)
TASKS = (
    ("cartpole swingup, authors' table, 20k", "DMC-cartpole-swingup-v0", "pilot_cartpole_authors",
     ("hpg_td3_ablation", "hpg_sac_ablation"), ("hpg_td3",)),
    ("3D Mountain Car, authors' table + OU 0.5, 20k", "MountainCar3D-v0", "pilot_mc3d_authors_ou05",
     ("hpg_td3_ablation", "hpg_sac_ablation"), ()),
)  # fmt: skip


def arm_runs(grid: str, arm: str, env_id: str) -> dict[int, dict]:
    for root in (BENCHMARKS / "runs", BENCHMARKS / "results" / "run_records"):
        runs = {seed: run for seed, run in load_arm(root / grid / arm, env_id).items() if run["finished"]}
        if runs:
            return runs
    return {}


def verdict(env_id: str, runs: dict[int, dict]) -> str:
    """The plan's acceptance rule for one ablation arm on the pilot seeds."""
    if len([seed for seed in SEEDS if seed in runs]) < len(SEEDS):
        return f"not decided ({len(runs)} of {len(SEEDS)} seeds)"
    finals = np.array([runs[seed]["returns"][-1] for seed in SEEDS])
    if env_id.startswith("MountainCar3D"):
        successes = int((finals > 0).sum())
        if 1 <= successes <= 3:
            return f"accepted ({successes} of 4 at the goal)"
        if successes == 4:
            last3 = np.mean([np.mean(runs[seed]["returns"][-3:]) for seed in SEEDS])
            rising = np.mean(finals) - last3 > 10
            return (
                f"{'accepted' if rising else 'rejected'} (4 of 4 at the goal, curve {'rising' if rising else 'flat'})"
            )
        return "rejected (0 of 4 at the goal): next budget"
    median = float(np.median(finals))
    ok = 3 * RANDOM_CARTPOLE <= median < 800
    return (
        f"{'accepted' if ok else 'rejected'} (median final {median:.0f}; needs >= {3 * RANDOM_CARTPOLE:.0f} and < 800)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=BENCHMARKS / "results" / "pilot_summary.md")
    args = parser.parse_args(argv)
    lines = ["# The decisive grid's pilot (seeds 900-903; pilot, not evidence)", ""]
    for task, env_id, grid, ablations, dhpg in TASKS:
        lines += [
            f"## {task}",
            "",
            "| arm | seed | final return | averaged return | at the goal |",
            "|---|---|---|---|---|",
        ]
        verdicts = []
        for arm in (*ablations, *dhpg):
            runs = arm_runs(grid, arm, env_id)
            for seed in SEEDS:
                if seed in runs:
                    returns = runs[seed]["returns"]
                    goal = "yes" if returns[-1] > 0 else "no"
                    goal = goal if env_id.startswith("MountainCar3D") else "-"
                    lines.append(f"| {arm} | {seed} | {returns[-1]:.1f} | {np.mean(returns):.1f} | {goal} |")
                else:
                    lines.append(f"| {arm} | {seed} | not run | | |")
            if arm in ablations:
                verdicts.append(f"- {arm}: {verdict(env_id, runs)}")
        lines += ["", *verdicts, ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
