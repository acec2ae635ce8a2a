"""
Learning curves of DHPG against its SB3 baselines on the same task, seeds, steps and shared settings.

    python benchmarks/learning_curves.py --env DMC-cartpole-swingup-v0 --algos hpg_td3 td3 --seeds 0 1 2 --steps 30000
    python benchmarks/learning_curves.py --env MountainCar3D-v0 --algos hpg_sac hpg_sac_abstract sac --seeds 0 1 2 3 4

Runs go two at a time (one torch thread each). Writes ``benchmarks/results/<name>.json`` (every evaluation of
every run) and ``<name>.png`` (mean and 95% bootstrap CI over seeds), prints the final returns with the
IQM over seeds and its 95% CI (rliable).

For new comparisons use ``sb3-hpg suite`` (rl-zoo3 runs as Ray tasks, resumable, on one machine or a cluster) and
``sb3-hpg report`` (rliable metrics and figures of its folder): see README, "Comparisons: suite and report". This
script stays for the result files in ``benchmarks/results`` made with it.
"""

import argparse
import json
import multiprocessing as mp
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import RESULTS, machine

MODELS = Path(__file__).resolve().parent / "models"

# Shared settings of every algorithm (state observations, short CPU budgets): one place, so that the
# comparison differs only by the algorithm.
SHARED: dict[str, Any] = dict(learning_rate=3e-4, batch_size=256, gamma=0.99, tau=0.01, n_steps=3, learning_starts=1000)
NET = dict(net_arch=[256, 256])
# Names used by earlier result files (their runs predate the abstract critic's gradient into f and g: add "_det"
# to rerun them as they were).
LEGACY_NAMES = {
    "hpg_sac_own_alpha": "hpg_sac_ownalpha",
    "hpg_sac_alpha_lr01": "hpg_sac_alphalr01",
    "hpg_sac_hpg_only": "hpg_sac_hpgonly",
}


def algo_spec(
    name: str, steps: int, true_homomorphism: dict | None = None
) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """
    (class name, constructor kwargs, policy kwargs) of a named algorithm configuration.

    HomomorphicSAC names are ``hpg_sac`` followed by ``_``-separated tokens: ``sep`` (``abstract_policy="separate"``)
    or ``push`` (``"pushforward"``), ``w<weight>`` (lifting weight), ``det`` (``detach_abstract_critic_inputs=True``,
    the authors' detached abstract critic; ``grad`` sets ``False``), ``spread`` (``action_spread_coef=1``), ``abstract`` (``lift_to="abstract"``),
    ``hpgonly``, ``ownalpha``, ``alphalr01``, ``collapse``, ``true``. HomomorphicTD3: ``hpg_td3`` with ``det``,
    ``grad`` or ``spread``. An option no token names keeps the package default (recorded in each run's ``constructor_kwargs``).
    """
    noise_steps = max(steps // 2, 1)
    name = LEGACY_NAMES.get(name, name)
    tokens = name.split("_")[2:] if name.startswith(("hpg_td3", "hpg_sac")) else []
    detach = {"det": True, "grad": False}
    if name in ("td3", "sac") and tokens:
        raise ValueError(f"unknown algorithm configuration {name!r}")
    if name.startswith("hpg_td3") or name == "td3":
        kwargs = dict(SHARED, policy_delay=2, target_noise_clip=0.3)
        if name == "td3":
            return "TD3", dict(kwargs, action_noise=("linear", noise_steps)), dict(NET)
        for token in tokens:
            if token in detach:
                kwargs["detach_abstract_critic_inputs"] = detach[token]
            elif token == "spread":
                kwargs["action_spread_coef"] = 1.0
            else:
                raise ValueError(f"unknown HomomorphicTD3 token {token!r} in {name!r}")
        return "HomomorphicTD3", dict(kwargs, exploration_noise_steps=noise_steps), dict(NET)
    if name.startswith("hpg_sac") or name == "sac":
        kwargs = dict(SHARED, ent_coef="auto_0.01", target_update_interval=2)
        if name == "sac":
            return "SAC", kwargs, dict(NET)  # a copy: SB3 writes use_sde into the policy_kwargs it is given
        # The temperature learns at the learning rate, as in SB3's SAC (not the authors' 0.1), so that the acting
        # policies differ only by the DHPG parts; the actors update every 2 critic updates (paper), SB3's SAC every one.
        kwargs.update(policy_delay=2, ent_coef_learning_rate=None)
        policy_kwargs = dict(NET)
        for token in tokens:
            if token == "sep":
                kwargs["abstract_policy"] = "separate"
            elif token == "push":
                kwargs["abstract_policy"] = "pushforward"
            elif token in detach:
                kwargs["detach_abstract_critic_inputs"] = detach[token]
            elif token == "spread":  # the anti-collapse term of g, weight 1
                kwargs["action_spread_coef"] = 1.0
            elif token.startswith("w") and token[1:].replace(".", "", 1).isdigit():
                kwargs["lifting_coef"] = float(token[1:])
            elif token == "abstract":  # the authors' released form: lifting moves pi_bar only
                kwargs["lift_to"] = "abstract"
            elif token in ("hpgonly", "hpg_only"):  # the acting policy learns through the abstract side only
                kwargs["hpg_update"] = "hpg_only"
            elif token == "ownalpha":  # the abstract policy has its own learned temperature
                kwargs["abstract_ent_coef"] = "auto_0.01"
            elif token == "alphalr01":  # the temperature at HomomorphicSAC's default learning rate (authors': 0.1)
                kwargs["ent_coef_learning_rate"] = 0.1
            elif token == "collapse":  # 1-d abstract action (3D mountain car "action collapse")
                policy_kwargs["abstract_action_dim"] = 1
            elif token == "true":  # "DHPG + true (f, g)"
                if true_homomorphism is None:
                    raise ValueError("the 'true' token needs --true-homomorphism")
                policy_kwargs["true_homomorphism"] = true_homomorphism
            else:
                raise ValueError(f"unknown HomomorphicSAC token {token!r} in {name!r}")
        return "HomomorphicSAC", kwargs, policy_kwargs
    raise ValueError(f"unknown algorithm configuration {name!r}")


def make_noise(spec: str | None, action_shape: tuple[int, ...]):
    """``"ou:<sigma>"`` (Ornstein-Uhlenbeck) or ``"normal:<sigma>"`` extra action noise, or None."""
    if not spec:
        return None
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kind, sigma = spec.split(":")
    cls = {"ou": OrnsteinUhlenbeckActionNoise, "normal": NormalActionNoise}[kind]
    return cls(np.zeros(action_shape), float(sigma) * np.ones(action_shape))


def run(job: tuple) -> dict[str, Any]:
    env_id, algo, seed, steps, eval_freq, eval_episodes, sac_noise, true_homomorphism, hidden, train_freq, save_dir = (
        job
    )
    import torch as th

    th.set_num_threads(1)
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env

    import hpg_envs  # noqa: F401
    import sb3_hpg
    from sb3_hpg import LinearNormalActionNoise

    class_name, kwargs, policy_kwargs = algo_spec(algo, steps, true_homomorphism)
    kwargs["train_freq"] = train_freq
    if hidden:  # every MLP of every algorithm (actor, critic, and f, g, tau_bar, R_bar, Q_bar, pi_bar)
        policy_kwargs = dict(policy_kwargs, net_arch=list(hidden))
        if class_name.startswith("Homomorphic"):
            policy_kwargs["homomorphism_net_arch"] = list(hidden)
    cls = getattr(sb3_hpg, class_name, None) or getattr(sb3, class_name)
    env = make_vec_env(env_id, n_envs=1, seed=seed)
    eval_env = make_vec_env(env_id, n_envs=1, seed=seed + 10_000)
    if isinstance(kwargs.get("action_noise"), tuple):
        kwargs["action_noise"] = LinearNormalActionNoise(
            np.zeros(env.action_space.shape), 1.0, 0.1, kwargs["action_noise"][1]
        )
    elif class_name in ("SAC", "HomomorphicSAC"):
        kwargs["action_noise"] = make_noise(sac_noise, env.action_space.shape)
    model = cls("MlpPolicy", env, seed=seed, policy_kwargs=policy_kwargs, **kwargs)
    start = time.time()
    train_logs: list[dict[str, float]] = []  # the DHPG models' latest train/ values at each evaluation

    class RecordTrainLogs(BaseCallback):
        def _on_step(self) -> bool:
            train_logs.append(dict(getattr(self.model, "last_train_logs", {})))
            return True

    with tempfile.TemporaryDirectory() as log_path:  # EvalCallback keeps its history only with a log_path
        callback = EvalCallback(
            eval_env,
            eval_freq=eval_freq,
            n_eval_episodes=eval_episodes,
            deterministic=True,
            log_path=log_path,
            verbose=0,
            callback_after_eval=RecordTrainLogs(),
        )
        model.learn(steps, callback=callback)
    if save_dir:  # the final model, e.g. for benchmarks/symmetry_error.py
        Path(save_dir).mkdir(parents=True, exist_ok=True)
        model.save(Path(save_dir) / f"{algo}_seed{seed}.zip")
    logged = {k: float(v) for k, v in model.logger.name_to_value.items() if k.startswith("train/")}
    logged.update({f"train/{k}": v for k, v in getattr(model, "last_train_logs", {}).items()})
    return dict(
        env=env_id,
        algo=algo,
        seed=seed,
        timesteps=[int(t) for t in callback.evaluations_timesteps],
        returns=[float(np.mean(r)) for r in callback.evaluations_results],
        seconds=time.time() - start,
        algorithm=class_name,
        constructor_kwargs={k: repr(v) for k, v in kwargs.items()},
        policy_kwargs={
            k: repr(v)
            for k, v in model.policy._get_constructor_parameters().items()
            if k.endswith("net_arch") or k.startswith("abstract") or k == "true_homomorphism"
        },
        last_train_logs=logged,
        train_logs_at_evaluations=train_logs,
    )


def iqm_with_ci(values: np.ndarray) -> tuple[float, float, float]:
    """IQM over seeds and its 95% stratified-bootstrap CI (rliable), for one task."""
    from rliable import library as rly
    from rliable import metrics

    scores = {"x": values.reshape(-1, 1)}
    point, interval = rly.get_interval_estimates(scores, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=2000)
    return float(point["x"][0]), float(interval["x"][0][0]), float(interval["x"][1][0])


def plot(runs: list[dict[str, Any]], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for algo in dict.fromkeys(r["algo"] for r in runs):
        curves = [r for r in runs if r["algo"] == algo]
        length = min(len(r["returns"]) for r in curves)
        steps = np.array(curves[0]["timesteps"][:length])
        returns = np.array([r["returns"][:length] for r in curves])
        mean = returns.mean(axis=0)
        rng = np.random.default_rng(0)
        boot = np.stack([returns[rng.integers(0, len(returns), len(returns))].mean(axis=0) for _ in range(1000)])
        low, high = np.percentile(boot, [2.5, 97.5], axis=0)
        ax.plot(steps, mean, label=f"{algo} ({len(curves)} seeds)")
        ax.fill_between(steps, low, high, alpha=0.2)
    ax.set(xlabel="agent steps", ylabel="evaluation return", title=title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="DMC-cartpole-swingup-v0")
    parser.add_argument("--algos", nargs="+", default=["hpg_td3", "td3"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--eval-freq", type=int, default=2_500)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--name", default=None, help="result file stem (default: learning_<env>_<algos>)")
    parser.add_argument(
        "--hidden", nargs="+", type=int, default=None, help="hidden sizes of every MLP (default 256 256)"
    )
    parser.add_argument("--train-freq", type=int, default=1, help="env steps per gradient step (every algorithm)")
    parser.add_argument("--resume", action="store_true", help="keep the finished runs of <name>.partial.json")
    parser.add_argument(
        "--save-models",
        action="store_true",
        help="save each final model to benchmarks/models/<name>/<algo>_seed<k>.zip",
    )
    parser.add_argument("--sac-noise", default=None, help='extra action noise of the SAC family, e.g. "ou:0.75"')
    parser.add_argument(
        "--true-homomorphism", default=None, help='JSON, e.g. \'{"state_indices": [0, 2], "action_indices": [0]}\''
    )
    args = parser.parse_args()
    name = args.name or f"learning_{args.env}_{'_'.join(args.algos)}"

    true_homomorphism = json.loads(args.true_homomorphism) if args.true_homomorphism else None
    jobs = [
        (
            args.env,
            algo,
            seed,
            args.steps,
            args.eval_freq,
            args.eval_episodes,
            args.sac_noise,
            true_homomorphism,
            args.hidden,
            args.train_freq,
            str(MODELS / name) if args.save_models else None,
        )
        for algo in args.algos  # every seed of the first configuration first: a stopped batch has whole comparisons
        for seed in args.seeds
    ]
    # Every finished run is appended to <name>.partial.json at once, so a long batch that is stopped keeps its
    # finished runs; --resume skips the runs found there.
    RESULTS.mkdir(parents=True, exist_ok=True)
    partial = RESULTS / f"{name}.partial.json"
    runs = json.loads(partial.read_text()) if args.resume and partial.exists() else []
    done = {(r["algo"], r["seed"]) for r in runs}
    jobs = [job for job in jobs if (job[1], job[2]) not in done]
    print(f"{len(jobs)} runs of {args.steps} steps on {args.env}, {args.workers} at a time ({len(done)} resumed)")
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for result in pool.imap_unordered(run, jobs):
            runs.append(result)
            partial.write_text(json.dumps(runs, indent=1))
            print(
                f"  {result['algo']:>18} seed {result['seed']}: final {result['returns'][-1]:8.1f} "
                f"(best {max(result['returns']):8.1f}) in {result['seconds'] / 60:.1f} min",
                flush=True,
            )
    # this batch's configurations first, in the order asked; a resumed file may hold runs of other configurations
    # too: they are kept in the file, after these, but left out of the summary and the plot
    order = {algo: i for i, algo in enumerate(args.algos)}
    runs.sort(key=lambda r: (order.get(r["algo"], len(order)), r["algo"], r["seed"]))
    summary = {}
    print(f"\n{'algo':>18} {'final mean':>11} {'IQM':>8} {'95% CI':>18}")
    for algo in args.algos:
        finals = np.array([r["returns"][-1] for r in runs if r["algo"] == algo])
        iqm, low, high = iqm_with_ci(finals)
        summary[algo] = dict(final_returns=finals.tolist(), final_mean=float(finals.mean()), iqm=iqm, ci95=[low, high])
        print(f"{algo:>18} {finals.mean():>11.1f} {iqm:>8.1f} [{low:7.1f}, {high:7.1f}]")
    data = dict(machine=machine(), args=vars(args), shared_settings=SHARED, summary=summary, runs=runs)
    (RESULTS / f"{name}.json").write_text(json.dumps(data, indent=2))
    batch = [r for r in runs if r["algo"] in order]
    plot(batch, f"{args.env}: {args.steps} steps, seeds {args.seeds}", RESULTS / f"{name}.png")
    print(f"\nwritten {RESULTS / (name + '.json')} and {RESULTS / (name + '.png')}")
    partial.unlink()


if __name__ == "__main__":
    main()
