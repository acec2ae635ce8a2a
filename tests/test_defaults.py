"""The defaults chosen by measurement are what README.md's table says they are."""

import ast
import inspect
import re
from pathlib import Path

import pytest

from sb3_hpg import HomomorphicSAC, HomomorphicTD3
from sb3_hpg.common.off_policy import AbstractSideOptions

README = Path(__file__).resolve().parents[1] / "README.md"
ROW = re.compile(r"^\| `(HomomorphicTD3|HomomorphicSAC)` \| `(\w+)` \| `([^`]+)` \|")


def readme_defaults() -> list[tuple[str, str, object]]:
    section = README.read_text().split("### Defaults chosen by measurement", 1)[1].split("\n## ", 1)[0]
    rows = [ROW.match(line) for line in section.splitlines()]
    return [(m[1], m[2], ast.literal_eval(m[3])) for m in rows if m]


def test_readme_has_the_defaults_table() -> None:
    names = {(algo, name) for algo, name, _ in readme_defaults()}
    assert {
        ("HomomorphicSAC", "abstract_policy"),
        ("HomomorphicSAC", "lifting_coef"),
        ("HomomorphicSAC", "detach_abstract_critic_inputs"),
        ("HomomorphicTD3", "detach_abstract_critic_inputs"),
        ("HomomorphicSAC", "action_spread_coef"),
        ("HomomorphicTD3", "action_spread_coef"),
    } <= names


@pytest.mark.parametrize("algo, name, value", readme_defaults())
def test_default_matches_readme(algo: str, name: str, value: object) -> None:
    cls = {"HomomorphicTD3": HomomorphicTD3, "HomomorphicSAC": HomomorphicSAC}[algo]
    parameters = inspect.signature(cls.__init__).parameters
    if name in parameters and parameters[name].default is None and name in cls.default_tables["states"]:
        # a table-driven argument: every table that a user meets on states or pixels by default has the value
        assert cls.default_tables["states"][name] == value == cls.default_tables["paper"][name]
    elif name in parameters:
        assert parameters[name].default == value
    else:  # an option of the abstract side (both algorithms take it through **kwargs)
        assert AbstractSideOptions.__dataclass_fields__[name].default == value
    model = cls("MlpPolicy", "Pendulum-v1", buffer_size=10)
    assert getattr(model, name) == value
