"""
The authors' own agents, trained from their checkout on this package's environments (issue 46, item 0): the
run-level counterpart of ``check_authors_reference.py`` (which compares one update from the same state).

Their agent (``agents/hpg.py``'s ``HPGAgent``, ``agents/stochastic_hpg.py``'s ``StochasticHPGAgent``, ...) is imported
from the checkout and built from their yaml files (``cfgs/config.yaml``, ``cfgs/agent/<agent>.yaml``, the task
group's ``stddev_schedule``; ``pixel_obs: false``, ``device: cpu``); its transitions go through their own replay
(``utils/replay_buffer.py``: episode files, ``make_replay_loader`` with 0 workers: whole episodes only, n-step
windows inside them). The loop is this file's, written from their ``train.py``'s order of calls (not copied):

- their seeding (``utils.set_seed_everywhere(seed)``); the env reset with ``seed`` (train and evaluation envs
  alike, as their ``dmc.make(..., seed)``);
- at each agent step: ``act(obs, step, eval_mode=False)`` under ``torch.no_grad`` and their ``eval_mode``, then
  ``update(replay_iter, step)`` once ``step >= num_seed_frames / action_repeat`` (2000), then the env step;
- the env receives the action clipped to its box (dm_control's actuators clamp it; our env clips it), their
  replay stores it **unclipped**, as their ``ExtendedTimeStep`` does; the stored discount is
  ``time_step.discount or 1.0`` of their wrapper, i.e. 1 at every step, terminations included;
- evaluation every ``--eval-freq`` agent steps (and at the end): ``--eval-episodes`` episodes with
  ``act(..., eval_mode=True)``.

Recorded per evaluation: the mean return, the share of evaluation action components with ``|a| > 0.99``
(saturated), and for agents with an action encoder g the width of g's image over 33 probe actions on 256 states
of the run so far (``sb3_hpg.common.homomorphism.action_image_width``, out of 2 per abstract dimension: the
package's ``g_image_width``; ours logs it on replay batches). Also the share of stored action components outside
[-1, 1]. One JSON per run under ``results/run_records/<name>/authors_<agent>/``; a finished run is skipped when
started again (an interrupted one starts over: a run is ~10-30 min).

    git clone https://github.com/sahandrez/homomorphic_policy_gradient /work/ref/hpg   # checked at bf24c87
    OMP_NUM_THREADS=1 MUJOCO_GL=egl python benchmarks/authors_runs.py --hpg-path /work/ref/hpg --agent hpg \\
        --env DMC-cartpole-swingup-v0 --seeds 900 901 902 903 --steps 20000 --name pilot_cartpole_authors
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from authors_reference_common import import_authors
from common import machine

from sb3_hpg.common.homomorphism import action_image_width, action_probe_points

BENCHMARKS = Path(__file__).resolve().parent
RECORDS = BENCHMARKS / "results" / "run_records"
#: --agent -> (module, class) in the checkout
AGENTS: dict[str, tuple[str, str]] = {
    "hpg": ("agents.hpg", "HPGAgent"),
    "stochastichpg": ("agents.stochastic_hpg", "StochasticHPGAgent"),
    "sac": ("agents.sac", "SACAgent"),
    "drqv2": ("agents.drqv2", "DrQV2Agent"),
}
SATURATED = 0.99
N_PROBE_ACTIONS = 33
N_WIDTH_STATES = 256


def authors_config(hpg_path: Path, agent: str, task_group: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """
    Their run configuration for state observations on the CPU: ``cfgs/config.yaml`` with ``cfgs/agent/<agent>.yaml``
    and the task group's ``stddev_schedule`` (``cfgs/task/<task_group>.yaml``), ``${key}`` interpolations resolved
    from the top level, then ``overrides`` (agent keys or top-level keys).

    :return: the top-level keys, with the agent's constructor arguments under ``"agent"``
    """
    config = yaml.safe_load((hpg_path / "cfgs" / "config.yaml").read_text())
    config.pop("defaults", None)
    config.pop("hydra", None)
    config.update(yaml.safe_load((hpg_path / "cfgs" / "task" / f"{task_group}.yaml").read_text()))
    config.pop("defaults", None)
    agent_file = yaml.safe_load((hpg_path / "cfgs" / "agent" / f"{agent}.yaml").read_text())
    agent_args = dict(agent_file["agent"])
    config.update(pixel_obs=False, device="cpu")
    for key, value in overrides.items():
        if key in agent_args:
            agent_args[key] = value
        elif key in config:
            config[key] = value
        else:
            raise SystemExit(f"--set {key}: not a key of their config.yaml or agent/{agent}.yaml")

    def resolve(value: Any) -> Any:
        if isinstance(value, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", value):
            return float(value)  # YAML 1.1 reads 1e-4 as a string; OmegaConf (their loader) as a float
        if isinstance(value, str):
            match = re.fullmatch(r"\$\{(\w+)\}", value)
            if match:
                if match.group(1) not in config:
                    raise SystemExit(f"cannot resolve {value} of agent/{agent}.yaml")
                return config[match.group(1)]
        return value

    config = {key: resolve(value) for key, value in config.items()}
    agent_args = {key: resolve(resolve(value)) for key, value in agent_args.items() if key != "_target_"}
    if agent_args.get("pixel_obs"):
        raise SystemExit("this harness runs state observations only")
    return {**config, "agent": agent_args}


class TimeStep(dict):
    """What their ``ReplayBufferStorage.add`` reads: ``step[name]`` and ``last()``."""

    def __init__(self, last: bool, **values: Any) -> None:
        super().__init__(**values)
        self._last = last

    def last(self) -> bool:
        return self._last


def evaluate(agent: Any, utils: Any, env: gym.Env, episodes: int, step: int) -> tuple[list[float], float]:
    """Their evaluation: ``act(obs, step, eval_mode=True)``; the returns and the share of saturated components."""
    returns, actions = [], []
    for _ in range(episodes):
        obs, _ = env.reset()
        done, total = False, 0.0
        while not done:
            with th.no_grad(), utils.eval_mode(agent):
                action = agent.act(obs, step, eval_mode=True)
            actions.append(action)
            obs, reward, terminated, truncated, _ = env.step(
                np.clip(action, env.action_space.low, env.action_space.high)
            )
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns, float((np.abs(np.stack(actions)) > SATURATED).mean())


def g_image_width(agent: Any, states: np.ndarray) -> float | None:
    """The width of g(s, .)'s image over the probe actions (``None``: the agent has no action encoder)."""
    encoder = getattr(agent, "action_encoder", None)
    if encoder is None:
        return None
    state = th.as_tensor(states, dtype=th.float32)
    probes = action_probe_points(agent.action_dim, N_PROBE_ACTIONS)
    with th.no_grad():
        image = th.stack([encoder(state, probe.expand(len(state), -1)) for probe in probes])
    return float(action_image_width(image).mean())


def train(args: argparse.Namespace, seed: int, output: Path) -> dict[str, Any]:
    """One run of their agent; writes and returns its record."""
    modules = import_authors(args.hpg_path, [AGENTS[args.agent][0], "utils.replay_buffer", "utils.utils"])
    agent_module, replay, utils = (
        modules[name] for name in (AGENTS[args.agent][0], "utils.replay_buffer", "utils.utils")
    )
    from dm_env import specs

    overrides = {key: ast.literal_eval(value) for key, value in (item.split("=", 1) for item in args.set)}
    config = authors_config(args.hpg_path, args.agent, args.task_group, overrides)
    env, eval_env = gym.make(args.env), gym.make(args.env)
    if not isinstance(env.action_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        raise SystemExit(f"{args.env}: the harness needs vector observations and a Box action space")
    utils.set_seed_everywhere(seed)
    agent_args = dict(config["agent"], obs_shape=env.observation_space.shape, action_shape=env.action_space.shape)
    agent = getattr(agent_module, AGENTS[args.agent][1])(**agent_args)
    seed_steps = config["num_seed_frames"] // config["action_repeat"]
    data_specs = (
        specs.Array(env.observation_space.shape, np.float32, "observation"),
        specs.Array(env.action_space.shape, np.float32, "action"),
        specs.Array((1,), np.float32, "reward"),
        specs.Array((1,), np.float32, "discount"),
    )
    record: dict[str, Any] = {
        "agent": f"{AGENTS[args.agent][0]}.{AGENTS[args.agent][1]}",
        "env": args.env,
        "seed": seed,
        "steps": args.steps,
        "config": config,
        "harness": "benchmarks/authors_runs.py",
        "machine": machine(),
        "evaluations": [],
    }
    start = time.time()
    history = np.random.default_rng(seed)  # the states for g's width: a generator of its own (theirs untouched)
    seen: list[np.ndarray] = []
    outside = stored = 0
    with tempfile.TemporaryDirectory() as buffer_dir:
        storage = replay.ReplayBufferStorage(data_specs, Path(buffer_dir))
        loader = replay.make_replay_loader(
            Path(buffer_dir), config["replay_buffer_size"], config["batch_size"], 0, False, config["nstep"],
            config["discount"],
        )  # fmt: skip
        replay_iter = None
        obs, _ = env.reset(seed=seed)
        eval_env.reset(seed=seed)
        zero_action = np.zeros(env.action_space.shape, np.float32)
        storage.add(TimeStep(False, observation=obs, action=zero_action, reward=0.0, discount=1.0))
        for step in range(args.steps + 1):
            if step > 0 and (step % args.eval_freq == 0 or step == args.steps):
                returns, saturated = evaluate(agent, utils, eval_env, args.eval_episodes, step)
                states = np.stack(seen)[history.integers(0, len(seen), N_WIDTH_STATES)]
                entry = {
                    "step": step,
                    "mean_return": float(np.mean(returns)),
                    "returns": returns,
                    "saturated_action_fraction": saturated,
                    "g_image_width": g_image_width(agent, states),
                    "stored_actions_outside_box": outside / max(stored, 1),
                    "minutes": (time.time() - start) / 60,
                }
                record["evaluations"].append(entry)
                print(
                    f"{args.agent} {args.env} seed {seed} step {step}: return {entry['mean_return']:.1f}, saturated "
                    f"{saturated:.2f}, g width {entry['g_image_width']}, {entry['minutes']:.1f} min",
                    flush=True,
                )
            if step == args.steps:
                break
            with th.no_grad(), utils.eval_mode(agent):
                action = agent.act(obs, step, eval_mode=False)
            if step >= seed_steps:
                if replay_iter is None:
                    replay_iter = iter(loader)
                agent.update(replay_iter, step)
            seen.append(np.asarray(obs, np.float32))
            obs, reward, terminated, truncated, _ = env.step(
                np.clip(action, env.action_space.low, env.action_space.high)
            )
            outside += int((np.abs(action) > 1.0).sum())
            stored += action.size
            last = terminated or truncated
            storage.add(TimeStep(last, observation=obs, action=action, reward=float(reward), discount=1.0))
            if last:
                obs, _ = env.reset()
                storage.add(TimeStep(False, observation=obs, action=zero_action, reward=0.0, discount=1.0))
    record["minutes"] = (time.time() - start) / 60
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(record, indent=1, default=str))
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hpg-path", type=Path, required=True, help="checkout of the authors' code")
    parser.add_argument("--agent", choices=sorted(AGENTS), default="hpg")
    parser.add_argument("--env", default="DMC-cartpole-swingup-v0", help="a gymnasium id of hpg_envs (states)")
    parser.add_argument("--task-group", default="easy", help="cfgs/task/<group>.yaml for stddev_schedule")
    parser.add_argument("--seeds", nargs="+", type=int, default=[900])
    parser.add_argument("--steps", type=int, default=20_000, help="agent steps")
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--set", nargs="*", default=[], help="KEY=VALUE (Python literal) of their config or agent")
    parser.add_argument("--name", required=True, help="results/run_records/<name>/authors_<agent>/")
    args = parser.parse_args(argv)
    import hpg_envs  # noqa: F401  (registers the ids)

    th.set_num_threads(1)
    for seed in args.seeds:
        output = RECORDS / args.name / f"authors_{args.agent}" / f"{args.env}_seed{seed}.json"
        if output.exists():
            print(f"{output}: done, skipped")
            continue
        train(args, seed, output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
