"""Shared helpers of the suite / report / visualize tests: tiny rl-zoo3 runs of 3D Mountain Car."""

from __future__ import annotations

ENV_ID = "MountainCar3D-v0"


def tiny_train_flags(eval_freq: int, buffer_size: int = 1000) -> list[str]:
    """``sb3-hpg train`` flags of a tiny run: 20-step episodes, 1 evaluation episode, learning after 10 steps."""
    return [
        "--eval-freq",
        str(eval_freq),
        "--eval-episodes",
        "1",
        "--env-kwargs",
        "max_episode_steps:20",
        "-params",
        "learning_starts:10",
        "batch_size:8",
        f"buffer_size:{buffer_size}",
    ]
