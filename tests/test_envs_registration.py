"""hpg_envs package: registered ids, cheap import, MUJOCO_GL default and the no-backend error."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import gymnasium as gym
import pytest
from dm_control import suite

import hpg_envs

ENVS_DIR = pathlib.Path(hpg_envs.__file__).resolve().parent


def run_python(code: str, **environment: str | None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ENVS_DIR.parent)}
    for key, value in environment.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)


def test_dmc_task_table_matches_the_installed_suite() -> None:
    listed = [(domain, task) for domain, tasks in hpg_envs.DMC_TASKS.items() for task in tasks]
    assert listed == list(suite.ALL_TASKS)


def test_every_id_is_registered_with_a_string_entry_point() -> None:
    assert len(hpg_envs.DMC_STATE_IDS) == len(hpg_envs.DMC_PIXEL_IDS) == len(suite.ALL_TASKS)
    assert len(hpg_envs.ROTATE_IDS) == 12 and hpg_envs.MOUNTAIN_CAR_IDS == (
        "MountainCar3D-v0",
        "MountainCar3D-pixels-v0",
    )
    for env_id in hpg_envs.ALL_IDS:
        spec = gym.spec(env_id)
        assert isinstance(spec.entry_point, str) and spec.entry_point.startswith("hpg_envs.")
        assert spec.max_episode_steps is None  # the envs truncate themselves (limit follows action_repeat)
    assert gym.spec("DMC-ball_in_cup-catch-v0").kwargs == {"domain": "ball_in_cup", "task": "catch", "pixels": False}
    assert gym.spec("DMC-cartpole-swingup_sparse-pixels-v0").kwargs["pixels"] is True
    assert gym.spec("Rotate-ellipsoid-hard-v0").kwargs == {"object_name": "ellipsoid", "level": "hard"}
    assert hpg_envs.dmc_env_id("walker", "run", pixels=True) == "DMC-walker-run-pixels-v0"
    assert hpg_envs.rotate_env_id("box", "easy") == "Rotate-box-easy-v0"


def test_import_is_cheap_sets_mujoco_gl_and_never_imports_sb3_hpg() -> None:
    code = (
        "import sys, os, hpg_envs\n"
        "heavy = [m for m in ('dm_control', 'mujoco', 'torch', 'stable_baselines3', 'sb3_hpg') if m in sys.modules]\n"
        "print(os.environ['MUJOCO_GL'], heavy)\n"
        "import gymnasium as gym\n"
        "for env_id in ('DMC-cartpole-swingup-v0', 'Rotate-box-easy-v0', 'MountainCar3D-pixels-v0'):\n"
        "    gym.make(env_id).reset(seed=0)\n"
        "print('sb3_hpg' in sys.modules)\n"
    )
    result = run_python(code, MUJOCO_GL=None)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split("\n")[:2] == ["egl []", "False"]
    preset = run_python("import os, hpg_envs; print(os.environ['MUJOCO_GL'])", MUJOCO_GL="osmesa")
    assert preset.stdout.strip() == "osmesa"  # a user's choice is kept


def test_package_sources_do_not_import_sb3_hpg() -> None:
    for source in ENVS_DIR.glob("*.py"):
        text = source.read_text()
        assert "import sb3_hpg" not in text and "from sb3_hpg" not in text, source


def test_missing_gl_backend_error_names_the_fix() -> None:
    code = "import hpg_envs, gymnasium as gym\ngym.make('DMC-cartpole-swingup-pixels-v0')\n"
    result = run_python(code, MUJOCO_GL="no-such-backend")
    assert result.returncode != 0
    assert "RenderingBackendError" in result.stderr
    for fix in ("libegl1", "MUJOCO_GL=egl", "MUJOCO_GL=osmesa", "libosmesa6"):
        assert fix in result.stderr


def test_state_envs_run_with_rendering_disabled() -> None:
    code = (
        "import hpg_envs, gymnasium as gym\nenv = gym.make('DMC-cartpole-swingup-v0')\nenv.reset(seed=0)\nprint('ok')\n"
    )
    result = run_python(code, MUJOCO_GL="disable")
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr


def test_lazy_class_access() -> None:
    from hpg_envs.dmc import DMCEnv
    from hpg_envs.mountain_car import MountainCar3DEnv
    from hpg_envs.rotate import RotateEnv

    assert hpg_envs.DMCEnv is DMCEnv and hpg_envs.RotateEnv is RotateEnv
    assert hpg_envs.MountainCar3DEnv is MountainCar3DEnv
    with pytest.raises(AttributeError):
        _ = hpg_envs.NoSuchEnv
