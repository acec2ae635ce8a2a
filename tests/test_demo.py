"""The README's main job (``python -m sb3_hpg.demo``) runs end to end through the suite and writes its outputs."""

import json

import pytest

pytest.importorskip("ray")

from sb3_hpg.demo import health_lines, main, suite_flags


def test_demo_writes_results_figures_and_model(tmp_path, monkeypatch, capsys) -> None:
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))  # Ray would write a token to ~/.ray/auth_token
    args = ["--steps", "400", "--learning-starts", "200", "--eval-freq", "200", "--eval-episodes", "1"]
    result = main([*args, "--out", str(tmp_path / "out")])
    out = tmp_path / "out"
    assert [row["timesteps"] for row in result["history"]] == [200, 400]
    assert "value_equivalence_error" in result["history"][-1]  # learning started at 200 steps
    # the homomorphism's health: g's image width (of 2) beside the value-equivalence error, with their meaning
    assert 0 <= result["g_image_width"] <= 2 and result["history"][-1]["g_image_width"] == result["g_image_width"]
    printed = capsys.readouterr().out
    assert (
        f"g_image_width {result['g_image_width']:.3f} of 2" in printed
        and "near 0 means g ignores the action" in printed
    )
    assert "value-equivalence error" in printed and "g image width" in printed
    # the exact ablation on the same seed, and the caveat
    assert [row["timesteps"] for row in result["ablation"]["history"]] == [200, 400]
    assert "against its exact ablation" in printed and "One seed decides nothing" in printed
    assert "P(hpg_td3 > hpg_td3_ablation)" in printed
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    assert list(metrics["improvement"]) == ["hpg_td3,hpg_td3_ablation"]
    saved = json.loads((out / "results.json").read_text())
    assert saved["final_return"] == result["final_return"] and saved["health"] == result["health"]
    assert (out / "report" / "per_task_curves.png").stat().st_size > 10_000
    assert (out / "abstraction" / "value_equivalence_error.png").stat().st_size > 10_000
    assert (out / "abstraction" / "latent_pca.png").exists()
    for label in ("hpg_td3", "hpg_td3_ablation"):
        run = out / "runs" / label / "DMC-cartpole-swingup-v0_1"
        assert (run / "DMC-cartpole-swingup-v0.zip").exists() and (run / "suite_done.json").exists()
    assert not (home / ".ray").exists()  # no Ray token left behind


def test_demo_flags(tmp_path, capsys) -> None:
    import argparse

    args = argparse.Namespace(
        algo="hpg_td3",
        env="E",
        seed=0,
        steps=100,
        eval_freq=50,
        eval_episodes=1,
        learning_starts=10,
        with_ablation=True,
    )
    flags = suite_flags(args, tmp_path)
    assert flags[flags.index("--algos") + 1 : flags.index("--envs")] == ["hpg_td3", "hpg_td3_ablation=hpg_td3"]
    assert flags[flags.index("--algo-params") + 1 : flags.index("-params")] == [
        "hpg_td3_ablation",
        "abstract_side:False",
    ]
    assert flags[flags.index("--num-cpus") + 1] == "2"  # side by side
    args.with_ablation = False
    flags = suite_flags(args, tmp_path)
    assert "--algo-params" not in flags and flags[flags.index("--num-cpus") + 1] == "1"
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "Output goes to --out (default ./demo_results)" in capsys.readouterr().out


def test_health_lines() -> None:
    collapsed = health_lines(0.039, 0.064)
    assert "g has (nearly) collapsed" in collapsed[0] and "with g collapsed it says little" in collapsed[1]
    healthy = health_lines(1.2, 0.05)
    assert "g keeps the actions apart" in healthy[0] and "collapsed" not in healthy[1]
    assert "not logged" in health_lines(None, None)[0]
