"""Picture of what the new environments render: ``docs/env_gallery.png``.

Usage::

    MUJOCO_GL=egl PYTHONPATH=envs python benchmarks/env_gallery.py [--output docs/env_gallery.png] [--size 84]

Rows: the four Rotate Suite objects (goal image, a random start, a hard-level episode's goal and start
with its random shape and colour, and a symmetric orientation that renders like the goal), and 3D mountain
car (start, mid-way under the bang-bang policy, the step that reaches the goal). Every panel is the newest
frame of an observation at ``--size`` pixels (84: what the agent sees), with its reward.
"""

from __future__ import annotations

import argparse
import os
import pathlib

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import matplotlib
import numpy as np

import hpg_envs

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def newest_frame(observation: np.ndarray) -> np.ndarray:
    """``(3k, H, W)`` stacked observation → newest ``(H, W, 3)`` frame."""
    return np.ascontiguousarray(observation[-3:].transpose(1, 2, 0))


def rotate_row(object_name: str, size: int) -> list[tuple[np.ndarray, str]]:
    """Panels for one Rotate object."""
    easy = gym.make(hpg_envs.rotate_env_id(object_name, "easy"), height=size, width=size).unwrapped
    observation, _ = easy.reset(seed=1)
    panels = [
        (easy.goal_frame, f"{object_name}: goal (reward 0)"),
        (newest_frame(observation), f"random start (reward {easy.reward_from_frame(newest_frame(observation)):.2f})"),
    ]
    hard = gym.make(hpg_envs.rotate_env_id(object_name, "hard"), height=size, width=size).unwrapped
    observation, _ = hard.reset(seed=3)
    panels.append((hard.goal_frame, "hard level: goal"))
    panels.append((newest_frame(observation), f"hard: start ({hard.reward_from_frame(newest_frame(observation)):.2f})"))
    symmetry = easy.symmetry_group(num_angles=3)[-1]  # box: a cube rotation; others: Rz(240°)·flip
    easy.set_orientation(symmetry)
    frame = easy.current_frame()
    panels.append((frame, f"symmetric orientation ({easy.reward_from_frame(frame):.3f})"))
    easy.close()
    hard.close()
    return panels


def mountain_car_row(size: int) -> list[tuple[np.ndarray, str]]:
    """Panels for 3D mountain car under the bang-bang policy."""
    env = gym.make("MountainCar3D-pixels-v0", height=size, width=size).unwrapped
    observation, info = env.reset(seed=0)
    panels = [(newest_frame(observation), "3D mountain car: start")]
    step, terminated = 0, False
    while not terminated:
        state = info["state"]
        push_y = 0.3 if step < 20 else 0.0  # a short push in y, then drift
        action = np.array([1.0 if state[2] >= 0 else -1.0, push_y], dtype=np.float32)  # bang-bang along vx
        observation, reward, terminated, truncated, info = env.step(action)
        step += 1
        if step in (40, 80):
            panels.append((newest_frame(observation), f"step {step} (bang-bang in x, drift in y)"))
        if truncated:
            break
    panels.append((newest_frame(observation), f"goal reached, step {step} (reward {reward:.1f})"))
    return panels


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--output", type=pathlib.Path, default=pathlib.Path(__file__).parents[1] / "docs/env_gallery.png"
    )
    parser.add_argument("--size", type=int, default=84, help="image side in pixels (84: the observation size)")
    args = parser.parse_args()
    rows = [rotate_row(name, args.size) for name in hpg_envs.ROTATE_OBJECTS] + [mountain_car_row(args.size)]
    columns = max(len(row) for row in rows)
    fig, axes = plt.subplots(len(rows), columns, figsize=(2.3 * columns, 2.45 * len(rows)))
    for row_axes, row in zip(axes, rows, strict=True):
        for ax in row_axes:
            ax.axis("off")
        for ax, (image, title) in zip(row_axes, row, strict=False):
            ax.imshow(image, interpolation="nearest")
            ax.set_title(title, fontsize=7.5)
    fig.suptitle(f"hpg_envs: Rotate Suite and 3D mountain car observations ({args.size}x{args.size}, newest frame)")
    fig.tight_layout()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
