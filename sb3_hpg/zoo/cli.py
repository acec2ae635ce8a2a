"""
The rl-zoo3 commands of ``sb3-hpg`` (rl-zoo3's command line with the sb3_hpg algorithms registered); the
``sb3-hpg`` command itself is :mod:`sb3_hpg.cli`, which adds ``suite``, ``report`` and ``visualize``
(:mod:`sb3_hpg.suite`). Nothing here imports :mod:`sb3_hpg.suite`.

::

    sb3-hpg train          [rl-zoo3 train flags]     # python -m rl_zoo3.train
    sb3-hpg optimize       [rl-zoo3 train flags]     # the same with -optimize (Optuna search)
    sb3-hpg enjoy          [rl-zoo3 enjoy flags]     # python -m rl_zoo3.enjoy
    sb3-hpg record-video   [rl-zoo3 record flags]    # python -m rl_zoo3.record_video
    sb3-hpg plot           [--save-dir DIR] [all_plots flags]   # rl_zoo3.plots.all_plots (evaluations)
    sb3-hpg plot-train     [--save-dir DIR] [plot_train flags]  # rl_zoo3.plots.plot_train (training episodes)
    sb3-hpg plot-from-file [plot_from_file flags]               # rl_zoo3.plots.plot_from_file
    sb3-hpg hyperparams    [ALGO]                    # where the default yaml files are

Every flag goes to rl-zoo3 unchanged, with these additions:

- the algorithms of :data:`sb3_hpg.zoo.algos.HPG_ALGOS` (``hpg_td3``, ``hpg_sac``, ``drqv2``, ``drq``, the
  baselines ``dbc``, ``deepmdp``, ``sac_ae``) are valid ``--algo`` values and their Optuna samplers are registered
  (:mod:`sb3_hpg.zoo.registration`); ``hpg_envs`` is always imported;
- ``train`` / ``optimize`` without ``-conf`` use ``zoo_hyperparams/{algo}.yml`` for the algorithms of
  :data:`sb3_hpg.zoo.algos.ZOO_ALGOS` (rl-zoo3 would look in its own ``hyperparams/`` folder);
- an env id that is not registered, a yaml file without an entry for the env, an unknown yaml key or a yaml
  string that does not evaluate stop with a one-line message (exit status 2) before anything is built;
- ``enjoy`` / ``record-video`` load off-policy models with a 64-transition replay buffer (rl-zoo3 asks for 1,
  which n-step buffers refuse, and nothing for the algorithms it does not know: their saved 1e6); ``enjoy`` adds ``--no-render`` for envs without a
  ``human`` render mode (all hpg_envs envs); ``record-video`` makes the env with the env kwargs the model was
  trained with (the yaml's ``env_kwargs`` too, which rl-zoo3's script ignores) and records one episode when no
  ``-n`` is given (rl-zoo3: 1000 steps; hpg_envs envs have no ``max_episode_steps`` in their spec, so the
  episode length comes from the env);
- ``plot`` / ``plot-train`` take ``--save-dir DIR``: save every figure there as PNG instead of showing it.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import runpy
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from sb3_hpg.zoo.exp_manager import ZooConfigError
from sb3_hpg.zoo.helpers import (
    INFERENCE_BUFFER_SIZE,
    PROG,
    ZOO_EVAL_FREQ,
    Command,
    check_env_id,
    dispatch,
    episode_length,
    has_flag,
    peek_flag,
    trained_env_kwargs,
)
from sb3_hpg.zoo.registration import (
    HPG_ALGOS,
    ZOO_ALGOS,
    default_config,
    hyperparams_dir_candidates,
    register,
)


@contextlib.contextmanager
def _argv(prog: str, args: Sequence[str]) -> Iterator[None]:
    saved = sys.argv
    sys.argv = [prog, *args]
    try:
        yield
    finally:
        sys.argv = saved


def _run(prog: str, function: Callable[[], Any], args: Sequence[str]) -> int:
    """Run an rl-zoo3 entry point that parses ``sys.argv``; argparse exits become return codes."""
    with _argv(prog, args):
        try:
            function()
        except SystemExit as exit_:
            return exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    return 0


def _import_gym_packages(args: Sequence[str]) -> None:
    for module in peek_flag(args, "--gym-packages", nargs="+") or []:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise ZooConfigError(f"--gym-packages: cannot import {module!r} ({error})") from error


class _InferenceLoader:
    """
    Stands in for an off-policy algorithm class in rl-zoo3's enjoy / record_video scripts: ``load`` with a
    small replay buffer (:data:`INFERENCE_BUFFER_SIZE`). rl-zoo3 loads the off-policy algorithms it knows with
    ``buffer_size=1`` (too small for an n-step buffer) and the others (hpg_td3, hpg_sac, drqv2, ...) with their
    saved size (1e6).
    """

    def __init__(self, algo_class: type) -> None:
        self.algo_class = algo_class

    def load(self, path: str, **kwargs: Any) -> Any:
        kwargs["buffer_size"] = max(int(kwargs.get("buffer_size", 1)), INFERENCE_BUFFER_SIZE)
        return self.algo_class.load(path, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.algo_class, name)


@contextlib.contextmanager
def _inference_loaders() -> Iterator[None]:
    from rl_zoo3.utils import ALGOS
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    saved = {algo: cls for algo, cls in ALGOS.items() if isinstance(cls, type) and issubclass(cls, OffPolicyAlgorithm)}
    ALGOS.update({algo: _InferenceLoader(cls) for algo, cls in saved.items()})  # type: ignore[misc]
    try:
        yield
    finally:
        ALGOS.update(saved)


def _prepare(args: Sequence[str]) -> None:
    register()
    _import_gym_packages(args)
    check_env_id(peek_flag(args, "--env"))


# ---------------------------------------------------------------------------- commands


def _with_default_conf(args: list[str]) -> list[str]:
    if has_flag(args, "-conf", "--conf-file"):
        return args
    algo = peek_flag(args, "--algo") or "ppo"
    if algo not in ZOO_ALGOS:
        return args  # rl-zoo3's own algorithms keep rl-zoo3's default folder
    path = default_config(algo)
    if path is None:
        searched = ", ".join(str(p) for p in hyperparams_dir_candidates())
        raise ZooConfigError(
            f"No default hyper-parameter file {algo}.yml found (searched {searched}); pass -conf FILE or set "
            "SB3_HPG_HYPERPARAMS to the zoo_hyperparams folder of the sb3_hpg repository"
        )
    print(f"{PROG}: using {path} (pass -conf to use another file)")
    return [*args, "-conf", str(path)]


def evaluation_note(args: Sequence[str]) -> str | None:
    """
    A warning when a training's ``-n`` ends before its first evaluation (``--eval-freq``, rl-zoo3's default every
    25,000 steps): rl-zoo3 then writes no ``evaluations.npz`` and ``sb3-hpg report`` has nothing to read.
    ``None`` when the run evaluates (or its length is the yaml's).
    """
    try:
        n = int(peek_flag(args, "-n", "--n-timesteps") or -1)
        freq = int(peek_flag(args, "--eval-freq") or ZOO_EVAL_FREQ)
    except ValueError:  # rl-zoo3's own parser reports it
        return None
    if n <= 0 or (0 < freq <= n) or has_flag(args, "-optimize", "--optimize-hyperparameters"):
        return None
    given = "--eval-freq" if has_flag(args, "--eval-freq") else "rl-zoo3's default --eval-freq"
    return (
        f"warning: -n {n} ends before the first evaluation ({given} {freq}"
        f"{': no evaluation' if freq <= 0 else ''}): no evaluations.npz for {PROG} report or plot; pass "
        f"--eval-freq {max(n // 10, 1)} for 10 evaluations"
    )


def cmd_train(args: list[str], prog: str = f"{PROG} train") -> int:
    _prepare(args)
    import rl_zoo3.train

    note = evaluation_note(args)
    if note is not None:
        print(f"{prog}: {note}", flush=True)

    from sb3_hpg.common.system import tune_malloc_for_training

    tune_malloc_for_training()  # a training process: keep freed tensor memory for the next steps

    return _run(prog, rl_zoo3.train.train, _with_default_conf(args))


def cmd_optimize(args: list[str]) -> int:
    if not has_flag(args, "-optimize", "--optimize-hyperparameters"):
        args = [*args, "--optimize-hyperparameters"]
    return cmd_train(args, prog=f"{PROG} optimize")


def _env_has_render_mode(env_id: str, mode: str) -> bool:
    import gymnasium as gym

    spec = gym.spec(env_id)
    try:
        creator = (
            gym.envs.registration.load_env_creator(spec.entry_point)
            if isinstance(spec.entry_point, str)
            else spec.entry_point
        )
    except Exception:
        return True
    return mode in getattr(creator, "metadata", {}).get("render_modes", [mode])


def cmd_enjoy(args: list[str]) -> int:
    _prepare(args)
    import rl_zoo3.enjoy

    env_id = peek_flag(args, "--env") or "CartPole-v1"
    if not has_flag(args, "--no-render") and not _env_has_render_mode(env_id, "human"):
        print(f"{PROG}: {env_id} has no 'human' render mode: running with --no-render (see record-video)")
        args = [*args, "--no-render"]
    _model_run_dir(args)
    with _inference_loaders():
        return _run(f"{PROG} enjoy", rl_zoo3.enjoy.enjoy, args)


def _model_run_dir(args: Sequence[str]) -> Path | None:
    """
    The run folder (``<folder>/<algo>/<env>_<id>/<env>``) that enjoy / record-video will load, found as rl-zoo3
    does; a missing model raises :class:`ZooConfigError` (``None`` for rl-zoo3's ``rl-trained-agents`` default
    folder, where rl-zoo3's enjoy may download the model).
    """
    from huggingface_sb3 import EnvironmentName
    from rl_zoo3.utils import get_model_path

    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--env", type=EnvironmentName, default="CartPole-v1")
    parser.add_argument("-f", "--folder", default="rl-trained-agents")
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--exp-id", default=0, type=int)
    parser.add_argument("--load-best", action="store_true", default=False)
    parser.add_argument("--load-checkpoint", type=int)
    parser.add_argument("--load-last-checkpoint", action="store_true", default=False)
    known, _ = parser.parse_known_args(list(args))
    try:
        _, _, log_path = get_model_path(
            known.exp_id,
            known.folder,
            known.algo,
            known.env,
            known.load_best,
            known.load_checkpoint,
            known.load_last_checkpoint,
        )
    except (AssertionError, ValueError) as error:
        if "rl-trained-agents" in known.folder:
            return None
        raise ZooConfigError(
            f"no trained {known.algo} model for {known.env.gym_id} in {known.folder}: {error}"
        ) from error
    return Path(log_path) / known.env


def cmd_record_video(args: list[str]) -> int:
    _prepare(args)
    env_id = peek_flag(args, "--env") or "CartPole-v1"
    run_dir = _model_run_dir(args)
    env_kwargs = None
    if not has_flag(args, "--env-kwargs"):
        env_kwargs = trained_env_kwargs(run_dir)
        if env_kwargs:
            args = [*args, "--env-kwargs", *(f"{key}:{value!r}" for key, value in env_kwargs.items())]
    if not has_flag(args, "-n", "--n-timesteps"):
        steps = episode_length(env_id, env_kwargs)
        print(f"{PROG}: recording one episode of {env_id}: {steps} steps (-n to change)")
        args = [*args, "-n", str(steps)]
    with _inference_loaders():
        return _run(f"{PROG} record-video", lambda: runpy.run_module("rl_zoo3.record_video", run_name="__main__"), args)


def _import_plots() -> ModuleType:
    """
    ``rl_zoo3.plots``. rl-zoo3 imports rliable optionally (``except ImportError``), but a broken rliable install
    fails with other errors (e.g. arch 7.2 with pandas 3: ``TypeError`` at import): then retry without rliable
    (its plots, ``plot-from-file -r/-iqm/-vs``, are disabled) instead of failing every plot command.
    """
    try:
        return importlib.import_module("rl_zoo3.plots")
    except ImportError:
        raise
    except Exception as error:
        print(
            f"{PROG}: warning: rliable could not be imported ({type(error).__name__}: {error}); rliable plots are off"
        )
        for name in [n for n in sys.modules if n == "rl_zoo3.plots" or n.startswith("rl_zoo3.plots.")]:
            del sys.modules[name]
        sys.modules["rliable"] = None  # type: ignore[assignment]  # makes `from rliable import ...` an ImportError
        return importlib.import_module("rl_zoo3.plots")


def _save_figures(save_dir: str | None, function: Callable[[], Any], prog: str, args: list[str]) -> int:
    import matplotlib

    if save_dir is not None:
        matplotlib.use("Agg", force=True)
        os.makedirs(save_dir, exist_ok=True)  # before the run: e.g. `plot -o DIR/results` writes there
    from matplotlib import pyplot as plt

    before = set(plt.get_fignums())
    code = _run(prog, function, args)
    if save_dir is not None and code == 0:
        os.makedirs(save_dir, exist_ok=True)
        for number in plt.get_fignums():
            if number in before:
                continue
            figure = plt.figure(number)
            name = "".join(c if c.isalnum() or c in "-_." else "_" for c in (figure.get_label() or f"figure_{number}"))
            path = os.path.join(save_dir, f"{name}.png")
            figure.savefig(path, bbox_inches="tight")
            print(f"{PROG}: saved {path}")
            plt.close(figure)
    return code


def _split_save_dir(args: list[str]) -> tuple[str | None, list[str]]:
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--save-dir", default=None)
    known, rest = parser.parse_known_args(args)
    return known.save_dir, rest


def cmd_plot(args: list[str]) -> int:
    register()
    save_dir, args = _split_save_dir(args)
    if save_dir is not None and not has_flag(args, "--no-display"):
        args = [*args, "--no-display"]
    return _save_figures(save_dir, _import_plots().all_plots, f"{PROG} plot", args)


def cmd_plot_train(args: list[str]) -> int:
    register()
    save_dir, args = _split_save_dir(args)
    return _save_figures(save_dir, _import_plots().plot_train, f"{PROG} plot-train", args)


def cmd_plot_from_file(args: list[str]) -> int:
    return _run(f"{PROG} plot-from-file", _import_plots().plot_from_file, args)


def cmd_hyperparams(args: list[str]) -> int:
    parser = argparse.ArgumentParser(prog=f"{PROG} hyperparams", description="Print the default yaml files")
    parser.add_argument("algo", nargs="?", choices=ZOO_ALGOS)
    try:
        known = parser.parse_args(args)
    except SystemExit as exit_:
        return int(exit_.code or 0)
    for algo in [known.algo] if known.algo else ZOO_ALGOS:
        path = default_config(algo)
        print(f"{algo}: {path if path else 'not found'}")
    return 0


#: The rl-zoo3 commands (:mod:`sb3_hpg.cli` adds the suite's)
COMMANDS: dict[str, Command] = {
    "train": (cmd_train, "train an agent (rl_zoo3.train)"),
    "optimize": (cmd_optimize, "hyper-parameter search with Optuna (rl_zoo3.train -optimize)"),
    "enjoy": (cmd_enjoy, "run / evaluate a trained agent (rl_zoo3.enjoy)"),
    "record-video": (cmd_record_video, "record a video of a trained agent (rl_zoo3.record_video)"),
    "plot": (cmd_plot, "evaluation curves of several algorithms (rl_zoo3.plots.all_plots) [--save-dir DIR]"),
    "plot-train": (
        cmd_plot_train,
        "training curves from the monitor files (rl_zoo3.plots.plot_train) [--save-dir DIR]",
    ),
    "plot-from-file": (cmd_plot_from_file, "plots from an all_plots pickle (rl_zoo3.plots.plot_from_file)"),
    "hyperparams": (cmd_hyperparams, "print the paths of the default yaml files"),
}


def notes() -> list[str]:
    """The lines after the command list in ``sb3-hpg --help``."""
    return [
        f"'{PROG} COMMAND -h' lists the flags of a command (rl-zoo3's own). Algorithms added to rl-zoo3: "
        f"{', '.join(HPG_ALGOS)};",
        f"default -conf for {', '.join(ZOO_ALGOS)}: zoo_hyperparams/{{algo}}.yml.",
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """The rl-zoo3 commands only (:data:`COMMANDS`); the ``sb3-hpg`` command is :func:`sb3_hpg.cli.main`."""
    return dispatch(COMMANDS, argv, notes())


if __name__ == "__main__":
    sys.exit(main())
