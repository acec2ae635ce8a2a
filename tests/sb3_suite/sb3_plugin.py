"""
pytest plugin for running Stable-Baselines3's own test files against sb3_hpg (see ``run_sb3_tests.py``).

Loaded with ``-p sb3_plugin`` before the test modules are imported, it

- rebinds ``stable_baselines3.SAC`` / ``stable_baselines3.TD3`` to ``HomomorphicSAC`` / ``HomomorphicTD3``, so
  that SB3's ``from stable_baselines3 import SAC, TD3`` picks up our classes (``SB3_HPG_ORIGINAL=1`` keeps SB3's
  own classes: the baseline);
- keeps only the SAC/TD3 cases: a test parametrized by algorithm classes is kept when one of them is SAC or TD3,
  a test without such a parameter when its body names ``SAC`` or ``TD3``;
- marks the known exceptions (``EXCEPTIONS``) as strict ``xfail`` with their reason and the exception they must
  raise, so that an exception that starts to pass, or fails in another way, is reported;
- adapts one helper of ``test_cnn.py`` (``ADAPTED``, with the reason), without weakening what it checks.

Nothing here is collected by sb3_hpg's own test run (the file name does not match ``test_*.py`` and it is not a
``conftest.py``).
"""

import os
from collections.abc import Callable
from typing import Any

import pytest
import stable_baselines3 as sb3
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm

ORIGINAL = os.environ.get("SB3_HPG_ORIGINAL") == "1"

if not ORIGINAL:
    from sb3_hpg import HomomorphicSAC, HomomorphicTD3

    sb3.SAC = HomomorphicSAC  # type: ignore[misc]
    sb3.TD3 = HomomorphicTD3  # type: ignore[misc]

SELECTED = (sb3.SAC, sb3.TD3)
SELECTED_NAMES = ("SAC", "TD3")


#: (file name, test name, predicate on the parameters, reason, exception the test must raise, condition)
EXCEPTIONS: list[tuple[str, str, Callable[[dict[str, Any]], bool], str, type[BaseException], Callable[[], bool]]] = [
    (
        "test_save_load.py",
        "test_save_load_policy",
        lambda p: p.get("use_sde") is True and p.get("model_class") is sb3.SAC,
        "gSDE is not supported by HomomorphicSAC (its constructor raises a ValueError saying so)",
        ValueError,
        lambda: not ORIGINAL,
    ),
    (
        "test_save_load.py",
        "test_save_load_replay_buffer",
        lambda p: True,
        "reads SB3's buffer arrays (replay_buffer.observations): NStepFrameStackReplayBuffer stores each frame "
        "once in a frame store, it has no observations array",
        AttributeError,
        lambda: not ORIGINAL,
    ),
    (
        "test_run.py",
        "test_offpolicy_multi_env",
        lambda p: p.get("model_class") is sb3.SAC,
        "uses gSDE (use_sde=True), which HomomorphicSAC does not support (its constructor raises a ValueError "
        "saying so)",
        ValueError,
        lambda: not ORIGINAL,
    ),
]


def check_td3_feature_extractor_differ(model: Any) -> None:
    """
    ``test_cnn.py``'s check that the actor's and the critic's target encoders are distinct, for an encoder
    initialised as DrQ-v2's ``weight_init``: its biases start at 0 and its LayerNorm at weight 1, bias 0 in every
    copy, so two distinct encoders hold equal (or, after a few Polyak steps, equal to 1e-5) 1-d parameters, and
    SB3's check (every pair must differ) compares two all-zero tensors. Here the 1-d parameters must not share
    memory, and every weight tensor (orthogonal random init) must differ, as in SB3; at least one pair is compared,
    so a shared or copied encoder still fails.
    """
    compared = 0
    for (key, actor_param), critic_param in zip(
        model.actor_target.named_parameters(), model.critic_target.parameters(), strict=False
    ):
        if "features_extractor" not in key:
            continue
        assert actor_param.data_ptr() != critic_param.data_ptr(), key
        if actor_param.dim() < 2:
            continue
        assert not th.allclose(actor_param, critic_param), key
        compared += 1
    assert compared > 0, "no encoder weight of the actor target was compared with the critic target's"


#: (file name, module attribute, replacement, reason): helpers of SB3's tests replaced for our classes.
ADAPTED: list[tuple[str, str, Callable[..., Any], str]] = [
    (
        "test_cnn.py",
        "check_td3_feature_extractor_differ",
        check_td3_feature_extractor_differ,
        "DrQ-v2's initialisation (zero biases, LayerNorm weights 1) gives two distinct encoders equal 1-d "
        "parameters; those must not share memory, and every weight tensor must still differ",
    ),
]


def _algorithm_classes(item: pytest.Item) -> set[type]:
    callspec = getattr(item, "callspec", None)
    values = callspec.params.values() if callspec is not None else []
    return {v for v in values if isinstance(v, type) and issubclass(v, BaseAlgorithm)}


def is_selected(item: pytest.Item) -> bool:
    """A SAC/TD3 case of SB3's tests."""
    classes = _algorithm_classes(item)
    if classes:
        return any(cls in classes for cls in SELECTED)
    function = getattr(item, "function", None)
    names = function.__code__.co_names if function is not None else ()
    return any(name in names for name in SELECTED_NAMES)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    selected, deselected = [], []
    for item in items:
        (selected if is_selected(item) else deselected).append(item)
    if deselected:
        config.hook.pytest_deselected(items=deselected)
    items[:] = selected
    conditions: dict[int, bool] = {}
    for item in items:
        if not ORIGINAL:
            for file_name, attribute, replacement, _ in ADAPTED:
                if item.path.name == file_name and hasattr(item.module, attribute):  # type: ignore[attr-defined]
                    setattr(item.module, attribute, replacement)  # type: ignore[attr-defined]
        params = item.callspec.params if hasattr(item, "callspec") else {}
        for index, (file_name, test_name, predicate, reason, raises, condition) in enumerate(EXCEPTIONS):
            if item.path.name != file_name or item.originalname != test_name or not predicate(params):  # type: ignore[attr-defined]
                continue
            if index not in conditions:
                conditions[index] = condition()
            if conditions[index]:
                item.add_marker(pytest.mark.xfail(reason=reason, raises=raises, strict=True))
