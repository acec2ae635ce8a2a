"""
The main job: a short, real training run of DHPG on an embedded default task, printing its result and
writing a plot.

    python -m sb3_hpg.demo                     # HomomorphicTD3 on DMC cartpole swingup (states)
    python -m sb3_hpg.demo --algo hpg_sac --env DMC-pendulum-swingup-v0 --steps 20000
"""

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_hpg import HomomorphicSAC, HomomorphicTD3

ALGOS = {"hpg_td3": HomomorphicTD3, "hpg_sac": HomomorphicSAC}


class EvalAndHomomorphismCallback(BaseCallback):
    """
    Every ``eval_freq`` steps: the mean return of ``n_eval_episodes`` deterministic episodes, and the
    homomorphism diagnostics the model logged last (value-equivalence error, lax/transition/reward losses).
    """

    KEYS = ("value_equivalence_error", "lax_bisimulation_loss", "transition_loss", "reward_loss", "critic_loss")

    def __init__(self, eval_env, eval_freq: int, n_eval_episodes: int) -> None:
        super().__init__()
        self.eval_env, self.eval_freq, self.n_eval_episodes = eval_env, eval_freq, n_eval_episodes
        self.history: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq == 0:
            mean_return, std_return = evaluate_policy(
                self.model, self.eval_env, self.n_eval_episodes, deterministic=True
            )
            row = {
                "timesteps": float(self.num_timesteps),
                "mean_return": float(mean_return),
                "std_return": float(std_return),
            }
            for key in self.KEYS:
                value = self.model.logger.name_to_value.get(f"train/{key}")
                if value is not None:
                    row[key] = float(value)
            self.history.append(row)
            self.logger.record("eval/mean_reward", mean_return)
        return True


def random_policy_return(env, n_episodes: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    returns = []
    for _ in range(n_episodes):
        env.reset()
        done, total = False, 0.0
        while not done:
            action = rng.uniform(-1, 1, size=(env.num_envs, *env.action_space.shape)).astype(np.float32)
            _, reward, dones, _ = env.step(action)
            total += float(reward[0])
            done = bool(dones[0])
        returns.append(total)
    return float(np.mean(returns))


def plot(history: list[dict[str, float]], random_return: float, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [row["timesteps"] for row in history]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    mean = np.array([row["mean_return"] for row in history])
    std = np.array([row["std_return"] for row in history])
    axes[0].plot(steps, mean, marker="o", label="DHPG (deterministic eval)")
    axes[0].fill_between(steps, mean - std, mean + std, alpha=0.2)
    axes[0].axhline(random_return, color="gray", linestyle="--", label="uniform random policy")
    axes[0].set(xlabel="agent steps", ylabel="episode return", title=title)
    axes[0].legend()
    for key in ("value_equivalence_error", "lax_bisimulation_loss", "reward_loss"):
        values = [row.get(key, np.nan) for row in history]
        axes[1].plot(steps, values, marker=".", label=key)
    axes[1].set(xlabel="agent steps", yscale="log", title="homomorphism diagnostics (last logged values)")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=sorted(ALGOS), default="hpg_td3")
    parser.add_argument("--env", default="DMC-cartpole-swingup-v0", help="a gymnasium id (hpg_envs ids are registered)")
    parser.add_argument("--steps", type=int, default=10_000, help="agent steps of training")
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--learning-starts", type=int, default=1000, help="uniformly random steps before learning")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="demo_results", help="folder for the plot and the JSON results")
    args = parser.parse_args(argv)

    import hpg_envs  # noqa: F401  (registers the DMC / Rotate / 3D mountain car ids)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = make_vec_env(args.env, n_envs=1, seed=args.seed)
    eval_env = make_vec_env(args.env, n_envs=1, seed=args.seed + 1000)
    # A short CPU run: smaller warm-up and exploration schedule than the paper's 1M-frame budget.
    kwargs = dict(learning_starts=args.learning_starts, learning_rate=3e-4, seed=args.seed, verbose=0)
    if args.algo == "hpg_td3":
        kwargs.update(exploration_noise_steps=args.steps // 2)
    model = ALGOS[args.algo]("MlpPolicy", env, **kwargs)
    callback = EvalAndHomomorphismCallback(eval_env, args.eval_freq, args.eval_episodes)
    random_return = random_policy_return(eval_env, args.eval_episodes, args.seed)
    print(
        f"{args.algo} on {args.env}: {args.steps} steps, seed {args.seed} (uniform random policy: {random_return:.1f})"
    )
    start = time.time()
    model.learn(args.steps, callback=callback, progress_bar=True)
    elapsed = time.time() - start

    print(f"\n{'steps':>8} {'return':>10} {'value-equiv. err':>17} {'lax loss':>10}")
    for row in callback.history:
        print(
            f"{int(row['timesteps']):>8} {row['mean_return']:>10.1f} {row.get('value_equivalence_error', np.nan):>17.3f}"
            f" {row.get('lax_bisimulation_loss', np.nan):>10.4f}"
        )
    final = callback.history[-1]["mean_return"] if callback.history else float("nan")
    result = dict(
        algo=args.algo,
        env=args.env,
        steps=args.steps,
        seed=args.seed,
        seconds=elapsed,
        random_return=random_return,
        final_return=final,
        history=callback.history,
    )
    (out / "results.json").write_text(json.dumps(result, indent=2))
    plot_path = out / "learning_curve.png"
    plot(callback.history, random_return, f"{args.algo} on {args.env}", plot_path)
    model.save(out / "model.zip")
    print(
        f"\nfinal return {final:.1f} vs random {random_return:.1f} after {args.steps} steps in {elapsed / 60:.1f} min; "
        f"plot: {os.fspath(plot_path)}, results: {os.fspath(out / 'results.json')}, model: {os.fspath(out / 'model.zip')}"
    )
    return result


if __name__ == "__main__":
    main()
