"""
Learning curves of DHPG against its SB3 baselines on the same task, seeds, steps and shared settings: named
configurations of the algorithms, run by ``sb3-hpg suite`` and reported by ``sb3-hpg report``.

    python benchmarks/learning_curves.py --env DMC-cartpole-swingup-v0 --algos hpg_td3 td3 --seeds 0 1 2 --steps 30000
    python benchmarks/learning_curves.py --env MountainCar3D-v0 --algos hpg_sac_sep_w1 hpg_sac_push_grad sac \\
        --seeds 0 1 2 3 4 --steps 20000 --hidden 64 64 --train-freq 2 --sac-noise ou:0.75 --name final_mountain_car_3d
    python benchmarks/learning_curves.py --table states --env DMC-cartpole-swingup-v0 --train-freq 2 --steps 20000 \
        --algos hpg_sac_sep_w1_grad hpg_sac_sep_w1_grad_ablation sac --seeds 200 201 --name dmc_states_evidence

This script only translates configuration names into a suite grid (``--algos LABEL=ALGO`` with ``--algo-params``)
on top of shared settings for short CPU budgets (``SHARED``: every algorithm the same learning rate, batch, warm-up,
n-step return, network sizes; or, with ``--table states``, each family at the package's state defaults and SB3's
algorithms at their own settings, ``STATES_TABLES``), then runs

- ``sb3-hpg suite`` in ``benchmarks/runs/<name>/`` (rl-zoo3's layout; runs two at a time with one torch thread
  each; started again it skips finished runs and resumes interrupted ones from their checkpoints; each run's
  final model is ``<label>/<env>_<seed + 1>/<env>.zip``, for ``benchmarks/symmetry_error.py``; its training logs,
  homomorphism diagnostics included, are tensorboard files under ``<name>/tb``), and
- ``sb3-hpg report`` into ``benchmarks/results/<name>/`` (rliable IQM / mean / median / optimality gap with
  95% CIs, performance profiles, probability of improvement, IQM and per-task curves).

The result files of ``benchmarks/results`` named ``*.json`` at the top level were written by this script's earlier
form (its own multiprocessing runner; at commit 10f345c), which also had ``summarize.py``; they are kept as data.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from sb3_hpg.sac.algo import DEFAULT_TABLES as SAC_TABLES
from sb3_hpg.td3.algo import DEFAULT_TABLES as TD3_TABLES

BENCHMARKS = Path(__file__).resolve().parent
REPO = BENCHMARKS.parent
RUNS = BENCHMARKS / "runs"
RESULTS = BENCHMARKS / "results"

# Shared settings of every algorithm (state observations, short CPU budgets): one place, so that the
# comparison differs only by the algorithm. They override the zoo files' (the paper's 1M-frame settings).
SHARED: dict[str, Any] = dict(learning_rate=3e-4, batch_size=256, gamma=0.99, tau=0.01, n_steps=3, learning_starts=1000)
HIDDEN = [256, 256]
#: ``--table states``: each family at the package's state defaults instead of :data:`SHARED` (issue 22, item 2):
#: HomomorphicSAC / HomomorphicTD3 at their classes' ``DEFAULT_TABLES["states"]`` (SB3 SAC's / TD3's settings, K = 10
#: lifting samples), SB3's SAC / TD3 at their own settings (TD3: constant exploration SD 0.1, written as the zoo's
#: linear-normal noise from 0.1 to 0.1). The zoo files carry the paper's table, so every key that differs is set.
STATES_SHARED: dict[str, Any] = dict(batch_size=256, gamma=0.99, tau=0.005, n_steps=1, learning_starts=1000)
_SHARED_KEYS = ("tau", "n_steps")  # in STATES_SHARED, the same for every family
STATES_TABLES: dict[str, dict[str, Any]] = {
    "sac": dict(
        learning_rate=3e-4, ent_coef="auto", target_update_interval=1, replay_buffer_kwargs="dict(n_steps=1, gamma=0.99)"
    ),
    "hpg_sac": {
        "defaults": "states", **{k: v for k, v in SAC_TABLES["states"].items() if k not in _SHARED_KEYS},
        "abstract_policy": "separate", "lifting_coef": 1.0,
    },
    "td3": dict(
        learning_rate=1e-3, policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5,
        noise_type="linear-normal", noise_std=0.1, noise_std_final=0.1, replay_buffer_kwargs="dict(n_steps=1, gamma=0.99)",
    ),
    "hpg_td3": dict(
        defaults="states", policy_delay=2, target_update_interval=2,
        **{k: v for k, v in TD3_TABLES["states"].items() if k not in _SHARED_KEYS},
    ),
}  # fmt: skip
# Names used by earlier result files (their runs predate the abstract critic's gradient into f and g: add "_det"
# to rerun them as they were).
LEGACY_NAMES = {
    "hpg_sac_own_alpha": "hpg_sac_ownalpha",
    "hpg_sac_alpha_lr01": "hpg_sac_alphalr01",
    "hpg_sac_hpg_only": "hpg_sac_hpgonly",
}


def algo_spec(
    name: str,
    steps: int,
    hidden: list[int] | None = None,
    true_homomorphism: dict | None = None,
    table: str = "shared",
) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """
    (zoo algorithm, hyper-parameters, policy kwargs) of a named configuration, on top of :data:`SHARED`
    (``table="shared"``) or of each family's state defaults, :data:`STATES_TABLES` (``table="states"``: the
    package's ``defaults="states"`` and SB3's own settings; the tokens still apply on top, e.g. ``push``).

    HomomorphicSAC names are ``hpg_sac`` followed by ``_``-separated tokens: ``sep`` (``abstract_policy="separate"``)
    or ``push`` (``"pushforward"``), ``w<weight>`` (lifting weight), ``det`` (``detach_abstract_critic_inputs=True``,
    the authors' detached abstract critic; ``grad`` sets ``False``), ``spread`` (``action_spread_coef=1``),
    ``abstract`` (``lift_to="abstract"``), ``hpgonly``, ``ownalpha``, ``alphalr01``, ``collapse``, ``true``, ``sb3sched``
    (actor, temperature and targets at every gradient step, as SB3's SAC does with ``gradient_steps=1``),
    ``alpha<value>`` (the learned temperature's initial value, ``ent_coef="auto_<value>"``).
    HomomorphicTD3: ``hpg_td3`` with ``det``, ``grad`` or ``spread``. Both: ``ablation`` (``abstract_side=False``,
    the exact ablation: the same configuration with the abstract side off). An option no token names keeps the package
    default (``config.yml`` of each run records every value).

    :raises ValueError: an unknown name or token
    """
    if table == "authors":
        return authors_spec(name, true_homomorphism)
    token_keys: set[str] = set()
    algo, params, policy_kwargs = _algo_spec(name, steps, hidden, true_homomorphism, token_keys)
    if table == "states":
        if hidden is None:  # the package's networks: f and g with one hidden layer of 256 (HomomorphicPolicy)
            policy_kwargs.pop("homomorphism_net_arch", None)
        # the state table replaces the schedule and noise keys of the shared configuration; tokens stay on top
        params = {**STATES_TABLES[algo], **{key: value for key, value in params.items() if key in token_keys}}
    elif table != "shared":
        raise ValueError(f"unknown table {table!r}: 'shared', 'states' or 'authors'")
    return algo, params, policy_kwargs


#: the tokens of ``--table authors`` (on top of ``defaults="authors"``)
AUTHORS_TOKENS = ("ablation", "true", "collapse", "unclipped")


def authors_spec(name: str, true_homomorphism: dict | None = None) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """
    ``--table authors``: ``hpg_td3`` / ``hpg_sac`` at ``defaults="authors"`` (the authors' released agents), with the
    table's values also given as hyper-parameters so that the zoo file's keys (the paper's table) do not replace
    them; tokens ``ablation`` (``abstract_side=False``, the exact ablation), ``true`` (``--true-homomorphism``),
    ``collapse`` (1-d abstract action) and, for ``hpg_td3``, ``unclipped`` (``store_unclipped_actions=True``: the
    replay keeps the exploration action unclipped, as the authors' deterministic agent). SB3's ``td3`` / ``sac``
    keep their own settings (:data:`STATES_TABLES` with :data:`STATES_SHARED`).
    """
    if name in ("td3", "sac"):
        return name, {**STATES_SHARED, **STATES_TABLES[name]}, dict(net_arch=list(HIDDEN))
    family = "hpg_td3" if name.startswith("hpg_td3") else "hpg_sac" if name.startswith("hpg_sac") else None
    if family is None:
        raise ValueError(f"unknown algorithm configuration {name!r}")
    table = (TD3_TABLES if family == "hpg_td3" else SAC_TABLES).get("authors")
    if table is None:
        raise ValueError(f"{family} has no 'authors' table")
    # buffer_size: the suite's shared value (the run's length; no sample is ever dropped either way)
    params: dict[str, Any] = {
        "defaults": "authors",
        **{k: v for k, v in table.items() if k not in ("policy_kwargs", "buffer_size")},
    }
    policy_kwargs: dict[str, Any] = dict(table.get("policy_kwargs", {}))
    for token in name.split("_")[2:]:
        if token == "ablation":
            params["abstract_side"] = False
        elif token == "collapse":
            policy_kwargs["abstract_action_dim"] = 1
        elif token == "unclipped" and family == "hpg_td3":  # the replay keeps mu(s) + noise unclipped (theirs)
            params["store_unclipped_actions"] = True
        elif token == "true":
            if true_homomorphism is None:
                raise ValueError("the 'true' token needs --true-homomorphism")
            policy_kwargs["true_homomorphism"] = true_homomorphism
        else:
            raise ValueError(f"unknown token {token!r} in {name!r} for --table authors (tokens: {AUTHORS_TOKENS})")
    return family, params, policy_kwargs


def _algo_spec(
    name: str,
    steps: int,
    hidden: list[int] | None = None,
    true_homomorphism: dict | None = None,
    token_keys: set[str] | None = None,
) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """The configuration on top of :data:`SHARED`; the keys the name's tokens set are added to ``token_keys``."""
    noise_steps = max(steps // 2, 1)
    name = LEGACY_NAMES.get(name, name)
    tokens = name.split("_")[2:] if name.startswith(("hpg_td3", "hpg_sac")) else []
    # the exact ablation of either family: the named configuration with the abstract side off, nothing else changed
    ablation = "ablation" in tokens
    tokens = [token for token in tokens if token != "ablation"]
    detach = {"det": True, "grad": False}
    net = list(hidden or HIDDEN)
    policy_kwargs: dict[str, Any] = dict(net_arch=net)
    if name in ("td3", "sac") and tokens:
        raise ValueError(f"unknown algorithm configuration {name!r}")
    if name.startswith("hpg_"):
        policy_kwargs.update(abstract_state_dim=50, homomorphism_net_arch=net)
    if name.startswith("hpg_td3") or name == "td3":
        params: dict[str, Any] = dict(policy_delay=2, target_noise_clip=0.3)
        if name == "td3":  # Gaussian exploration SD linear(1.0 -> 0.1) over half the run, as hpg_td3's
            params.update(noise_type="linear-normal", noise_std=1.0, noise_std_final=0.1)
            return "td3", dict(params, noise_std_schedule_steps=noise_steps), policy_kwargs
        chosen: dict[str, Any] = {}
        for token in tokens:
            if token in detach:
                chosen["detach_abstract_critic_inputs"] = detach[token]
            elif token == "spread":
                chosen["action_spread_coef"] = 1.0
            else:
                raise ValueError(f"unknown HomomorphicTD3 token {token!r} in {name!r}")
        if ablation:
            chosen["abstract_side"] = False
        if token_keys is not None:
            token_keys.update(chosen)
        return "hpg_td3", dict(params, **chosen, exploration_noise_steps=noise_steps), policy_kwargs
    if name.startswith("hpg_sac") or name == "sac":
        params = dict(ent_coef="auto_0.01", target_update_interval=2)
        if name == "sac":
            return "sac", params, policy_kwargs
        # The temperature learns at the learning rate, as in SB3's SAC (not the authors' 0.1), so that the acting
        # policies differ only by the DHPG parts; the actors update every 2 critic updates (paper), SB3's SAC every one.
        params.update(policy_delay=2, ent_coef_learning_rate=None)
        chosen = {}
        for token in tokens:
            if token == "sep":
                chosen["abstract_policy"] = "separate"
            elif token == "push":
                chosen["abstract_policy"] = "pushforward"
            elif token in detach:
                chosen["detach_abstract_critic_inputs"] = detach[token]
            elif token == "spread":  # the anti-collapse term of g, weight 1
                chosen["action_spread_coef"] = 1.0
            elif token.startswith("w") and token[1:].replace(".", "", 1).isdigit():
                chosen["lifting_coef"] = float(token[1:])
            elif token == "abstract":  # the authors' released form: lifting moves pi_bar only
                chosen["lift_to"] = "abstract"
            elif token in ("hpgonly", "hpg_only"):  # the acting policy learns through the abstract side only
                chosen["hpg_update"] = "hpg_only"
            elif token == "ownalpha":  # the abstract policy has its own learned temperature
                chosen["abstract_ent_coef"] = "auto_0.01"
            elif token == "alphalr01":  # the temperature at HomomorphicSAC's default learning rate (authors': 0.1)
                chosen["ent_coef_learning_rate"] = 0.1
            elif token == "sb3sched":  # SB3 SAC's schedule here: actor, temperature and targets every gradient step
                chosen.update(policy_delay=1, target_update_interval=1)
            elif token.startswith("alpha") and token[5:].replace(".", "", 1).isdigit():  # initial temperature
                chosen["ent_coef"] = f"auto_{float(token[5:])}"
            elif token == "collapse":  # 1-d abstract action (3D mountain car "action collapse")
                policy_kwargs["abstract_action_dim"] = 1
            elif token == "true":  # "DHPG + true (f, g)"
                if true_homomorphism is None:
                    raise ValueError("the 'true' token needs --true-homomorphism")
                policy_kwargs["true_homomorphism"] = true_homomorphism
            else:
                raise ValueError(f"unknown HomomorphicSAC token {token!r} in {name!r}")
        if ablation:
            chosen["abstract_side"] = False
        if token_keys is not None:
            token_keys.update(chosen)
        params.update(chosen)
        return "hpg_sac", params, policy_kwargs
    raise ValueError(f"unknown algorithm configuration {name!r}")


def zoo_items(params: dict[str, Any]) -> list[str]:
    """rl-zoo3 ``-params`` items ``KEY:VALUE`` (VALUE a Python literal, which rl-zoo3 evaluates)."""
    return [f"{key}:{value!r}" for key, value in params.items()]


def suite_command(args: argparse.Namespace, folder: Path) -> list[str]:
    """The ``sb3-hpg suite`` command line of the batch."""
    true_homomorphism = json.loads(args.true_homomorphism) if args.true_homomorphism else None
    algos, algo_params = [], []
    for name in args.algos:
        algo, params, policy_kwargs = algo_spec(name, args.steps, args.hidden, true_homomorphism, args.table)
        family_noise = (
            getattr(args, "sac_noise", None)
            if algo in ("sac", "hpg_sac")
            else getattr(args, "td3_noise", None)
            if algo in ("td3", "hpg_td3")
            else None
        )
        if family_noise:
            if algo == "td3":  # its zoo file's linear-schedule keys stay and rl-zoo3 refuses them with OU noise
                raise SystemExit("--td3-noise applies to hpg_td3 arms; SB3's td3 keeps its zoo file's noise")
            kind, sigma = family_noise.split(":")
            params = {key: value for key, value in params.items() if not key.startswith("noise_")}
            params.update(noise_type={"ou": "ornstein-uhlenbeck", "normal": "normal"}[kind], noise_std=float(sigma))
        params["policy_kwargs"] = f"dict({', '.join(f'{k}={v!r}' for k, v in policy_kwargs.items())})"
        algos.append(name if name == algo else f"{name}={algo}")
        algo_params += ["--algo-params", name, *zoo_items(params)]
    if args.table == "authors":  # each arm's own table (the authors' train_freq, n-step, batch, ...)
        shared: dict[str, Any] = dict(buffer_size=max(args.steps, 1000))
    else:
        shared = dict(SHARED if args.table == "shared" else STATES_SHARED)
        shared.update(train_freq=args.train_freq, buffer_size=max(args.steps, 1000))
    return [
        sys.executable, "-m", "sb3_hpg.zoo", "suite", "--algos", *algos, *algo_params,
        "--envs", args.env, "--seeds", *map(str, args.seeds), "-f", str(folder), "-n", str(args.steps),
        "--save-freq", str(args.save_freq), "--num-cpus", str(args.workers), "--cpus-per-run", "1",
        "--eval-freq", str(args.eval_freq), "--eval-episodes", str(args.eval_episodes), "-tb", str(folder / "tb"),
        "-params", *zoo_items(shared),
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="DMC-cartpole-swingup-v0")
    parser.add_argument("--algos", nargs="+", default=["hpg_td3", "td3"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--eval-freq", type=int, default=2_500)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (one CPU and torch thread each)")
    parser.add_argument("--name", default=None, help="folder stem (default: learning_<env>_<algos>)")
    parser.add_argument(
        "--hidden", nargs="+", type=int, default=None, help="hidden sizes of every MLP (default 256 256)"
    )
    parser.add_argument("--train-freq", type=int, default=1, help="env steps per gradient step (every algorithm)")
    parser.add_argument("--save-freq", type=int, default=5_000, help="checkpoint every N steps (resumable runs)")
    parser.add_argument("--sac-noise", default=None, help='extra action noise of the SAC family, e.g. "ou:0.75"')
    parser.add_argument(
        "--td3-noise",
        default=None,
        help='exploration noise of the TD3 family instead of its own, e.g. "ou:0.5" (rl-zoo3\'s TD3 setting for '
        "mountain car); with target_policy_noise=None (the authors' table) its sigma is also the target noise",
    )
    parser.add_argument(
        "--true-homomorphism", default=None, help='JSON, e.g. \'{"state_indices": [0, 2], "action_indices": [0]}\''
    )
    parser.add_argument(
        "--table",
        choices=("shared", "states", "authors"),
        default="shared",
        help="shared: SHARED for every algorithm (the paper's schedule for DHPG); states: each family's state "
        "defaults (HomomorphicSAC / HomomorphicTD3 defaults='states', SB3's SAC / TD3 settings); authors: "
        "defaults='authors' (the authors' released agents; --train-freq is ignored), SB3's SAC / TD3 at their own",
    )
    parser.add_argument("--dry-run", action="store_true", help="print the suite command, run nothing")
    # flags of the earlier form (RESULTS.md's commands): the suite always resumes and always saves the final models
    parser.add_argument("--resume", action="store_true", help="accepted for older commands: runs always resume")
    parser.add_argument("--save-models", action="store_true", help="accepted for older commands: models are saved")
    args = parser.parse_args(argv)
    name = args.name or f"learning_{args.env}_{'_'.join(args.algos)}"
    folder, out = RUNS / name, RESULTS / name
    command = suite_command(args, folder)
    if args.dry_run:
        print(" ".join(command))
        return 0
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), str(REPO / "envs"), env.get("PYTHONPATH", "")) if p)
    env.setdefault("OMP_NUM_THREADS", "1")
    status = subprocess.call(command, env=env)
    report = [sys.executable, "-m", "sb3_hpg.zoo", "report", "-f", str(folder), "--out", str(out)]
    if subprocess.call(report, env=env) == 0:
        text = (out / "report.md").read_text()
        section = text.partition("## Aggregate metrics")[2].partition("![")[0]
        print(f"\nnormalised scores (rliable, 95% CIs), {out / 'report.md'}:{section}")
        return status
    return 1


if __name__ == "__main__":
    sys.exit(main())
