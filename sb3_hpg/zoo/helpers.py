"""
What the ``sb3-hpg`` commands share: reading rl-zoo3 flags, checking env ids, the env kwargs of a trained run,
the replay buffer size of models loaded for inference, and the dispatch of a command table.

Below both :mod:`sb3_hpg.zoo.cli` (the rl-zoo3 commands) and :mod:`sb3_hpg.suite` (suite / report / visualize),
above nothing of theirs: the top-level dispatcher :mod:`sb3_hpg.cli` sits on both.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sb3_hpg.zoo.exp_manager import ZooConfigError

PROG = "sb3-hpg"

#: Replay buffer size of models loaded by enjoy / record-video / visualize: rl-zoo3 asks for 1 transition, which
#: an n-step buffer (NStepFrameStackReplayBuffer) refuses; 64 covers any n-step window and costs nothing (lazy
#: storage)
INFERENCE_BUFFER_SIZE = 64

#: rl-zoo3's evaluation frequency (steps) when ``--eval-freq`` is not given
ZOO_EVAL_FREQ = 25_000

#: A command: a function of its arguments returning the exit status, and a one-line help
Command = tuple[Callable[[list[str]], int], str]


def has_flag(args: Sequence[str], *flags: str) -> bool:
    """Whether ``args`` contains one of ``flags`` (``--flag`` or ``--flag=value``)."""
    return any(arg == flag or arg.startswith(flag + "=") for arg in args for flag in flags)


def peek_flag(args: Sequence[str], *flags: str, nargs: str | None = None, action: str | None = None) -> Any:
    """The value of one rl-zoo3 flag in ``args`` (``None`` if absent), without touching the rest."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    if action is not None:
        parser.add_argument(*flags, dest="value", action=action, default=None)
    else:
        parser.add_argument(*flags, dest="value", nargs=nargs, default=None)
    known, _ = parser.parse_known_args(list(args))
    return known.value


def check_env_id(env_id: str | None) -> None:
    """Raise :class:`ZooConfigError` (with close matches) unless ``env_id`` is a registered gymnasium id."""
    import gymnasium as gym

    if env_id is None or env_id in gym.registry:
        return
    matches = difflib.get_close_matches(env_id, list(gym.registry), n=3)
    hint = f"; did you mean {', '.join(matches)}?" if matches else ""
    raise ZooConfigError(
        f"--env {env_id}: not a registered gymnasium env id{hint} "
        "(hpg_envs ids: DMC-{domain}-{task}[-pixels]-v0, Rotate-{object}-{level}-v0, MountainCar3D[-pixels]-v0; "
        "other packages: --gym-packages MODULE)"
    )


def trained_env_kwargs(run_dir: Path | None) -> dict[str, Any] | None:
    """
    The env kwargs of a trained run (``run_dir`` = ``<run folder>/<env>``): its config.yml ``env_kwargs``, replaced
    by args.yml's (as rl-zoo3's enjoy); ``None`` for ``None``.
    """
    import yaml

    if run_dir is None:
        return None
    env_kwargs: dict[str, Any] = {}
    config = run_dir / "config.yml"
    if config.is_file():
        with open(config) as file:
            env_kwargs.update(yaml.load(file, Loader=yaml.UnsafeLoader).get("env_kwargs") or {})
    args_file = run_dir / "args.yml"
    if args_file.is_file():
        with open(args_file) as file:
            cli_env_kwargs = yaml.load(file, Loader=yaml.UnsafeLoader).get("env_kwargs")
        if cli_env_kwargs is not None:
            env_kwargs = dict(cli_env_kwargs)
    return env_kwargs


def episode_length(env_id: str, env_kwargs: dict[str, Any] | None = None, default: int = 1000) -> int:
    """
    Steps of one episode of ``env_id``: the ``TimeLimit`` of ``gymnasium.make`` if any, else the env's own
    ``max_episode_steps`` attribute (hpg_envs: their specs have none, the envs truncate themselves), else ``default``.
    """
    import gymnasium as gym

    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        wrapper: Any = env
        while isinstance(wrapper, gym.Wrapper):
            if isinstance(wrapper, gym.wrappers.TimeLimit):
                return int(wrapper._max_episode_steps)
            wrapper = wrapper.env
        steps = getattr(env.unwrapped, "max_episode_steps", None)
        return int(steps) if steps else default
    finally:
        env.close()


def usage(commands: dict[str, Command], notes: Sequence[str] = (), prog: str = PROG) -> str:
    """The usage text of a command table."""
    lines = [f"usage: {prog} COMMAND [flags ...]", "", "commands:"]
    lines += [f"  {name:<15} {help_}" for name, (_, help_) in commands.items()]
    return "\n".join([*lines, *(["", *notes] if notes else [])])


def dispatch(
    commands: dict[str, Command], argv: Sequence[str] | None, notes: Sequence[str] = (), prog: str = PROG
) -> int:
    """
    Run the command that ``argv`` (default ``sys.argv[1:]``) names; a :class:`ZooConfigError` (bad input: its
    message says why) becomes one line on stderr and exit status 2.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(usage(commands, notes, prog))
        return 0 if args else 2
    command, rest = args[0], args[1:]
    if command not in commands:
        matches = difflib.get_close_matches(command, list(commands), n=1)
        hint = f" (did you mean {matches[0]!r}?)" if matches else ""
        print(f"{prog}: error: unknown command {command!r}{hint}\n\n{usage(commands, notes, prog)}", file=sys.stderr)
        return 2
    try:
        return commands[command][0](rest)
    except ZooConfigError as error:
        print(f"{prog} {command}: error: {error}", file=sys.stderr)
        return 2
