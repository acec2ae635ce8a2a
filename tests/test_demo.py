"""The README's main job (``python -m sb3_hpg.demo``) runs end to end and writes its outputs."""

import json

from sb3_hpg.demo import main


def test_demo_writes_results_plot_and_model(tmp_path) -> None:
    args = ["--steps", "400", "--learning-starts", "200", "--eval-freq", "200", "--eval-episodes", "1"]
    result = main([*args, "--out", str(tmp_path)])
    assert [row["timesteps"] for row in result["history"]] == [200, 400]
    assert "value_equivalence_error" in result["history"][-1]  # learning started at 200 steps
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["final_return"] == result["final_return"]
    assert (tmp_path / "learning_curve.png").stat().st_size > 10_000
    assert (tmp_path / "model.zip").exists()
