"""
Symmetry error of the learned MDP homomorphism h = (f, g) of trained DHPG models (state observations).

    python benchmarks/symmetry_error.py --env MountainCar3D-v0 --models benchmarks/models/<name>/*.zip --name <stem>
    python benchmarks/symmetry_error.py --env MountainCar3D-v0 --models benchmarks/runs/<name>/hpg_*/*/*.zip --name <stem>
    python benchmarks/symmetry_error.py --env DMC-pendulum-swingup-v0 --models benchmarks/models/<name>/*.zip --name <stem>

Every measure is a ratio of mean L2 distances between abstract states f(s) or abstract actions g(s, a); 0 is a
perfect homomorphism, about 1 (or more) a map blind to the symmetry.

- ``MountainCar3D-v0`` (s = (x, y, vx, vy), a = (ax, ay); the true map drops y, vy and ay). States uniform in the
  env's observation box, actions uniform in [-1, 1]^2; sigma resamples (y, vy) of a state, or ay of an action.
  ``f_sensitivity = E||f(s) - f(sigma s)|| / E||f(s) - f(s with (x, vx) resampled)||``,
  ``g_sensitivity = E||g(s, a) - g(s, (ax, ay'))|| / E||g(s, a) - g(s, (ax', ay))||``,
  ``f_invariance = E||f(s) - f(sigma s)|| / E||f(s) - f(s')||``, ``g_invariance = E||g(s, a) - g(s, (ax, ay'))|| /
  E||g(s, a) - g(s', a')||`` and ``g_joint_invariance`` (sigma on the state and the action together), with
  (s', a') an independent random pair.
- ``DMC-pendulum-swingup-v0`` (observation (cos θ, sin θ, ω), θ = 0 upright; the layout is checked against the
  physics at every run): the reflection sigma(θ, ω, a) = (-θ, -ω, -a). States uniform over θ in [-π, π) and ω in
  [-ω_max, ω_max], ω_max = sqrt(4 g / l) = 8.86 rad/s, the speed at the bottom of a pendulum that falls from rest
  upright: a swing-up that arrives at the top at rest never goes faster (a bang-bang pump spins it up to ~11.9).
  ``f_invariance = E||f(s) - f(sigma s)|| / E||f(s) - f(s')||``, ``g_invariance = E||g(s, a) - g(sigma s, -a)|| /
  E||g(s, a) - g(s', a')||``; of the acting policy a* = π(s) (deterministic): ``policy_equivariance =
  E|a*(s) + a*(sigma s)| / E|a*(s) - a*(s')|`` and ``abstract_policy_invariance = E||g(s, a*(s)) - g(sigma s, a*(sigma s))|| /
  E||g(s, a*(s)) - g(s', a*(s'))||``. The figure is the paper's figure 8: contours over (θ, ω) of a* and of
  the first abstract dimension of g(s, a*).

Also measured, as references: an untrained model (random init: each trained model's configuration rebuilt with
its own seed, i.e. the network the run started from) and, for the mountain car, the true homomorphism.
Writes ``benchmarks/results/<name>.json`` (and ``<name>.png`` for the pendulum) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
from common import RESULTS, machine

MOUNTAIN_CAR = "MountainCar3D-v0"
PENDULUM = "DMC-pendulum-swingup-v0"
ENVS = (MOUNTAIN_CAR, PENDULUM)
#: The mountain car's ground-truth homomorphism: f(s) = (x, vx), g(s, a) = ax.
MOUNTAIN_CAR_TRUE_HOMOMORPHISM = dict(state_indices=[0, 2], action_indices=[0])
#: sqrt(4 g / l): the pendulum's speed at the bottom after falling from rest upright (g = 9.81, l = 0.5).
PENDULUM_MAX_SPEED = math.sqrt(4 * 9.81 / 0.5)

Array = np.ndarray


class HomomorphismMap(NamedTuple):
    """f(obs) and g(obs, a) on batches of observations (numpy in, numpy out), and optionally the policy a*(obs)."""

    f: Callable[[Array], Array]
    g: Callable[[Array, Array], Array]
    act: Callable[[Array], Array] | None = None


def learned_map(model: Any) -> HomomorphismMap:
    """The (f, g) of a DHPG model, applied to observations through the critic's encoder, and its deterministic policy."""
    policy = model.policy
    policy.set_training_mode(False)

    def features(observations: Array) -> th.Tensor:
        return policy.critic_features(th.as_tensor(np.asarray(observations, dtype=np.float32), device=policy.device))

    @th.no_grad()
    def f(observations: Array) -> Array:
        return policy.homomorphism.encode_state(features(observations)).cpu().numpy().astype(np.float64)

    @th.no_grad()
    def g(observations: Array, actions: Array) -> Array:
        actions_tensor = th.as_tensor(np.asarray(actions, dtype=np.float32), device=policy.device)
        return (
            policy.homomorphism.encode_action(features(observations), actions_tensor).cpu().numpy().astype(np.float64)
        )

    def act(observations: Array) -> Array:
        return np.asarray(model.predict(np.asarray(observations, dtype=np.float32), deterministic=True)[0], np.float64)

    return HomomorphismMap(f, g, act)


def mean_distance(x: Array, y: Array) -> float:
    """E||x - y||_2 over the batch (rows)."""
    return float(np.linalg.norm(np.asarray(x) - np.asarray(y), axis=-1).mean())


def ratio(numerator: float, denominator: float) -> float:
    """numerator / denominator, NaN when the denominator is 0 (a constant map)."""
    return numerator / denominator if denominator > 0 else math.nan


# ---------------------------------------------------------------------- 3D mountain car


def mountain_car_bounds() -> tuple[Array, Array]:
    """Low and high of the MountainCar3D-v0 state box, from the env's own observation space."""
    import gymnasium as gym

    import hpg_envs  # noqa: F401

    env = gym.make(MOUNTAIN_CAR)
    space = env.observation_space
    env.close()
    # float32 in the space: round back to the env's constants (-1.2, 0.6, 1.2, 0.07)
    return np.asarray(space.low, np.float64).round(6), np.asarray(space.high, np.float64).round(6)


def mountain_car_measures(
    hmap: HomomorphismMap, n: int = 4096, seed: int = 0, bounds: tuple[Array, Array] | None = None
) -> dict[str, float]:
    """
    Sensitivity and invariance ratios of (f, g) under the y-translation symmetry (module docstring).

    :param hmap: the map on observations (x, y, vx, vy)
    :param n: sampled states and actions
    :param seed: numpy seed of the samples
    :param bounds: state box (default: the env's observation space)
    """
    low, high = mountain_car_bounds() if bounds is None else bounds
    rng = np.random.default_rng(seed)
    states = rng.uniform(low, high, size=(n, 4))
    others = rng.uniform(low, high, size=(n, 4))
    actions = rng.uniform(-1.0, 1.0, size=(n, 2))
    other_actions = rng.uniform(-1.0, 1.0, size=(n, 2))
    symmetric = states.copy()  # sigma s: (y, vy) resampled
    symmetric[:, [1, 3]] = others[:, [1, 3]]
    relevant = states.copy()  # (x, vx) resampled
    relevant[:, [0, 2]] = others[:, [0, 2]]
    symmetric_actions = actions.copy()  # ay resampled
    symmetric_actions[:, 1] = other_actions[:, 1]
    relevant_actions = actions.copy()  # ax resampled
    relevant_actions[:, 0] = other_actions[:, 0]

    f_s = hmap.f(states)
    f_symmetric = mean_distance(f_s, hmap.f(symmetric))
    f_relevant = mean_distance(f_s, hmap.f(relevant))
    f_random = mean_distance(f_s, hmap.f(others))
    g_sa = hmap.g(states, actions)
    g_symmetric = mean_distance(g_sa, hmap.g(states, symmetric_actions))
    g_relevant = mean_distance(g_sa, hmap.g(states, relevant_actions))
    g_joint = mean_distance(g_sa, hmap.g(symmetric, symmetric_actions))
    g_random = mean_distance(g_sa, hmap.g(others, other_actions))
    return dict(
        f_sensitivity=ratio(f_symmetric, f_relevant),
        g_sensitivity=ratio(g_symmetric, g_relevant),
        f_invariance=ratio(f_symmetric, f_random),
        g_invariance=ratio(g_symmetric, g_random),
        g_joint_invariance=ratio(g_joint, g_random),
        f_scale=f_random,
        g_scale=g_random,
    )


# ---------------------------------------------------------------------- pendulum swingup


class PendulumStates:
    """Observations of DMC-pendulum-swingup-v0 at given (θ, ω), computed by the real physics (qpos = θ, qvel = ω)."""

    def __init__(self) -> None:
        import gymnasium as gym

        import hpg_envs  # noqa: F401

        self.env = gym.make(PENDULUM)
        self.env.reset(seed=0)
        self._physics = self.env.unwrapped.physics
        self._task = self.env.unwrapped.dm_env.task

    def observations(self, theta: Array, omega: Array) -> Array:
        """``(n, 3)`` float32 observations of the states (θ_i, ω_i)."""
        theta, omega = np.broadcast_arrays(np.asarray(theta, np.float64), np.asarray(omega, np.float64))
        out = np.empty((theta.size, 3), dtype=np.float32)
        for i, (angle, speed) in enumerate(zip(theta.ravel(), omega.ravel(), strict=True)):
            with self._physics.reset_context():  # runs mj_forward on exit
                self._physics.named.data.qpos["hinge"] = angle
                self._physics.named.data.qvel["hinge"] = speed
            obs = self._task.get_observation(self._physics)
            out[i] = np.concatenate([np.ravel(v) for v in obs.values()])
        return out

    def check_layout(self, n: int = 64, seed: int = 0) -> dict[str, Any]:
        """
        Check that observations are (cos θ, sin θ, ω) and that sigma(θ, ω) = (-θ, -ω) maps them to (o0, -o1, -o2).

        :raises AssertionError: if either does not hold to float32 precision
        :return: the layout and the largest deviations found
        """
        rng = np.random.default_rng(seed)
        theta, omega = rng.uniform(-np.pi, np.pi, n), rng.uniform(-PENDULUM_MAX_SPEED, PENDULUM_MAX_SPEED, n)
        obs = self.observations(theta, omega).astype(np.float64)
        reflected = self.observations(-theta, -omega).astype(np.float64)
        layout_error = float(np.abs(obs - np.stack([np.cos(theta), np.sin(theta), omega], axis=1)).max())
        reflection_error = float(np.abs(reflected - obs * np.array([1.0, -1.0, -1.0])).max())
        if layout_error > 1e-5 or reflection_error > 1e-5:
            raise AssertionError(f"unexpected pendulum observation layout: {layout_error=}, {reflection_error=}")
        return dict(
            layout="(cos θ, sin θ, ω), θ = 0 upright; sigma: (o0, o1, o2) -> (o0, -o1, -o2)",
            max_layout_error=layout_error,
            max_reflection_error=reflection_error,
        )

    def close(self) -> None:
        self.env.close()


def pendulum_measures(
    hmap: HomomorphismMap,
    states: PendulumStates,
    n: int = 4096,
    seed: int = 0,
    max_speed: float = PENDULUM_MAX_SPEED,
) -> dict[str, float]:
    """
    Invariance ratios of (f, g) under the reflection sigma(θ, ω, a) = (-θ, -ω, -a), and the equivariance of the
    deterministic policy if ``hmap.act`` is given (module docstring).

    :param hmap: the map on observations
    :param states: the physics that turns (θ, ω) into observations
    :param n: sampled states and actions
    :param seed: numpy seed of the samples
    :param max_speed: ω is drawn from [-max_speed, max_speed]
    """
    rng = np.random.default_rng(seed)
    theta, omega = rng.uniform(-np.pi, np.pi, n), rng.uniform(-max_speed, max_speed, n)
    other_theta, other_omega = rng.uniform(-np.pi, np.pi, n), rng.uniform(-max_speed, max_speed, n)
    actions = rng.uniform(-1.0, 1.0, size=(n, 1))
    other_actions = rng.uniform(-1.0, 1.0, size=(n, 1))
    obs = states.observations(theta, omega)
    reflected = states.observations(-theta, -omega)
    others = states.observations(other_theta, other_omega)

    f_s = hmap.f(obs)
    f_random = mean_distance(f_s, hmap.f(others))
    g_sa = hmap.g(obs, actions)
    g_random = mean_distance(g_sa, hmap.g(others, other_actions))
    measures = dict(
        f_invariance=ratio(mean_distance(f_s, hmap.f(reflected)), f_random),
        g_invariance=ratio(mean_distance(g_sa, hmap.g(reflected, -actions)), g_random),
        f_scale=f_random,
        g_scale=g_random,
    )
    if hmap.act is not None:
        a_s, a_reflected, a_others = hmap.act(obs), hmap.act(reflected), hmap.act(others)
        measures["policy_equivariance"] = ratio(mean_distance(a_s, -a_reflected), mean_distance(a_s, a_others))
        abstract = hmap.g(obs, a_s)
        measures["abstract_policy_invariance"] = ratio(
            mean_distance(abstract, hmap.g(reflected, a_reflected)), mean_distance(abstract, hmap.g(others, a_others))
        )
    return measures


def pendulum_grid(states: PendulumStates, size: int = 61, max_speed: float = PENDULUM_MAX_SPEED) -> dict[str, Array]:
    """(θ, ω) grid over [-π, π] x [-max_speed, max_speed] with its observations ``(size * size, 3)``."""
    theta, omega = np.meshgrid(np.linspace(-np.pi, np.pi, size), np.linspace(-max_speed, max_speed, size))
    return dict(theta=theta, omega=omega, obs=states.observations(theta, omega))


def plot_pendulum(rows: list[dict[str, Any]], grid: dict[str, Array], path: Path) -> Path:
    """
    The paper's figure 8 per model: contours over (θ, ω) of a* = π(s) and of g(s, a*)[0], side by side.

    :param rows: ``dict(title=..., map=HomomorphismMap, measures=...)`` per model
    :param grid: :func:`pendulum_grid`
    :param path: the png to write
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    theta, omega, obs = grid["theta"], grid["omega"], grid["obs"]
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 3.6 * len(rows)), squeeze=False)
    for (ax_actual, ax_abstract), row in zip(axes, rows, strict=True):
        hmap: HomomorphismMap = row["map"]
        assert hmap.act is not None
        actions = hmap.act(obs)
        abstract = hmap.g(obs, actions)[:, 0]
        # actions on their full range [-1, 1] (equivariance shows as colours flipping under θ, ω -> -θ, -ω);
        # the abstract actions on their own range, which a collapsed g shrinks to a few hundredths
        low, high = float(abstract.min()), float(abstract.max())
        low, high = (low, high) if high - low > 1e-6 else (low - 0.5, high + 0.5)
        for ax, values, label, levels in [
            (ax_actual, actions[:, 0], "a* = π(s)", np.linspace(-1.0, 1.0, 21)),
            (ax_abstract, abstract, "ā* = g(s, a*)[0]", np.linspace(low, high, 21)),
        ]:
            contour = ax.contourf(
                theta, omega, values.reshape(theta.shape), levels=levels, cmap="coolwarm", extend="both"
            )
            fig.colorbar(contour, ax=ax)
            ax.set_xlabel("θ (rad, 0 = upright)")
            ax.set_ylabel("ω (rad/s)")
            ax.set_title(f"{row['title']}: {label}", fontsize=9)
        m = row["measures"]
        ax_abstract.text(
            0.02,
            0.02,
            f"f inv {m['f_invariance']:.3f}  g inv {m['g_invariance']:.3f}\n"
            f"π equiv {m.get('policy_equivariance', math.nan):.3f}  ā* inv {m.get('abstract_policy_invariance', math.nan):.3f}",
            transform=ax_abstract.transAxes,
            fontsize=8,
            bbox=dict(facecolor="white", alpha=0.8),
        )
    fig.suptitle(
        r"Pendulum swing-up: actual (left) and abstract (right) actions; $\sigma(\theta, \omega, a) = (-\theta, -\omega, -a)$"
    )
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.4 / fig.get_figheight()))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- models


def algorithm_class(path: str | Path) -> type:
    """HomomorphicTD3 or HomomorphicSAC, from the policy class saved in the zip (else from the ``hpg_td3``/``hpg_sac`` name)."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from sb3_hpg import HomomorphicSAC, HomomorphicTD3

    data, _, _ = load_from_zip_file(path, device="cpu", print_system_info=False)
    module = getattr((data or {}).get("policy_class"), "__module__", "")
    stem = Path(path).stem
    if module.startswith("sb3_hpg.td3") or (not module and stem.startswith("hpg_td3")):
        return HomomorphicTD3
    if module.startswith("sb3_hpg.sac") or (not module and stem.startswith("hpg_sac")):
        return HomomorphicSAC
    raise ValueError(f"{path} is not a DHPG model (policy class from {module or 'unknown module'})")


def split_name(path: str | Path) -> tuple[str, int | None]:
    """
    (algorithm, seed) of a model zip: ``<algo>_seed<k>.zip`` -> (algo, k); a suite / rl-zoo3 final model
    ``<label>/<env>_<k + 1>/<env>.zip`` -> (label, k); another stem -> (stem, None).
    """
    path = Path(path)
    match = re.fullmatch(r"(.+)_seed(\d+)", path.stem)
    if match:
        return match.group(1), int(match.group(2))
    run = re.fullmatch(re.escape(path.stem) + r"_(\d+)", path.parent.name)
    if run and int(run.group(1)) >= 1:
        return path.parent.parent.name, int(run.group(1)) - 1
    return path.stem, None


def load_models(path: str | Path) -> tuple[Any, Any]:
    """(trained, untrained) DHPG models of a zip; the untrained one is its configuration rebuilt with its seed."""
    cls = algorithm_class(path)
    trained = cls.load(path, device="cpu", buffer_size=1000)
    untrained = cls.load(path, device="cpu", buffer_size=1000)
    untrained._setup_model()  # fresh networks, seeded by the run's seed (SB3's _setup_model calls set_random_seed)
    return trained, untrained


def true_homomorphism_model(env_id: str = MOUNTAIN_CAR) -> Any:
    """A HomomorphicTD3 whose (f, g) is the mountain car's ground-truth projection (nothing to learn in f, g)."""
    import hpg_envs  # noqa: F401
    from sb3_hpg import HomomorphicTD3

    return HomomorphicTD3(
        "MlpPolicy",
        env_id,
        policy_kwargs=dict(true_homomorphism=MOUNTAIN_CAR_TRUE_HOMOMORPHISM),
        defaults="paper",  # the zoo's 3D Mountain Car settings
        buffer_size=1000,
        seed=0,
        device="cpu",
    )


def summarize(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean (and SD, count) of every measure over the rows of each group."""
    groups: dict[str, list[dict[str, float]]] = {}
    for row in rows:
        groups.setdefault(row["group"], []).append(row["measures"])
    out: dict[str, dict[str, float]] = {}
    for group, measures in groups.items():
        summary: dict[str, float] = {"n_models": len(measures)}
        for key in measures[0]:
            values = np.array([m[key] for m in measures], dtype=np.float64)
            summary[key] = float(np.nanmean(values)) if np.isfinite(values).any() else math.nan
            summary[f"{key}_sd"] = float(np.nanstd(values)) if np.isfinite(values).any() else math.nan
        out[group] = summary
    return out


def format_table(rows: list[dict[str, Any]], summary: dict[str, dict[str, float]]) -> str:
    """Per-model rows, then the mean over seeds of each group."""
    keys = [k for k in rows[0]["measures"] if not k.endswith("_scale")] + ["f_scale", "g_scale"]
    width = (
        max([len(r["name"]) for r in rows] + [len(f"mean {g} (n={int(s['n_models'])})") for g, s in summary.items()])
        + 2
    )
    header = "model".ljust(width) + "".join(k.rjust(max(len(k), 8) + 2) for k in keys)
    lines = [header, "-" * len(header)]

    def line(name: str, values: dict[str, float]) -> str:
        return name.ljust(width) + "".join(f"{values.get(k, math.nan):.4f}".rjust(max(len(k), 8) + 2) for k in keys)

    lines += [line(r["name"], r["measures"]) for r in rows]
    lines += ["-" * len(header)]
    lines += [line(f"mean {group} (n={int(s['n_models'])})", s) for group, s in summary.items()]
    return "\n".join(lines)


def json_safe(value: Any) -> Any:
    """NaN/inf -> None, recursively (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Command line entry point; returns what it writes to ``<out-dir>/<name>.json``."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", choices=ENVS, required=True)
    parser.add_argument(
        "--models",
        nargs="+",
        required=True,
        help="DHPG model zips: <algo>_seed<k>.zip or learning_curves.py / suite runs",
    )
    parser.add_argument("--name", help="output stem (default symmetry_<env>)")
    parser.add_argument("--n", type=int, default=4096, help="sampled states (and actions)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the samples")
    parser.add_argument("--max-speed", type=float, default=PENDULUM_MAX_SPEED, help="pendulum: ω range ±this")
    parser.add_argument("--grid", type=int, default=61, help="pendulum: contour grid points per axis")
    parser.add_argument("--no-untrained", action="store_true", help="skip the untrained (random init) references")
    parser.add_argument("--out-dir", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    name = args.name or f"symmetry_{args.env.replace('-', '_')}"
    th.set_num_threads(1)
    start = time.time()

    entries: list[tuple[str, str, Any, dict[str, Any]]] = []  # (name, group, model, info)
    for path in sorted(args.models):
        try:
            trained, untrained = load_models(path)
        except ValueError as error:
            print(f"skipped: {error}")
            continue
        algo, seed = split_name(path)
        info = dict(path=str(path), algo=algo, seed=seed, cls=type(trained).__name__)
        entries.append((Path(path).stem, algo, trained, dict(info, trained=True, timesteps=int(trained.num_timesteps))))
        if not args.no_untrained:
            entries.append(
                (f"{Path(path).stem} (untrained)", f"{algo} (untrained)", untrained, dict(info, trained=False))
            )
    if not entries:
        raise SystemExit("no DHPG model among --models")
    if args.env == MOUNTAIN_CAR:
        entries.append(("true homomorphism", "true homomorphism", true_homomorphism_model(), dict(trained=False)))

    states = PendulumStates() if args.env == PENDULUM else None
    layout = states.check_layout() if states is not None else None
    bounds = mountain_car_bounds() if args.env == MOUNTAIN_CAR else None
    rows: list[dict[str, Any]] = []
    for model_name, group, model, info in entries:
        expected = (4,) if args.env == MOUNTAIN_CAR else (3,)
        if model.observation_space.shape != expected:
            raise SystemExit(
                f"{model_name}: observation shape {model.observation_space.shape}, {args.env} has {expected}"
            )
        hmap = learned_map(model)
        if states is None:
            measures = mountain_car_measures(hmap, args.n, args.seed, bounds)
        else:
            measures = pendulum_measures(hmap, states, args.n, args.seed, args.max_speed)
        rows.append(dict(name=model_name, group=group, info=info, measures=measures, map=hmap))
    summary = summarize(rows)
    print(format_table(rows, summary))

    result: dict[str, Any] = dict(
        env=args.env,
        n=args.n,
        seed=args.seed,
        machine=machine(),
        models=[dict(name=r["name"], group=r["group"], **r["info"], measures=r["measures"]) for r in rows],
        mean_over_seeds=summary,
    )
    if states is not None:
        result.update(observation=layout, max_speed=args.max_speed)
        grid = pendulum_grid(states, args.grid, args.max_speed)
        # every trained model, one untrained model per algorithm
        shown, plotted = set(), []
        for row in rows:
            if row["info"]["trained"] or row["group"] not in shown:
                shown.add(row["group"])
                plotted.append(dict(title=row["name"], map=row["map"], measures=row["measures"]))
        png = plot_pendulum(plotted, grid, args.out_dir / f"{name}.png")
        result["figure"] = png.name
        print(f"wrote {png}")
        states.close()
    else:
        low, high = bounds  # type: ignore[misc]
        result["state_box"] = dict(low=low.tolist(), high=high.tolist())
    result["seconds"] = round(time.time() - start, 1)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    path = args.out_dir / f"{name}.json"
    path.write_text(json.dumps(json_safe(result), indent=2))
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
