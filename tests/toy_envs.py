"""Small, fast environments for unit tests of the algorithms (the real task suites live in ``hpg_envs``)."""

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class PointImageEnv(gym.Env):
    """
    A dot on a small channel-first RGB image, moved by a 2-d action; reward is minus its distance to the
    centre. Frame-stacked like the pixel tasks (the newest frame last), and declared in ``metadata`` as hpg_envs'
    pixel envs do, so the replay buffer's frame de-duplication is exercised.

    :param size: image height and width
    :param frame_stack: number of stacked frames
    :param max_steps: episode length (truncation)
    :param terminate_radius: terminate when the dot is this close to the centre (0: never)
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(
        self, size: int = 16, frame_stack: int = 3, max_steps: int = 50, terminate_radius: float = 0.0
    ) -> None:
        self.size, self.frame_stack, self.max_steps, self.terminate_radius = (
            size,
            frame_stack,
            max_steps,
            terminate_radius,
        )
        self.observation_space = spaces.Box(0, 255, (3 * frame_stack, size, size), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.render_mode = "rgb_array"
        self.metadata = {**type(self).metadata, "frame_stack": {"num_frames": frame_stack, "frame_channels": 3}}

    def _frame(self) -> np.ndarray:
        frame = np.zeros((3, self.size, self.size), np.uint8)
        row, col = np.clip(np.round(self.position).astype(int), 0, self.size - 1)
        frame[0, row, col] = 255
        frame[1, :, :] = 20
        frame[2, self.size // 2, self.size // 2] = 128
        return frame

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.position = self.np_random.uniform(0, self.size - 1, size=2)
        self.steps = 0
        self.frames = [self._frame()] * self.frame_stack
        return np.concatenate(self.frames), {}

    def step(self, action):
        self.position = np.clip(self.position + 2.0 * np.asarray(action, dtype=np.float64), 0, self.size - 1)
        self.steps += 1
        self.frames = [*self.frames[1:], self._frame()]
        distance = float(np.linalg.norm(self.position - (self.size - 1) / 2))
        terminated = bool(self.terminate_radius > 0 and distance < self.terminate_radius)
        truncated = self.steps >= self.max_steps
        return np.concatenate(self.frames), -distance / self.size, terminated, truncated, {}

    def render(self):
        return np.transpose(self.frames[-1], (1, 2, 0))
