"""
The main job: a short, real training run of DHPG on an embedded default task, beside its exact ablation on the
same seed, printing what it saw and writing its figures, through the package's one runner and plotting path
(``sb3-hpg suite``, ``sb3-hpg report``, ``sb3-hpg visualize``).

    python -m sb3_hpg.demo                     # HomomorphicTD3 and its ablation on DMC cartpole swingup, 10k steps
    python -m sb3_hpg.demo --no-ablation       # DHPG alone
    python -m sb3_hpg.demo --algo hpg_sac --env DMC-pendulum-swingup-v0 --steps 20000

Output: everything goes to ``--out`` (default ``demo_results/`` in the current folder): ``results.json``, the
report (``report/``), the figures of the abstraction (``abstraction/``) and the runs (``runs/``).

The runs are rl-zoo3 trainings of the zoo file's hyper-parameters for the env (``zoo_hyperparams/``) with a short
CPU budget's overrides (learning rate 3e-4, 1000 random steps, buffer = the run, HomomorphicTD3's exploration noise
decaying over half the run): DHPG (``--algo``) and, with ``--with-ablation`` (the default), its exact ablation
(``abstract_side=False``: the same algorithm, hyper-parameters and seed without the abstract side), as a suite of
two runs side by side on a local Ray (one CPU each; ``<out>/runs``: rl-zoo3's layout, the models,
``evaluations.npz``, the logs with SB3's tables, a checkpoint every 2000 steps; an earlier run there is deleted
unless ``--resume``, which continues an interrupted one). Ray runs without its dashboard, its token in this process
only, and is shut down at the end. Then:

- the evaluation returns of each run against a uniformly random policy's, with the value-equivalence error
  (``train/value_equivalence_error``) and the width of g's image (``train/g_image_width``: how much the abstract
  action g(s, a) changes with the action; out of 2, near 0 means g ignores the action) logged by DHPG, printed as a
  table with their meaning, and written to ``<out>/results.json``;
- one seed decides nothing: the demo shows the two runs, not a verdict (the README's ``sb3-hpg suite`` compares
  arms over seeds);
- ``<out>/report/``: ``sb3-hpg report`` of the runs (``per_task_curves.png`` is the learning curve; P(DHPG >
  ablation) of one seed each);
- ``<out>/abstraction/``: ``sb3-hpg visualize`` of the trained DHPG model (PCA of s and f(s) coloured by Q and
  Q-bar, latent trajectories under constant actions, value-equivalence error over training).
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

ALGOS = ("hpg_sac", "hpg_td3")
#: ``train/g_image_width`` below this fraction of its maximum (2): g has (nearly) collapsed onto one abstract action
COLLAPSED_WIDTH = 0.2
WIDTH_KEY = "train/g_image_width"


def random_policy_return(env_id: str, n_episodes: int, seed: int) -> float:
    """Mean return of ``n_episodes`` episodes of uniformly random actions."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    returns = []
    for episode in range(n_episodes):
        env.reset(seed=seed + episode)
        done, total = False, 0.0
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return float(np.mean(returns))


def ablation_label(algo: str) -> str:
    return f"{algo}_ablation"


def suite_flags(args: argparse.Namespace, folder: Path) -> list[str]:
    """The ``sb3-hpg suite`` flags of the demo's runs (DHPG, and its exact ablation with ``--with-ablation``)."""
    params = [f"learning_rate:{3e-4}", f"learning_starts:{args.learning_starts}", f"buffer_size:{max(args.steps, 1)}"]
    if args.algo == "hpg_td3":
        params.append(f"exploration_noise_steps:{max(args.steps // 2, 1)}")
    algos = [args.algo]
    if args.with_ablation:
        algos.append(f"{ablation_label(args.algo)}={args.algo}")
    ablation = ["--algo-params", ablation_label(args.algo), "abstract_side:False"] if args.with_ablation else []
    return [
        "--algos", *algos, "--envs", args.env, "--seeds", str(args.seed), "-f", str(folder), "-n", str(args.steps),
        "--num-cpus", str(len(algos)), "--save-freq", "2000", "--eval-freq", str(args.eval_freq),
        "--eval-episodes", str(args.eval_episodes), "--log-interval", "1", *ablation, "-params", *params,
    ]  # fmt: skip


def history_of(run_dir: Path, logged: dict[str, tuple[np.ndarray, np.ndarray]]) -> list[dict]:
    """Each evaluation of a run (mean and SD of its returns) with the last value of each ``logged`` curve before it."""
    evaluations = np.load(run_dir / "evaluations.npz")
    history = []
    for step, episode_returns in zip(evaluations["timesteps"], evaluations["results"], strict=True):
        row = dict(
            timesteps=int(step), mean_return=float(np.mean(episode_returns)), std_return=float(np.std(episode_returns))
        )
        for name, (steps, values) in logged.items():
            before = steps <= step
            if before.any():  # the last value logged at or before the evaluation
                row[name] = float(values[before][-1])
        history.append(row)
    return history


def health_lines(width: float | None, error: float | None) -> list[str]:
    """What the final ``g_image_width`` and value-equivalence error say, a line each."""
    lines = []
    if width is None:
        lines.append("g_image_width: not logged (too few updates for a diagnostic)")
    else:
        state = (
            "g has (nearly) collapsed: it maps every action to almost the same abstract action"
            if width < COLLAPSED_WIDTH
            else "g keeps the actions apart"
        )
        lines.append(
            f"g_image_width {width:.3f} of 2 (how far g(s, a) moves as a spans [-1, 1]; near 0 means g ignores the "
            f"action, 2 is the identity's width): {state}"
        )
    if error is not None:
        lines.append(
            f"value-equivalence error {error:.3f} (mean |Q - Q_bar| / range of Q on a batch; 0: the abstract critic "
            "reproduces Q)"
            + ("; with g collapsed it says little: Q_bar can match Q without using the action" if width is not None
               and width < COLLAPSED_WIDTH else "")
        )  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Output goes to --out (default ./demo_results): results.json, report/, abstraction/, runs/.",
    )
    parser.add_argument("--algo", choices=ALGOS, default="hpg_td3")
    parser.add_argument("--env", default="DMC-cartpole-swingup-v0", help="an env id with an entry in the zoo files")
    parser.add_argument("--steps", type=int, default=10_000, help="agent steps of training")
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--learning-starts", type=int, default=1000, help="uniformly random steps before learning")
    parser.add_argument("--seed", type=int, default=0)
    ablation = parser.add_mutually_exclusive_group()
    ablation.add_argument(
        "--with-ablation",
        dest="with_ablation",
        action="store_true",
        default=True,
        help="train the exact ablation (abstract_side=False) beside DHPG on the same seed, on a second CPU (default)",
    )
    ablation.add_argument("--no-ablation", dest="with_ablation", action="store_false", help="DHPG alone")
    parser.add_argument(
        "--out",
        default="demo_results",
        help="output folder: results.json, report/, abstraction/ (figures), runs/ (models, logs); default "
        "./demo_results",
    )
    parser.add_argument("--resume", action="store_true", help="continue an earlier run in --out (default: start anew)")
    args = parser.parse_args(argv)

    import hpg_envs  # noqa: F401  (registers the DMC / Rotate / 3D mountain car ids)
    from sb3_hpg.suite import report, visualize
    from sb3_hpg.suite.runner import RunSpec, run_suite

    out = Path(args.out)
    folder = out / "runs"
    if not args.resume:
        shutil.rmtree(folder, ignore_errors=True)
    random_return = random_policy_return(args.env, args.eval_episodes, args.seed + 1000)
    arms = [args.algo, *([ablation_label(args.algo)] if args.with_ablation else [])]
    print(
        f"{' and '.join(arms)} on {args.env}: {args.steps} steps, seed {args.seed} (uniform random policy: "
        f"{random_return:.1f}); output in {out}"
    )
    start = time.time()
    if run_suite(suite_flags(args, folder)) != 0:
        raise RuntimeError(f"the training run failed: see the log in {folder} (sb3-hpg suite's message above)")
    elapsed = time.time() - start
    run_dir = RunSpec(args.algo, args.env, args.seed).run_dir(folder)
    ablation_dir = RunSpec(args.algo, args.env, args.seed, label=ablation_label(args.algo)).run_dir(folder)

    logged = {
        "value_equivalence_error": visualize.value_equivalence_curve(run_dir)[:2],
        "g_image_width": visualize.logged_curve(run_dir, WIDTH_KEY)[:2],
    }
    history = history_of(run_dir, logged)
    ablation_history = history_of(ablation_dir, {}) if args.with_ablation else []
    ablation_returns = {row["timesteps"]: row["mean_return"] for row in ablation_history}
    header = f"\n{'steps':>8} {'DHPG return':>12}"
    header += f" {'ablation':>10}" if args.with_ablation else ""
    print(header + f" {'value-equiv. err':>17} {'g image width':>14}")
    for row in history:
        line = f"{row['timesteps']:>8} {row['mean_return']:>12.1f}"
        if args.with_ablation:
            line += f" {ablation_returns.get(row['timesteps'], np.nan):>10.1f}"
        line += f" {row.get('value_equivalence_error', np.nan):>17.3f} {row.get('g_image_width', np.nan):>14.3f}"
        print(line)

    final = history[-1]["mean_return"] if history else float("nan")
    widths = logged["g_image_width"][1]
    errors = logged["value_equivalence_error"][1]
    width = float(widths[-1]) if len(widths) else None
    error = float(errors[-1]) if len(errors) else None
    health = health_lines(width, error)
    print("\nThe homomorphism at the end of training:")
    for line in health:
        print(f"  {line}")

    report_dir = out / "report"
    report.main(["-f", str(folder), "--out", str(report_dir), "--reps", "200"])
    visualize.visualize(run_dir, out / "abstraction", steps=500, trajectory_length=50)
    result = dict(
        algo=args.algo,
        env=args.env,
        steps=args.steps,
        seed=args.seed,
        seconds=elapsed,
        random_return=random_return,
        final_return=final,
        g_image_width=width,
        value_equivalence_error=error,
        health=health,
        history=history,
        run=str(run_dir),
    )
    if args.with_ablation:
        ablation_final = ablation_history[-1]["mean_return"] if ablation_history else float("nan")
        result["ablation"] = dict(final_return=ablation_final, history=ablation_history, run=str(ablation_dir))
        print(
            f"\nDHPG {final:.1f} against its exact ablation {ablation_final:.1f} (abstract_side=False, the same "
            f"seed {args.seed}). One seed decides nothing: two seeds of the same arm often differ by more; compare "
            "arms over 5 or more seeds with sb3-hpg suite and sb3-hpg report (README)."
        )
    (out / "results.json").write_text(json.dumps(result, indent=2))
    print(
        f"\nfinal return {final:.1f} vs random {random_return:.1f} after {args.steps} steps in {elapsed / 60:.1f} min\n"
        f"learning curve: {report_dir / 'per_task_curves.png'}; the abstraction: {out / 'abstraction'}; "
        f"results: {out / 'results.json'}; models and logs: {folder}"
    )
    return result


if __name__ == "__main__":
    main()
