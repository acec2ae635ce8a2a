"""
Sphinx directives that generate parts of the sb3_hpg documentation from the code, so that the pages cannot drift
from it:

- ``.. hpg-options:: sb3_hpg.HomomorphicSAC`` -- every constructor option of an algorithm in one table (its own
  arguments, those it passes on to its base classes, the options of the abstract side and the policy's
  ``policy_kwargs``), with the default and the description from the docstring that documents it;
- ``.. hpg-env-table::`` -- every environment id that ``import hpg_envs`` registers with gymnasium, with its
  observation and action spaces, from ``docs/_ext/env_table.json`` (building every env takes seconds to minutes, so
  ``python docs/_ext/hpg_docs.py --write-env-table`` writes the spaces once; the build warns, an error under ``-W``,
  where the file's ids are not the registry's);
- ``.. hpg-cli-commands::`` -- the verbs of ``sb3-hpg`` (``sb3_hpg.cli.COMMANDS``);
- ``.. hpg-zoo-algos::`` -- the algorithms ``sb3-hpg`` adds to rl-zoo3 (``sb3_hpg.zoo.algos.HPG_ALGOS``).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import json
import re
from pathlib import Path
from typing import Any

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

SKIPPED_ARGUMENTS = {"self", "policy", "env", "_init_setup_model", "observation_space", "action_space", "lr_schedule"}
_PARAM = re.compile(r"^:param (\w+):\s*(.*)$")


def docstring_params(obj: Any) -> dict[str, str]:
    """The ``:param name: text`` entries of an object's docstring (continuation lines joined)."""
    params: dict[str, list[str]] = {}
    current = None
    for line in (inspect.getdoc(obj) or "").splitlines():
        match = _PARAM.match(line)
        if match:
            current = match.group(1)
            params[current] = [match.group(2)]
        elif current is not None and line.startswith(" ") and line.strip():
            params[current].append(line.strip())
        else:
            current = None
    return {name: " ".join(text).strip() for name, text in params.items()}


def constructor_chain(cls: type) -> list[tuple[type, inspect.Signature]]:
    """The ``__init__`` signatures a keyword argument of ``cls(...)`` can reach: ``cls``'s own, then, while the
    current one takes ``**kwargs``, the next class of the MRO that defines ``__init__``."""
    chain = []
    for klass in cls.__mro__:
        if "__init__" not in vars(klass) or klass is object:
            continue
        signature = inspect.signature(klass.__init__)
        chain.append((klass, signature))
        if not any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values()):
            break
    return chain


def _format_default(value: Any) -> str:
    if value is inspect.Parameter.empty:
        return "required"
    if isinstance(value, type):
        return f"``{value.__name__}``"
    if callable(value):
        return f"``{getattr(value, '__name__', repr(value))}``"
    return f"``{value!r}``"


def _doc_of(name: str, classes: list[type]) -> tuple[str, str]:
    for klass in classes:
        text = docstring_params(klass).get(name)
        if text:
            return text, klass.__name__
    return "", ""


def _escape_cell(text: str) -> str:
    return text.replace("|", "\\|") if text else "(no description)"


@functools.cache
def _auto_model(cls: type) -> Any:
    """A model of ``cls`` with ``defaults="auto"`` on a state task (not set up: no networks are built); ``None`` for
    an algorithm without state observations (SACAE)."""
    import gymnasium as gym

    if "MlpPolicy" not in getattr(cls, "policy_aliases", {}):
        return None
    return cls("MlpPolicy", gym.make("Pendulum-v1"), _init_setup_model=False)


def _table_default(cls: type, tables: dict[str, dict[str, Any]], name: str, signature_default: str) -> str:
    """
    The default cell: what ``defaults="auto"`` gives (its table's value on images and on vectors, or the signature's
    default where that table does not set the option), then every table's value that differs from it.
    """
    if not any(name in values for values in tables.values()):
        return signature_default
    images, vectors = getattr(cls, "auto_default_tables", ("paper", "states"))
    if signature_default == "``None``":  # resolved in __init__: what a model built with defaults="auto" holds
        resolved = getattr(_auto_model(cls), name, None)
        signature_default = signature_default if resolved is None else f"``{resolved!r}``"

    def value_in(table: str) -> str:
        values = tables.get(table, {})
        return f"``{values[name]!r}``" if name in values else signature_default

    auto = (
        value_in(images)
        if value_in(images) == value_in(vectors)
        else f"images {value_in(images)}, vectors {value_in(vectors)}"
    )
    others = [
        f"``{table}``: {value_in(table)}"
        for table in tables
        if value_in(table) not in (value_in(images), value_in(vectors))
    ]
    return f"``auto``: {auto}" + (f"; {'; '.join(others)}" if others else "")


def algorithm_options(cls: type) -> list[tuple[str, str, str, str]]:
    """Rows (option, default, description, documented by) of every constructor option of ``cls``."""
    from sb3_hpg.common.off_policy import AbstractSideOptions, HomomorphicOffPolicyMixin

    classes = list(cls.__mro__)
    tables: dict[str, dict[str, Any]] = getattr(cls, "default_tables", {}) or {}
    rows, seen = [], set()
    for _, signature in constructor_chain(cls):
        for name, parameter in signature.parameters.items():
            if (
                name in SKIPPED_ARGUMENTS
                or name in seen
                or parameter.kind in (parameter.VAR_KEYWORD, parameter.VAR_POSITIONAL)
            ):
                continue
            seen.add(name)
            default = _table_default(cls, tables, name, _format_default(parameter.default))
            text, source = _doc_of(name, classes)
            rows.append((name, default, text, source))
    if issubclass(cls, HomomorphicOffPolicyMixin):
        documented = docstring_params(AbstractSideOptions)
        for field in dataclasses.fields(AbstractSideOptions):
            if field.name in seen:
                continue
            seen.add(field.name)
            rows.append(
                (field.name, _format_default(field.default), documented.get(field.name, ""), "AbstractSideOptions")
            )
    return rows


def policy_options(cls: type) -> list[tuple[str, str, str, str]]:
    """Rows (policy_kwargs key, default, description, documented by) of the algorithm's policies."""
    aliases = cls.policy_aliases
    base = aliases.get("MlpPolicy", aliases.get("CnnPolicy"))
    rows, seen = [], set()
    for _, signature in constructor_chain(base):
        for name, parameter in signature.parameters.items():
            if (
                name in SKIPPED_ARGUMENTS
                or name in seen
                or parameter.kind in (parameter.VAR_KEYWORD, parameter.VAR_POSITIONAL)
            ):
                continue
            seen.add(name)
            defaults = []
            for alias, policy in aliases.items():
                for _, sig in constructor_chain(policy):
                    if name in sig.parameters:
                        defaults.append((alias, _format_default(sig.parameters[name].default)))
                        break
            if len({value for _, value in defaults}) > 1:
                default = "; ".join(f"{alias}: {value}" for alias, value in defaults)
            else:
                default = defaults[0][1]
            text, source = _doc_of(name, list(base.__mro__))
            rows.append((name, default, text, source))
    return rows


def list_table(header: tuple[str, ...], rows: list[tuple[str, ...]], widths: str) -> list[str]:
    lines = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", "   :class: hpg-options", ""]
    for row in [header, *rows]:
        first, *rest = row
        lines.append(f"   * - {_escape_cell(first)}")
        lines.extend(f"     - {_escape_cell(cell)}" for cell in rest)
    return lines


class OptionsDirective(SphinxDirective):
    """``.. hpg-options:: sb3_hpg.HomomorphicSAC``: every option of the algorithm in one place."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        module_name, _, class_name = self.arguments[0].rpartition(".")
        cls = getattr(importlib.import_module(module_name), class_name)
        rows = [(f"``{name}``", default, text, source) for name, default, text, source in algorithm_options(cls)]
        policy_rows = [(f"``{name}``", default, text, source) for name, default, text, source in policy_options(cls)]
        header = ("option", "default", "description", "documented by")
        lines = [
            f"Keyword arguments of ``{class_name}(policy, env, ...)`` (generated from the signatures and docstrings):",
            "",
            *list_table(header, rows, "18 20 52 10"),
            "",
            f"``policy_kwargs`` of ``{class_name}``'s policies ({', '.join(f'``{a}``' for a in cls.policy_aliases)}):",
            "",
            *list_table(("key", "default", "description", "documented by"), policy_rows, "18 20 52 10"),
        ]
        return self._parse(lines)

    def _parse(self, lines: list[str]) -> list[nodes.Node]:
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"<hpg-options {self.arguments[0]}>"), 0, container)
        return container.children


def _space(space: Any) -> str:
    from gymnasium import spaces

    if isinstance(space, spaces.Box):
        return f"Box{tuple(space.shape)} {space.dtype}"
    return str(space)


#: the committed spaces of the registered ids (``python docs/_ext/hpg_docs.py --write-env-table`` writes it)
ENV_TABLE = Path(__file__).resolve().with_name("env_table.json")
WRITE_COMMAND = "python docs/_ext/hpg_docs.py --write-env-table"


def registered_ids() -> list[str]:
    """Every gymnasium id whose entry point is in hpg_envs (``import hpg_envs`` only: no env is built)."""
    import gymnasium

    import hpg_envs  # noqa: F401

    return sorted(i for i, spec in gymnasium.registry.items() if str(spec.entry_point).startswith("hpg_envs."))


def registry_spaces() -> dict[str, dict[str, str]]:
    """id -> {"observation", "action"} of every id of :func:`registered_ids`, read from the built envs.

    DMC state, Rotate Suite and 3D Mountain Car envs are built (no rendering happens at construction); the DMC pixel
    variants share one observation space, read from ``DMC-cartpole-swingup-pixels-v0``, and take their state twin's
    action space. Slow (every env is built): the docs read :data:`ENV_TABLE`, which this writes.
    """
    import gymnasium

    import hpg_envs

    ids = registered_ids()
    result: dict[str, dict[str, str]] = {}
    pixel_space = None
    for env_id in ids:
        spec = gymnasium.registry[env_id]
        kwargs = spec.kwargs or {}
        if str(spec.entry_point) == "hpg_envs.dmc:DMCEnv" and kwargs.get("pixels"):
            continue
        env = gymnasium.make(env_id)
        result[env_id] = {"observation": _space(env.observation_space), "action": _space(env.action_space)}
        env.close()
    for env_id in ids:
        spec = gymnasium.registry[env_id]
        kwargs = spec.kwargs or {}
        if str(spec.entry_point) == "hpg_envs.dmc:DMCEnv" and kwargs.get("pixels"):
            if pixel_space is None:
                env = gymnasium.make("DMC-cartpole-swingup-pixels-v0")
                pixel_space = _space(env.observation_space)
                env.close()
            twin = hpg_envs.dmc_env_id(kwargs["domain"], kwargs["task"])
            result[env_id] = {"observation": pixel_space, "action": result[twin]["action"]}
    return dict(sorted(result.items()))


def env_table_text(spaces: dict[str, dict[str, str]]) -> str:
    """The file's text: one id a line, sorted."""
    rows = [f" {json.dumps(env_id)}: {json.dumps(spaces[env_id], sort_keys=True)}" for env_id in sorted(spaces)]
    return "{\n" + ",\n".join(rows) + "\n}\n"


def read_env_table(path: Path = ENV_TABLE) -> dict[str, dict[str, str]]:
    return json.loads(path.read_text())


def env_table_mismatch(spaces: dict[str, dict[str, str]], ids: list[str]) -> str:
    """'' where the table holds exactly ``ids``, else what differs."""
    missing, extra = sorted(set(ids) - set(spaces)), sorted(set(spaces) - set(ids))
    if not missing and not extra:
        return ""
    return (
        f"{ENV_TABLE.name} does not hold the registered ids (registered, not in the file: {missing}; in the file, not "
        f"registered: {extra}): run {WRITE_COMMAND}"
    )


class EnvTableDirective(SphinxDirective):
    """``.. hpg-env-table::``: the registered hpg_envs ids with their spaces."""

    def run(self) -> list[nodes.Node]:
        import gymnasium

        self.env.note_dependency(str(ENV_TABLE))
        spaces = read_env_table()
        mismatch = env_table_mismatch(spaces, registered_ids())
        if mismatch:
            logger.warning(mismatch, location=self.get_location())
            return []
        dmc, others = [], []
        for env_id, entry in spaces.items():
            spec = gymnasium.registry[env_id]
            kwargs = spec.kwargs or {}
            if str(spec.entry_point) == "hpg_envs.dmc:DMCEnv":
                if not kwargs.get("pixels"):
                    pixel_id = env_id.replace("-v0", "-pixels-v0")
                    dmc.append(
                        (
                            f"``{env_id}``",
                            entry["observation"],
                            f"``{pixel_id}``",
                            spaces[pixel_id]["observation"],
                            entry["action"],
                        )
                    )
            else:
                others.append((f"``{env_id}``", entry["observation"], entry["action"], f"``{spec.entry_point}``"))
        lines = [
            f"{len(spaces)} ids are registered: {2 * len(dmc)} dm_control ids ({len(dmc)} tasks, states and pixels) "
            f"and {len(others)} others.",
            "",
            ".. rubric:: dm_control (``hpg_envs.dmc:DMCEnv``)",
            "",
            *list_table(("state id", "observation", "pixel id", "observation", "action"), dmc, "28 14 30 16 12"),
            "",
            ".. rubric:: Rotate Suite and 3D Mountain Car",
            "",
            *list_table(("id", "observation", "action", "entry point"), others, "30 25 15 30"),
        ]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source="<hpg-env-table>"), 0, container)
        return container.children


class CliCommandsDirective(SphinxDirective):
    """``.. hpg-cli-commands::``: the verbs of ``sb3-hpg`` with their one-line help."""

    def run(self) -> list[nodes.Node]:
        from sb3_hpg.cli import COMMANDS

        rows = [(f":ref:`sb3-hpg {name} <cli-{name}>`", help_text) for name, (_, help_text) in COMMANDS.items()]
        container = nodes.container()
        lines = list_table(("command", "what it does"), rows, "25 75")
        self.state.nested_parse(StringList(lines, source="<hpg-cli-commands>"), 0, container)
        return container.children


class ZooAlgosDirective(SphinxDirective):
    """``.. hpg-zoo-algos::``: zoo name -> class of the algorithms added to rl-zoo3."""

    def run(self) -> list[nodes.Node]:
        from sb3_hpg.zoo.algos import HPG_ALGOS, ZOO_ALGOS

        rows = [
            (f"``{name}``", f"``sb3_hpg.{cls.__name__}``", "yes" if name in ZOO_ALGOS else "no")
            for name, cls in HPG_ALGOS.items()
        ]
        container = nodes.container()
        lines = list_table(("``--algo``", "class", "default yaml in ``zoo_hyperparams/``"), rows, "25 45 30")
        self.state.nested_parse(StringList(lines, source="<hpg-zoo-algos>"), 0, container)
        return container.children


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_directive("hpg-options", OptionsDirective)
    app.add_directive("hpg-env-table", EnvTableDirective)
    app.add_directive("hpg-cli-commands", CliCommandsDirective)
    app.add_directive("hpg-zoo-algos", ZooAlgosDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


def main(argv: list[str] | None = None) -> int:
    """``--write-env-table``: build every registered env and write :data:`ENV_TABLE`; ``--check-env-table``: the
    same, but compare with the committed file (exit status 1 where they differ)."""
    import argparse
    import os
    import sys

    root = ENV_TABLE.parents[2]
    sys.path[:0] = [str(root), str(root / "envs")]
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = argparse.ArgumentParser(description=main.__doc__)
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write-env-table", action="store_true")
    group.add_argument("--check-env-table", action="store_true")
    args = parser.parse_args(argv)
    text = env_table_text(registry_spaces())
    if args.write_env_table:
        ENV_TABLE.write_text(text)
        print(f"wrote {ENV_TABLE} ({len(json.loads(text))} ids)")
        return 0
    if ENV_TABLE.exists() and ENV_TABLE.read_text() == text:
        print(f"{ENV_TABLE.name} is up to date ({len(json.loads(text))} ids)")
        return 0
    committed = read_env_table() if ENV_TABLE.exists() else {}
    built = json.loads(text)
    differing = sorted(i for i in set(built) | set(committed) if built.get(i) != committed.get(i))
    print(f"{ENV_TABLE.name} differs from the built envs at {differing}: run {WRITE_COMMAND}")
    return 1


if __name__ == "__main__":
    raise SystemExit(main())
