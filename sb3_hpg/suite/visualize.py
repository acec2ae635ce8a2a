"""
``sb3-hpg visualize --run DIR [--out DIR] [--steps N] [--tb DIR]``: the learned abstraction of a trained
HomomorphicTD3 / HomomorphicSAC model (the paper's section 7 figures), from an rl-zoo3 run folder
``<folder>/<algo>/<env>_<id>`` (its ``<env>.zip``, its env kwargs and frame stacking as in ``sb3-hpg enjoy``).

- ``latent_pca.png`` (figure 9 in form): PCA of the latent states s = E(o) (the critic's encoder,
  ``policy.critic_features``) and of the abstract states f(s) (``homomorphism.encode_state``) of ``--steps``
  visited states, coloured by Q(s, a) (the first critic, ``policy.q_values``) and by Q_bar(f(s), g(s, a))
  (``abstract_critic.q1_forward``) of the actions taken;
- ``latent_trajectories.png`` (the Rotate Suite cylinder figure in form): from one start state, f(E(o_t)) along
  trajectories under constant actions (0 and +-1 on each action dimension, at most 9), projected on the PCA of
  the visited abstract states;
- ``value_equivalence_error.png``: ``train/value_equivalence_error`` against steps, read from the run's
  ``progress.csv`` files, tensorboard event files (under the run folder or ``--tb``) or, failing those, the
  SB3 tables in its logs (``suite_attempt*.log`` of ``sb3-hpg suite``);
- ``latents.npz``: the arrays behind the figures (s, f(s), actions, Q, Q_bar, the value-equivalence curve).

The states are visited by the model's own policy with probability 0.7 per step and a uniform random action
otherwise (a wider cover of the state space than the greedy policy alone).
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_hpg.zoo.exp_manager import ZooConfigError

PROG = "sb3-hpg visualize"
VE_KEY = "train/value_equivalence_error"


class VisualizeError(ZooConfigError):
    """A run folder without a HomomorphicTD3 / HomomorphicSAC model; the message says why."""


def pca(points: np.ndarray, components: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Principal components of ``points`` ``(n, d)`` by SVD.

    :return: mean ``(d,)``, component axes ``(components, d)``, explained variance ratio ``(components,)``
    """
    mean = points.mean(axis=0)
    _, singular, axes = np.linalg.svd(points - mean, full_matrices=False)
    variance = singular**2
    ratio = variance / max(variance.sum(), 1e-12)
    axes = np.pad(axes, ((0, max(0, components - axes.shape[0])), (0, 0)))[:components]
    return mean, axes, np.pad(ratio, (0, max(0, components - len(ratio))))[:components]


def saved_policy_class(model_path: Path) -> type | None:
    """The policy class recorded in an SB3 model zip (``None`` when the file does not say, or it does not import)."""
    import base64
    import zipfile

    import cloudpickle

    try:
        with zipfile.ZipFile(model_path) as archive:
            data = json.loads(archive.read("data"))
        return cloudpickle.loads(base64.b64decode(data["policy_class"][":serialized:"].encode()))
    except Exception:
        return None


def homomorphic_algorithm(policy_class: type | None) -> tuple[str, type] | None:
    """The zoo name and class of the DHPG algorithm (a learned homomorphism) whose policy ``policy_class`` is."""
    from sb3_hpg import HomomorphicSAC, HomomorphicTD3

    for name, algo_class in (("hpg_td3", HomomorphicTD3), ("hpg_sac", HomomorphicSAC)):
        policies = tuple(algo_class.policy_aliases.values())
        if isinstance(policy_class, type) and issubclass(policy_class, policies):
            return name, algo_class
    return None


def _load(run_dir: Path, device: str = "cpu") -> tuple[Any, Any, str, str]:
    """
    The model and a test env of a zoo run (as rl-zoo3's enjoy makes it), its algo name and env id. The algorithm is
    the saved model's (its policy class), not the folder's name: suite variants (``LABEL=ALGO``) are accepted, runs
    of algorithms without a learned homomorphism refused.
    """
    import rl_zoo3.utils

    from sb3_hpg.zoo.helpers import INFERENCE_BUFFER_SIZE, check_env_id, trained_env_kwargs
    from sb3_hpg.zoo.registration import register

    register()
    env_id = run_dir.name.rpartition("_")[0]
    model_path = run_dir / f"{env_id}.zip"
    if not model_path.is_file():
        raise VisualizeError(
            f"--run {run_dir}: no model {model_path.name} (expected <folder>/<algo>/<env>_<id>/<env>.zip)"
        )
    policy_class = saved_policy_class(model_path)
    found = homomorphic_algorithm(policy_class)
    if found is None:
        what = policy_class.__name__ if isinstance(policy_class, type) else "an unreadable policy class"
        raise VisualizeError(
            f"--run {run_dir}: the model {model_path.name} is a {what} model, without a learned homomorphism "
            "(visualize takes HomomorphicTD3 / HomomorphicSAC runs: hpg_td3, hpg_sac and their variants)"
        )
    algo, algo_class = found
    try:
        check_env_id(env_id)
    except ZooConfigError as error:
        raise VisualizeError(f"--run {run_dir}: the folder's env {error}") from error
    stats_path = run_dir / env_id
    hyperparams, maybe_stats = rl_zoo3.utils.get_saved_hyperparams(str(stats_path), test_mode=True)
    env = rl_zoo3.utils.create_test_env(
        env_id,
        n_envs=1,
        stats_path=maybe_stats,
        seed=0,
        should_render=False,
        hyperparams=hyperparams,
        env_kwargs=trained_env_kwargs(stats_path) or {},
    )
    try:
        model = algo_class.load(model_path, env=env, device=device, buffer_size=INFERENCE_BUFFER_SIZE)
    except (ValueError, KeyError) as error:  # e.g. a pixel model on a state env: SB3's space check
        env.close()
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise VisualizeError(
            f"--run {run_dir}: the model does not fit the env {env_id} as made for it ({first})"
        ) from error
    return model, env, algo, env_id


def _latents(model: Any, observations: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    """s = E(o), f(s), Q(s, a) (first critic) and Q_bar(f(s), g(s, a)) of a batch (actions in the env's units)."""
    import torch as th

    policy = model.policy
    with th.no_grad():
        obs, _ = policy.obs_to_tensor(observations)
        scaled = th.as_tensor(policy.scale_action(actions), dtype=th.float32, device=model.device)
        states = policy.critic_features(obs)
        abstract_states = model.homomorphism.encode_state(states)
        abstract_actions = model.homomorphism.encode_action(states, scaled)
        q = policy.q_values(policy.critic, states, scaled)[0]
        q_bar = model.abstract_critic.q1_forward(abstract_states, abstract_actions)
    return {
        "states": states.cpu().numpy(),
        "abstract_states": abstract_states.cpu().numpy(),
        "q": q.cpu().numpy().ravel(),
        "q_bar": q_bar.cpu().numpy().ravel(),
    }


def collect(model: Any, env: Any, steps: int, seed: int = 0, greedy: float = 0.7) -> tuple[np.ndarray, np.ndarray]:
    """Observations visited and actions taken over ``steps`` steps of the vectorised test env (see the docstring)."""
    rng = np.random.default_rng(seed)
    env.seed(seed)
    obs = env.reset()
    observations, actions = [], []
    for _ in range(steps):
        if rng.random() < greedy:
            action, _ = model.predict(obs, deterministic=True)
        else:
            action = np.array([env.action_space.sample()])
        observations.append(obs[0])
        actions.append(action[0])
        obs, _, _, _ = env.step(action)
    return np.asarray(observations), np.asarray(actions)


def constant_action_trajectories(model: Any, env: Any, length: int, seed: int = 0) -> dict[str, np.ndarray]:
    """f(E(o_t)) along ``length`` steps from the same start, for 0 and +-1 on each action dimension (at most 9)."""
    low, high = env.action_space.low, env.action_space.high
    dims = env.action_space.shape[0]
    candidates = {"a = 0": (low + high) / 2}
    for d in range(min(dims, 4)):
        for sign, bound in (("+", high), ("-", low)):
            action = (low + high) / 2
            action[d] = bound[d]
            candidates[f"a{d} = {sign}max"] = action
    out = {}
    for name, action in candidates.items():
        env.seed(seed)
        obs = env.reset()
        observations = []
        for _ in range(length):
            observations.append(obs[0])
            obs, _, done, _ = env.step(action[None].astype(np.float32))
            if done[0]:
                break
        observations = np.asarray(observations)
        out[name] = _latents(model, observations, np.repeat(action[None], len(observations), axis=0))["abstract_states"]
    return out


#: the trajectory under the zero action: drawn last, on top, dashed with a marker at every step (it often stays near
#: its start, e.g. a cartpole whose pole hangs still, where a plain line hid under the others and the start marker)
ZERO_ACTION = "a = 0"


def plot_trajectories(ax: Any, trajectories: dict[str, np.ndarray], mean: np.ndarray, components: np.ndarray) -> dict:
    """
    Draw the constant-action trajectories (projected on the PCA ``mean``, ``components``) on ``ax``: each a line
    from a black start dot; :data:`ZERO_ACTION` last and above the others, black, dashed, a marker at each step,
    and an annotation when it stays within 2% of the figure's extent.

    :return: the line of each trajectory, by name
    """
    projected = {name: (points - mean) @ components.T for name, points in trajectories.items()}
    lines = {}
    for name, xy in projected.items():
        if name != ZERO_ACTION:
            lines[name] = ax.plot(xy[:, 0], xy[:, 1], "-", lw=1.2, label=name, zorder=2)[0]
        ax.plot(xy[0, 0], xy[0, 1], "k.", ms=6, zorder=3)
    if ZERO_ACTION in projected:
        xy = projected[ZERO_ACTION]
        lines[ZERO_ACTION] = ax.plot(
            xy[:, 0], xy[:, 1], "--", color="black", lw=1.8, marker="o", ms=3.5, mfc="white", label=ZERO_ACTION,
            zorder=5,
        )[0]  # fmt: skip
        every = np.concatenate(list(projected.values()))
        extent = float(np.ptp(every, axis=0).max()) if len(every) else 0.0
        if extent > 0 and float(np.ptp(xy, axis=0).max()) < 0.02 * extent:
            ax.annotate(
                f"{ZERO_ACTION}: stays near its start ({len(xy)} steps)",
                xy=(xy[-1, 0], xy[-1, 1]),
                xytext=(12, 12),
                textcoords="offset points",
                fontsize="small",
                arrowprops={"arrowstyle": "->", "lw": 0.8},
                zorder=6,
            )
    return lines


def value_equivalence_curve(run_dir: Path, tb_dir: Path | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """
    ``train/value_equivalence_error`` against steps: from ``progress.csv`` files, else tensorboard event files,
    else the SB3 tables in the run's ``*.log`` files. Returns steps, values and the source ("" if none found).
    """
    return logged_curve(run_dir, VE_KEY, tb_dir)


def logged_curve(run_dir: Path, key: str, tb_dir: Path | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """
    A logged value (``key``, e.g. ``train/g_image_width``) against steps, found as
    :func:`value_equivalence_curve` finds the value-equivalence error.
    """
    run_dir = Path(run_dir)
    for path in sorted(run_dir.rglob("progress.csv")):
        with open(path) as file:
            rows = [row for row in csv.DictReader(file) if row.get(key) not in (None, "")]
        if rows:
            return (
                np.array([float(r["time/total_timesteps"]) for r in rows]),
                np.array([float(r[key]) for r in rows]),
                str(path),
            )
    for folder in [f for f in (tb_dir, run_dir) if f is not None]:
        events = sorted(Path(folder).rglob("events.out.tfevents.*"))
        if events:
            from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

            points: dict[int, float] = {}
            for event in events:
                accumulator = EventAccumulator(str(event), size_guidance={"scalars": 0})
                accumulator.Reload()
                if key in accumulator.Tags()["scalars"]:
                    points.update({e.step: e.value for e in accumulator.Scalars(key)})
            if points:
                steps = np.array(sorted(points), dtype=np.float64)
                return steps, np.array([points[int(s)] for s in steps]), str(folder)
    row = re.compile(r"^\|\s+(\w+)\s+\|\s+([-+0-9.eE]+)\s+\|")
    name = key.rpartition("/")[2]  # SB3's tables show the key without its group
    points = {}
    for log in sorted(run_dir.glob("*.log")):
        table: dict[str, float] = {}
        for line in log.read_text(errors="replace").splitlines():
            match = row.match(line)
            if match:
                table[match.group(1)] = float(match.group(2))
            elif line.startswith("---"):  # a table's first or last line
                if "total_timesteps" in table and name in table:
                    points[int(table["total_timesteps"])] = table[name]
                table = {}
    if points:
        steps = np.array(sorted(points), dtype=np.float64)
        return steps, np.array([points[int(s)] for s in steps]), "logs"
    return np.zeros(0), np.zeros(0), ""


def visualize(
    run_dir: Path, out_dir: Path, steps: int = 1000, trajectory_length: int = 100, tb_dir: Path | None = None
) -> dict[str, Any]:
    """Write the figures and ``latents.npz`` of a run (see the module docstring); returns a summary."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib import pyplot as plt

    model, env, algo, env_id = _load(Path(run_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    observations, actions = collect(model, env, steps)
    data = _latents(model, observations, actions)
    trajectories = constant_action_trajectories(model, env, trajectory_length)
    env.close()

    fig, axes = plt.subplots(2, 2, figsize=(10, 8.5))
    projections = {}
    for row, (key, label) in enumerate((("states", "s = E(o)"), ("abstract_states", "f(s)"))):
        mean, components, ratio = pca(data[key])
        projections[key] = (mean, components)
        xy = (data[key] - mean) @ components.T
        for col, (value, value_label) in enumerate(
            ((data["q"], "Q(s, a)"), (data["q_bar"], r"$\bar Q$(f(s), g(s, a))"))
        ):
            ax = axes[row, col]
            points = ax.scatter(xy[:, 0], xy[:, 1], c=value, s=6, cmap="viridis")
            fig.colorbar(points, ax=ax, label=value_label)
            ax.set_title(f"PCA of {label}, coloured by {value_label}", fontsize="medium")
            ax.set_xlabel(f"PC1 ({100 * ratio[0]:.0f}%)")
            ax.set_ylabel(f"PC2 ({100 * ratio[1]:.0f}%)")
    fig.suptitle(f"{algo} on {env_id}: {steps} visited states")
    fig.tight_layout()
    fig.savefig(out_dir / "latent_pca.png", dpi=120)
    plt.close(fig)

    mean, components = projections["abstract_states"]
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    plot_trajectories(ax, trajectories, mean, components)
    ax.set_title(f"f(E(o_t)) under constant actions ({env_id})", fontsize="medium")
    ax.set_xlabel("PC1 of f(s)")
    ax.set_ylabel("PC2 of f(s)")
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(out_dir / "latent_trajectories.png", dpi=120)
    plt.close(fig)

    ve_steps, ve_values, source = value_equivalence_curve(Path(run_dir), tb_dir)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    if len(ve_steps):
        ax.plot(ve_steps, ve_values, "-o", ms=2)
    else:
        ax.text(0.5, 0.5, f"{VE_KEY} not found in the run's logs", ha="center", transform=ax.transAxes)
    ax.set_xlabel("steps")
    ax.set_ylabel("value-equivalence error")
    ax.set_title(f"mean |Q - Q_bar| / range of Q on the batch ({source or 'no log'})", fontsize="small")
    fig.tight_layout()
    fig.savefig(out_dir / "value_equivalence_error.png", dpi=120)
    plt.close(fig)

    np.savez(
        out_dir / "latents.npz",
        actions=actions,
        ve_steps=ve_steps,
        ve_values=ve_values,
        **data,
        **{f"trajectory_{i}": t for i, t in enumerate(trajectories.values())},
    )
    return {
        "algo": algo,
        "env_id": env_id,
        "states": len(observations),
        "ve_points": len(ve_steps),
        "ve_source": source,
    }


def main(argv: Sequence[str]) -> int:
    """Entry point of ``sb3-hpg visualize``; returns the exit status."""
    parser = argparse.ArgumentParser(prog=PROG, description="Figures of the learned abstraction of a DHPG run")
    parser.add_argument("--run", required=True, help="rl-zoo3 run folder <folder>/<algo>/<env>_<id>")
    parser.add_argument("--out", default=None, help="output folder (default RUN/visualize)")
    parser.add_argument("--steps", type=int, default=1000, help="states visited for the PCA figures")
    parser.add_argument("--trajectory-length", type=int, default=100, help="steps of each constant-action trajectory")
    parser.add_argument("--tb", default=None, help="tensorboard folder of the run (-tb of sb3-hpg train)")
    try:
        args = parser.parse_args(list(argv))
    except SystemExit as exit_:
        return int(exit_.code or 0)
    run = Path(args.run)
    if not run.is_dir():
        raise VisualizeError(f"--run {run}: no such folder")
    out = Path(args.out) if args.out else run / "visualize"
    summary = visualize(run, out, args.steps, args.trajectory_length, Path(args.tb) if args.tb else None)
    print(f"{PROG}: wrote {out} ({summary['states']} states; value-equivalence points: {summary['ve_points']})")
    return 0
