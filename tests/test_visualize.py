"""``sb3-hpg visualize`` on a tiny HomomorphicSAC / HomomorphicTD3 run of ``MountainCar3D-v0`` (a few hundred steps)."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
import torch as th
from suite_helpers import ENV_ID, tiny_train_flags

from sb3_hpg.cli import main
from sb3_hpg.suite.visualize import logged_curve, pca, value_equivalence_curve


def train(folder, algo: str, tb=None) -> str:
    args = [
        "train",
        "--algo",
        algo,
        "--env",
        ENV_ID,
        "-f",
        str(folder),
        "-n",
        "200",
        "--seed",
        "0",
        "--log-interval",
        "1",
        *tiny_train_flags(100, buffer_size=500),
        *(["lifting_samples:4", "diagnostics_interval:4"] if algo == "hpg_sac" else []),
        *(["-tb", str(tb)] if tb else []),
    ]
    output = io.StringIO()
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        with contextlib.redirect_stdout(output):
            assert main(args) == 0
    finally:
        th.set_num_threads(threads)
    return output.getvalue()


@pytest.mark.parametrize("algo", ["hpg_sac", "hpg_td3"])
def test_visualize_tiny_run(tmp_path, algo):
    tb = tmp_path / "tb" if algo == "hpg_sac" else None
    output = train(tmp_path, algo, tb)
    run = tmp_path / algo / f"{ENV_ID}_1"
    if algo == "hpg_td3":  # no tensorboard: the curve comes from the SB3 tables of a log file
        (run / "suite_attempt1.log").write_text(output)
    out = tmp_path / "figures"
    args = ["visualize", "--run", str(run), "--out", str(out), "--steps", "150", "--trajectory-length", "30"]
    assert main([*args, *(["--tb", str(tb)] if tb else [])]) == 0
    for name in ("latent_pca.png", "latent_trajectories.png", "value_equivalence_error.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    data = np.load(out / "latents.npz")
    assert data["states"].shape == (150, 4)  # MountainCar3D: s = E(o) = o (flatten)
    assert data["abstract_states"].shape[0] == 150 and np.isfinite(data["q"]).all() and np.isfinite(data["q_bar"]).all()
    assert data["trajectory_0"].shape[1] == data["abstract_states"].shape[1]

    # Q and Q_bar are the model's: recompute them from the saved s and actions
    from sb3_hpg import HomomorphicSAC, HomomorphicTD3

    model = {"hpg_sac": HomomorphicSAC, "hpg_td3": HomomorphicTD3}[algo].load(run / f"{ENV_ID}.zip", device="cpu")
    with th.no_grad():
        states = th.as_tensor(data["states"])
        actions = th.as_tensor(model.policy.scale_action(data["actions"]), dtype=th.float32)
        q = model.policy.q_values(model.policy.critic, states, actions)[0].numpy().ravel()
        abstract = model.homomorphism.encode_state(states)
        q_bar = model.abstract_critic.q1_forward(abstract, model.homomorphism.encode_action(states, actions))
    np.testing.assert_allclose(data["q"], q, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(data["q_bar"], q_bar.numpy().ravel(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(data["abstract_states"], abstract.numpy(), rtol=1e-5, atol=1e-6)

    # the value-equivalence curve: every logged value, at its step
    steps, values, source = value_equivalence_curve(run, tb)
    rows = [line.split("|") for line in output.splitlines() if line.startswith("|")]
    logged = [float(row[2]) for row in rows if len(row) > 2 and row[1].strip() == "value_equivalence_error"]
    assert len(values) == len(logged) > 0
    np.testing.assert_allclose(values, logged, rtol=5e-3)  # stdout shows 3 significant digits
    assert np.all(np.diff(steps) > 0) and steps[-1] <= 200
    assert source == (str(tb) if tb else "logs")
    # any logged key the same way: g's image width (the demo prints its last value)
    _, widths, width_source = logged_curve(run, "train/g_image_width", tb)
    logged = [float(row[2]) for row in rows if len(row) > 2 and row[1].strip() == "g_image_width"]
    assert width_source == source and len(widths) == len(logged) > 0 and np.all((widths >= 0) & (widths <= 2))


def test_pca_and_errors(tmp_path, capsys):
    rng = np.random.default_rng(0)
    points = rng.normal(size=(500, 3)) * np.array([5.0, 1.0, 0.1])
    mean, axes, ratio = pca(points)
    np.testing.assert_allclose(mean, points.mean(axis=0))
    assert abs(axes[0] @ np.array([1.0, 0, 0])) > 0.99 and ratio[0] > 0.9
    assert main(["visualize", "--run", str(tmp_path / "td3" / f"{ENV_ID}_1")]) == 2
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "td3" / f"{ENV_ID}_1").mkdir(parents=True)
    assert main(["visualize", "--run", str(tmp_path / "td3" / f"{ENV_ID}_1")]) == 2
    assert "no model MountainCar3D-v0.zip" in capsys.readouterr().err


def test_visualize_decides_by_the_saved_model(tmp_path, capsys):
    """A TD3 model in a folder named hpg_td3, a DBC-like model, a file that is no model, an unregistered env."""
    import gymnasium as gym
    from stable_baselines3 import TD3

    import hpg_envs  # noqa: F401

    run = tmp_path / "hpg_td3" / f"{ENV_ID}_1"
    run.mkdir(parents=True)
    TD3("MlpPolicy", gym.make(ENV_ID), buffer_size=10, device="cpu").save(run / f"{ENV_ID}.zip")
    assert main(["visualize", "--run", str(run)]) == 2
    error = capsys.readouterr().err
    assert "is a TD3Policy model, without a learned homomorphism" in error and "Traceback" not in error
    (run / f"{ENV_ID}.zip").write_bytes(b"not a zip")
    assert main(["visualize", "--run", str(run)]) == 2
    assert "an unreadable policy class model" in capsys.readouterr().err
    from sb3_hpg import DBC, HomomorphicSAC, HomomorphicTD3
    from sb3_hpg.suite.visualize import homomorphic_algorithm

    assert homomorphic_algorithm(DBC.policy_aliases["MlpPolicy"]) is None
    assert homomorphic_algorithm(HomomorphicTD3.policy_aliases["CnnPolicy"])[0] == "hpg_td3"
    assert homomorphic_algorithm(HomomorphicSAC.policy_aliases["MlpPolicy"])[0] == "hpg_sac"
    other = tmp_path / "hpg_td3" / "NoSuchEnv-v0_1"
    other.mkdir()
    HomomorphicTD3("MlpPolicy", gym.make(ENV_ID), buffer_size=10, device="cpu").save(other / "NoSuchEnv-v0.zip")
    assert main(["visualize", "--run", str(other)]) == 2
    assert "the folder's env --env NoSuchEnv-v0: not a registered gymnasium env id" in capsys.readouterr().err


def test_visualize_refuses_a_pixel_model_in_a_state_run(tmp_path, capsys):
    """A pixel model saved where a state env's run belongs: one line naming the misfit, no traceback."""
    import gymnasium as gym

    import hpg_envs  # noqa: F401
    from sb3_hpg import HomomorphicTD3

    run = tmp_path / "hpg_td3" / f"{ENV_ID}_1"
    run.mkdir(parents=True)
    pixels = gym.make("MountainCar3D-pixels-v0")
    HomomorphicTD3("CnnPolicy", pixels, buffer_size=10, device="cpu").save(run / f"{ENV_ID}.zip")
    assert main(["visualize", "--run", str(run)]) == 2
    error = capsys.readouterr().err
    assert f"the model does not fit the env {ENV_ID} as made for it" in error and "Traceback" not in error
    assert len(error.strip().splitlines()) == 1


def test_the_zero_action_trajectory_is_drawn_visibly() -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib import pyplot as plt

    from sb3_hpg.suite.visualize import ZERO_ACTION, plot_trajectories

    still = np.zeros((50, 3)) + 1e-4 * np.arange(50)[:, None]  # a cartpole at rest: f(s) barely moves
    moving = np.linspace(0, 1, 50)[:, None] * np.array([1.0, 2.0, 0.0])
    fig, ax = plt.subplots()
    lines = plot_trajectories(
        ax, {ZERO_ACTION: still, "a0 = +max": moving, "a0 = -max": -moving}, np.zeros(3), np.eye(3)[:2]
    )
    zero = lines[ZERO_ACTION]
    assert zero.get_marker() == "o" and zero.get_linestyle() == "--"
    assert zero.get_zorder() > max(line.get_zorder() for name, line in lines.items() if name != ZERO_ACTION)
    assert ax.get_lines()[-1] is zero  # drawn last: above the start markers
    assert any("stays near its start" in text.get_text() for text in ax.texts)
    plt.close(fig)
