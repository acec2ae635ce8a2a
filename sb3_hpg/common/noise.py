"""Exploration noise with a scheduled standard deviation."""

import numpy as np
from stable_baselines3.common.noise import ActionNoise


class LinearNormalActionNoise(ActionNoise):
    """
    Gaussian action noise whose standard deviation decays linearly from ``initial_sigma`` to
    ``final_sigma`` over ``schedule_steps`` calls, then stays at ``final_sigma`` (DrQ-v2 / DHPG
    exploration schedule ``linear(1.0, 0.1, 1e5)``). SB3's own noises have a fixed SD.

    One call is one environment step of one environment (SB3 calls the noise once per step and wraps
    it in ``VectorizedActionNoise`` when there are several envs, one copy per env). The step count is
    part of the noise object, which SB3 saves with the model: the schedule continues across
    ``learn(..., reset_num_timesteps=False)`` and save/load instead of restarting. ``reset()`` (called
    at episode ends) does not restart it either.

    :param mean: mean of the noise, shape ``(action_dim,)``
    :param initial_sigma: standard deviation at step 0 (scalar or per action dimension)
    :param final_sigma: standard deviation after ``schedule_steps`` steps
    :param schedule_steps: length of the linear decay, in steps
    :param dtype: dtype of the returned noise
    """

    def __init__(
        self,
        mean: np.ndarray,
        initial_sigma: float | np.ndarray = 1.0,
        final_sigma: float | np.ndarray = 0.1,
        schedule_steps: int = 100_000,
        dtype: np.dtype = np.float32,
    ) -> None:
        if schedule_steps < 1:
            raise ValueError(f"schedule_steps must be >= 1, got {schedule_steps}")
        self._mu = np.asarray(mean, dtype=np.float64)
        self._initial_sigma = np.broadcast_to(np.asarray(initial_sigma, dtype=np.float64), self._mu.shape).copy()
        self._final_sigma = np.broadcast_to(np.asarray(final_sigma, dtype=np.float64), self._mu.shape).copy()
        if np.any(self._initial_sigma < 0) or np.any(self._final_sigma < 0):
            raise ValueError(
                f"initial_sigma and final_sigma (the noise's SDs) must be >= 0, got {initial_sigma!r} and {final_sigma!r}"
            )
        self._schedule_steps = int(schedule_steps)
        self._dtype = dtype
        self.n_calls = 0
        super().__init__()

    @property
    def sigma(self) -> np.ndarray:
        """The standard deviation used by the next call."""
        fraction = min(self.n_calls / self._schedule_steps, 1.0)
        return self._initial_sigma + fraction * (self._final_sigma - self._initial_sigma)

    def __call__(self) -> np.ndarray:
        noise = np.random.normal(self._mu, self.sigma).astype(self._dtype)
        self.n_calls += 1
        return noise

    def reset(self) -> None:
        """Called at the end of an episode: the schedule is not restarted."""

    def __repr__(self) -> str:
        return (
            f"LinearNormalActionNoise(mu={self._mu}, sigma={self._initial_sigma}->{self._final_sigma} "
            f"over {self._schedule_steps} steps, current={self.sigma})"
        )
