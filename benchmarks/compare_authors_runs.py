"""
Run-level agreement with the authors' own agents (issue 46, item 0): our runs of one arm (``sb3-hpg suite`` folders
of ``learning_curves.py --table authors``) beside the authors' agent trained by ``authors_runs.py`` on the same env
and seeds, per seed and as distributions (median, range): final return, the return averaged over the evaluations,
the share of saturated evaluation action components (|a| > 0.99) and the final width of g's image.

- Ours: returns from the run's ``evaluations.npz``; saturation from ``--episodes`` deterministic episodes of the
  final model (``<label>/<env>_<seed + 1>/<env>.zip``, run here); g's width as the mean of the last 5
  ``train/g_image_width`` values (replay batches, every 100 updates).
- Theirs: the record of ``authors_runs.py`` (its final evaluation's saturation; g's width on 256 states drawn from
  the run's visited states, i.e. the replay's distribution).

    python benchmarks/compare_authors_runs.py --name pilot_cartpole_authors --label hpg_td3 --agent hpg \\
        --env DMC-cartpole-swingup-v0 --seeds 900 901 902 903

Writes ``results/<name>/authors_comparison_<label>.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from ablation_evidence import final_scalars, load_arm

BENCHMARKS = Path(__file__).resolve().parent
SATURATED = 0.99


def our_saturation(model_path: Path, env_id: str, episodes: int, seed: int) -> float:
    """Share of saturated action components over ``episodes`` deterministic episodes of a saved model."""
    import sb3_hpg
    from sb3_hpg.common.off_policy import saved_algorithm

    algorithm, _ = saved_algorithm(model_path)
    if algorithm is None or not hasattr(sb3_hpg, algorithm):
        raise SystemExit(f"{model_path}: not a save of this package's algorithms ({algorithm!r})")
    model = getattr(sb3_hpg, algorithm).load(model_path, device="cpu")
    env = gym.make(env_id)
    actions = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            actions.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    return float((np.abs(np.stack(actions)) > SATURATED).mean())


def summary(values: list[float | None]) -> str:
    present = [value for value in values if value is not None]
    if not present:
        return "-"
    return f"{np.median(present):.3g} [{min(present):.3g}, {max(present):.3g}]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", required=True, help="runs/<name> (ours) and results/run_records/<name> (theirs)")
    parser.add_argument("--label", default="hpg_td3", help="our arm's label in the suite folder")
    parser.add_argument("--agent", default="hpg", help="authors_runs.py --agent")
    parser.add_argument("--env", default="DMC-cartpole-swingup-v0")
    parser.add_argument("--seeds", nargs="+", type=int, required=True)
    parser.add_argument("--episodes", type=int, default=10, help="episodes for our final models' saturation")
    args = parser.parse_args(argv)
    import hpg_envs  # noqa: F401

    ours_runs = load_arm(BENCHMARKS / "runs" / args.name / args.label, args.env)
    records = BENCHMARKS / "results" / "run_records" / args.name / f"authors_{args.agent}"
    rows: list[dict[str, Any]] = []
    for seed in args.seeds:
        row: dict[str, Any] = {"seed": seed}
        run = ours_runs.get(seed)
        if run is not None and run["finished"]:
            model = run["folder"] / f"{args.env}.zip"
            scalars = final_scalars(run["folder"], ["train/g_image_width"])
            row["ours"] = dict(
                final_return=float(run["returns"][-1]),
                mean_return=float(np.mean(run["returns"])),
                returns=[round(float(r), 1) for r in run["returns"]],
                saturated=our_saturation(model, args.env, args.episodes, seed) if model.exists() else None,
                g_image_width=scalars.get("train/g_image_width"),
                minutes=run["minutes"],
            )
        record_path = records / f"{args.env}_seed{seed}.json"
        if record_path.exists():
            record = json.loads(record_path.read_text())
            evaluations = record["evaluations"]
            returns = [e["mean_return"] for e in evaluations]
            row["theirs"] = dict(
                final_return=returns[-1],
                mean_return=float(np.mean(returns)),
                returns=[round(r, 1) for r in returns],
                saturated=evaluations[-1]["saturated_action_fraction"],
                g_image_width=evaluations[-1]["g_image_width"],
                stored_actions_outside_box=evaluations[-1]["stored_actions_outside_box"],
                minutes=record["minutes"],
            )
        rows.append(row)
    metrics = ("final_return", "mean_return", "saturated", "g_image_width")
    lines = [
        f"# {args.label} (ours) beside the authors' `{args.agent}` on {args.env}, seeds {args.seeds}",
        "",
        "Pilot seeds: a description of the two codes' runs, not evidence. Median [min, max] over the seeds each side"
        " finished.",
        "",
        "| side | runs | " + " | ".join(metrics) + " |",
        "|---|---|" + "---|" * len(metrics),
    ]
    for side in ("ours", "theirs"):
        done = [row[side] for row in rows if side in row]
        cells = [summary([run[metric] for run in done]) for metric in metrics]
        lines.append(f"| {side} | {len(done)} | " + " | ".join(cells) + " |")
    lines += ["", "| seed | side | returns at each evaluation | saturated | g width |", "|---|---|---|---|---|"]
    for row in rows:
        for side in ("ours", "theirs"):
            if side in row:
                run = row[side]
                width = "-" if run["g_image_width"] is None else f"{run['g_image_width']:.3f}"
                saturated = "-" if run["saturated"] is None else f"{run['saturated']:.2f}"
                lines.append(f"| {row['seed']} | {side} | {run['returns']} | {saturated} | {width} |")
    out = BENCHMARKS / "results" / args.name
    out.mkdir(parents=True, exist_ok=True)
    (out / f"authors_comparison_{args.label}.json").write_text(json.dumps(dict(args=vars(args), rows=rows), indent=1))
    (out / f"authors_comparison_{args.label}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
