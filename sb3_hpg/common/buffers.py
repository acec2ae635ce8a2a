"""Replay buffer storing each rendered frame once and returning n-step and 1-step transitions."""

import logging
import math
import mmap
import platform
import sys
import warnings
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.wrappers import FrameStackObservation
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecFrameStack, VecNormalize, VecTransposeImage

from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples

try:
    import psutil
except ImportError:  # pragma: no cover
    psutil = None

logger = logging.getLogger(__name__)

# Target size of one unit of lazy growth of the frame store.
_CHUNK_BYTES = 64 * 1024**2
# ``MAP_NORESERVE`` (Linux): reserve address space without committing memory. Python < 3.13 does not export
# the constant; its value is 0x4000 on the common Linux architectures (it differs on powerpc, sparc, mips).
_MAP_NORESERVE = getattr(mmap, "MAP_NORESERVE", None)
if _MAP_NORESERVE is None and sys.platform.startswith("linux"):
    _machine = platform.machine().lower()
    if _machine in ("x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "riscv64") or _machine.startswith("arm"):
        _MAP_NORESERVE = 0x4000


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 1024**3:.2f} GiB"


#: Key of ``env.metadata`` by which an env says that its observations are frame stacks:
#: ``{"num_frames": k, "frame_channels": c}``, i.e. ``k`` frames of ``c`` channels along axis 0, oldest first
#: (hpg_envs' pixel envs set it; any env may).
FRAME_STACK_METADATA_KEY = "frame_stack"

_warned_unknown_layout = False


def _warn_unknown_frame_layout(buffer_name: str, obs_shape: tuple[int, ...]) -> None:
    """Say once per process that image observations are stored whole, and how to store each frame once."""
    global _warned_unknown_layout
    if _warned_unknown_layout:
        return
    _warned_unknown_layout = True
    warnings.warn(
        f"{buffer_name}: nothing says how the image observations {obs_shape} are made of frames, so each one "
        "is stored whole (correct, but a stack of k frames then takes k times the memory of storing each frame "
        "once). If they are stacks of k frames along axis 0, oldest first, pass "
        "replay_buffer_kwargs=dict(frame_stack=k) to store each frame once (frame_stack=1 confirms single "
        "frames and silences this). HomomorphicTD3 and HomomorphicSAC read the layout themselves from SB3's "
        f"VecFrameStack, gymnasium's FrameStackObservation and env.metadata[{FRAME_STACK_METADATA_KEY!r}] "
        "(set by hpg_envs' pixel envs)."
    )


def _vec_frame_stack_layout(stack: VecFrameStack, shape: tuple[int, ...], transposed: bool) -> dict[str, int] | None:
    """The layout made by a ``VecFrameStack`` whose output reaches the algorithm with shape ``shape``."""
    if not isinstance(stack.observation_space, spaces.Box):
        return None
    stacked_shape = tuple(stack.observation_space.shape)
    n_stack = int(stack.stacked_obs.n_stack)
    repeat_axis = stack.stacked_obs.repeat_axis
    if transposed:  # SB3's VecTransposeImage above: (H, W, C * n) -> (C * n, H, W)
        along_axis_0 = (
            repeat_axis == -1
            and len(stacked_shape) == 3
            and (stacked_shape[2], stacked_shape[0], stacked_shape[1]) == shape
        )
    else:
        along_axis_0 = (repeat_axis == 0 or len(stacked_shape) == 1) and stacked_shape == shape
    if not along_axis_0 or shape[0] % n_stack != 0:
        return None
    return {"frame_stack": n_stack, "frame_channels": shape[0] // n_stack}


def env_frame_layout(env: VecEnv | None, observation_space: spaces.Space) -> dict[str, int] | None:
    """
    How the observations of ``env`` are made of frames, from what the env says (the outermost stacking wins):

    1. an SB3 ``VecFrameStack`` whose stacked axis is axis 0 of the observations the algorithm sees (also after
       SB3's ``VecTransposeImage`` of channel-last images);
    2. gymnasium's ``FrameStackObservation`` (frames along a new leading axis) in every env;
    3. ``env.metadata[FRAME_STACK_METADATA_KEY]`` (the same in every env, and matching the observation shape).

    A wrong layout cannot give wrong samples: :meth:`NStepFrameStackReplayBuffer.add` checks that consecutive
    observations chain and raises otherwise.

    :param env: the algorithm's VecEnv (``None``: nothing is known)
    :param observation_space: the observation space the algorithm (and its buffer) sees
    :return: ``{"frame_stack": k, "frame_channels": c}`` for the replay buffer, or ``None`` when nothing says it
    """
    if env is None or not isinstance(observation_space, spaces.Box) or len(observation_space.shape) == 0:
        return None
    shape = tuple(observation_space.shape)
    venv: Any = env
    transposed = False
    while isinstance(venv, VecEnvWrapper):
        if isinstance(venv, VecFrameStack):
            return _vec_frame_stack_layout(venv, shape, transposed)
        if isinstance(venv, VecTransposeImage) and not venv.skip:
            transposed = True
        venv = venv.venv
    if all(env.env_is_wrapped(FrameStackObservation)):
        sizes = set(env.get_attr("stack_size"))
        if len(sizes) == 1:
            n_stack = int(sizes.pop())
            if shape[0] % n_stack == 0:
                return {"frame_stack": n_stack, "frame_channels": shape[0] // n_stack}
        return None
    declared = [m.get(FRAME_STACK_METADATA_KEY) if isinstance(m, Mapping) else None for m in env.get_attr("metadata")]
    if declared[0] is None or any(d != declared[0] for d in declared):
        return None
    layout = declared[0]
    try:
        n_stack, channels = int(layout["num_frames"]), int(layout["frame_channels"])
    except (TypeError, KeyError, ValueError) as e:
        raise ValueError(
            f"env.metadata[{FRAME_STACK_METADATA_KEY!r}] must be a dict {{'num_frames': int, 'frame_channels': "
            f"int}} (frames along axis 0 of the observation, oldest first), got {layout!r}"
        ) from e
    if n_stack < 1 or channels < 1 or n_stack * channels != shape[0]:
        return None  # a wrapper changed the observations since the env declared its layout
    return {"frame_stack": n_stack, "frame_channels": channels}


class NStepFrameStackReplayBuffer(ReplayBuffer):
    """
    Replay buffer that stores every observed frame once, rebuilds frame stacks at sampling time and returns,
    in one :class:`~sb3_hpg.common.type_aliases.HomomorphicReplayBufferSamples`, both the n-step transition
    (``observations, actions, next_observations, dones, rewards, discounts``: exactly the meaning of SB3's
    ``NStepReplayBuffer``, so plain SB3 TD3/SAC can use it) and the 1-step transition
    (``one_step_next_observations, one_step_rewards, one_step_dones``).

    **Frames.** An observation of shape ``(k * c, *rest)`` is a stack of ``k`` frames of shape ``(c, *rest)``
    along axis 0, oldest first, newest last (SB3's ``VecFrameStack``, followed by ``VecTransposeImage`` for
    channel-last images; gymnasium's ``FrameStackObservation``; hpg_envs' pixel envs). ``k`` (``frame_stack``)
    and ``c`` (``frame_channels``) are given by the user, or by ``HomomorphicTD3`` / ``HomomorphicSAC`` from what
    the env says (:func:`env_frame_layout`). When neither is given the whole observation is one frame
    (``k = 1``: stored once per transition, always correct); for images this is said once per process, with how
    to store each frame once. The layout is never guessed from the shape. Whatever the layout, :meth:`add` checks
    that the older frames of ``next_obs`` are the newer frames of ``obs`` and raises otherwise, so a wrong
    layout cannot give wrong samples.

    **Storage layout.** Each env ``e`` owns a ring of ``frame_capacity`` frame slots in one frame store of
    shape ``(n_envs * frame_capacity, *frame_shape)`` (slot of the absolute frame number ``f`` of env ``e``:
    ``e * frame_capacity + f % frame_capacity``). An env's frames are written in the order they were
    observed: the ``k`` frames of an episode's first observation, then one frame per step (the newest frame of
    ``next_obs``, which at an episode end is the real terminal observation). Per transition (ring of
    ``buffer_size // n_envs`` steps by ``n_envs``, as in SB3) only small fields are stored: ``actions``,
    ``rewards``, ``dones``, ``timeouts`` (SB3's meanings) and ``frame_pos``, the absolute number of the
    newest frame of o_t. Inside an episode the newest frame of o_{t+j} is then ``frame_pos[t] + j`` and every
    stack is ``k`` consecutive frames: a sample gathers the ``k + 1`` frames of o_t and o_{t+1} with one
    ``np.take`` and the ``k`` frames of the bootstrap observation with another. A pixel transition costs one frame
    (+ ``k`` frames per episode for its start, + a 1/32 margin) and 28 bytes + the action.

    **Episode ends.** A termination (``done`` without ``infos[i]["TimeLimit.truncated"]``) gives
    ``dones = 1`` (no bootstrap); a truncation bootstraps from the real last observation of the episode (the
    ``next_obs`` passed with it, never the next episode's reset observation). If an env's ``obs`` differs from
    its previous ``next_obs`` while that transition did not end an episode (e.g. ``learn()`` called again with
    an env reset), the previous transition is marked as truncated. The newest transition of each env is
    treated as truncated at sampling (the n-step window never crosses the write cursor), as in SB3.

    **Sampling.** :meth:`sample` draws uniformly among the valid (transition, env) pairs with ``np.random``
    (seeded by SB3's ``set_random_seed``); ``_get_samples(batch_inds, env, env_indices)`` returns given pairs
    (ring index, env), for deterministic use. Observations are uint8 for images, float32 otherwise; VecNormalize's
    ``_normalize_obs``/``_normalize_reward`` hooks are applied as in SB3 (rewards per step, before summing).
    For images, ``observations`` and ``one_step_next_observations`` are two overlapping views on one tensor of
    ``k + 1`` frames (and ``next_observations`` is ``one_step_next_observations`` when ``n_steps=1``): do not
    modify sampled observations in place. The gathered arrays are recycled from a small pool once nothing
    refers to them any more (a kept batch is never overwritten); like SB3's buffers, the buffer is not
    thread-safe.

    **Memory.** ``nbytes_estimate`` (bytes of the full buffer) is logged at construction, with a warning when
    it exceeds the machine's available or total memory. The frame store grows lazily in chunks of ~64 MiB: on
    Linux it is one contiguous reservation of address space whose pages are committed only as it fills,
    elsewhere (or with ``storage="chunks"``) separately allocated chunks. Before a new chunk is used, the
    available memory is checked and a :class:`MemoryError` naming ``buffer_size`` is raised when it is short.
    When episodes are so short that an env's frame ring fills before the transition ring, that env's oldest
    transitions are dropped early (only valid transitions are ever sampled).

    :param buffer_size: Max number of transitions in the buffer (over all envs, as in SB3)
    :param observation_space: Observation space (``Box``, ``Discrete``, ``MultiDiscrete``, ``MultiBinary``;
        ``Dict`` is not supported)
    :param action_space: Action space
    :param device: PyTorch device of the sampled tensors
    :param n_envs: Number of parallel environments, each its own episode stream
    :param optimize_memory_usage: Accepted for SB3 compatibility and without effect: this buffer always stores
        each frame once, with correct timeout handling (so, unlike SB3's ``ReplayBuffer``, it may be combined
        with ``handle_timeout_termination=True``)
    :param handle_timeout_termination: Treat ``infos[i]["TimeLimit.truncated"]`` as a truncation (bootstrap);
        when False every ``done`` is a termination
    :param n_steps: Number of steps of the n-step return (1 gives plain TD targets)
    :param gamma: Discount factor of the n-step return (pass the algorithm's ``gamma``)
    :param frame_stack: Number of frames ``k`` in an observation (see above)
    :param frame_channels: Number of channels (size along axis 0) of one frame (see above)
    :param check_frame_stack: Check in :meth:`add` that the older frames of ``next_obs`` equal the newer
        frames of ``obs`` (costs a comparison of one observation per env and step)
    :param frame_capacity: Frame slots per env. Default for images: ``buffer_size // n_envs`` + 1/32 of it +
        ``frame_stack + 1`` (no early drop for episodes of at least ~32 * ``frame_stack`` steps); for other
        observations ``(frame_stack + 1) * buffer_size // n_envs + 1``, enough for any episode lengths (at most
        the memory of SB3's ``observations`` + ``next_observations``)
    :param storage: ``"auto"`` (contiguous reservation where possible, else chunks), ``"contiguous"`` or
        ``"chunks"``
    """

    frame_pos: np.ndarray
    _OUT_POOL_SIZE = 9  # three observation batches a sample, two or three samples alive at once

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_steps: int = 1,
        gamma: float = 0.99,
        frame_stack: int | None = None,
        frame_channels: int | None = None,
        check_frame_stack: bool = True,
        frame_capacity: int | None = None,
        storage: str = "auto",
    ):
        if isinstance(observation_space, spaces.Dict):
            raise NotImplementedError(
                f"{type(self).__name__} does not support Dict observation spaces; use SB3's DictReplayBuffer"
            )
        if not isinstance(observation_space, (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)):
            raise NotImplementedError(f"{type(self).__name__} does not support {type(observation_space).__name__}")
        if storage not in ("auto", "contiguous", "chunks"):
            raise ValueError(f"storage must be 'auto', 'contiguous' or 'chunks', not {storage!r}")
        # Not ReplayBuffer.__init__: it would allocate the full observation arrays.
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = bool(optimize_memory_usage)  # no effect: frames are always stored once
        self.handle_timeout_termination = handle_timeout_termination

        n_steps = int(n_steps)
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        if n_steps > self.buffer_size:
            raise ValueError(
                f"n_steps={n_steps} is larger than the capacity of the buffer "
                f"({self.buffer_size} steps per env for buffer_size={buffer_size}, n_envs={n_envs})"
            )
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.n_steps = n_steps
        self.gamma = float(gamma)
        self.check_frame_stack = check_frame_stack

        # Observation layout
        self.is_image = (
            isinstance(observation_space, spaces.Box)
            and observation_space.dtype == np.uint8
            and len(observation_space.shape) == 3
        )
        self.frame_stack, self.frame_channels = self._infer_frames(frame_stack, frame_channels)
        self.frame_shape = (self.obs_shape[0] // self.frame_stack, *self.obs_shape[1:])
        space_dtype = np.dtype(observation_space.dtype)
        # Float observations are stored (and returned) as float32, integer ones as they are
        self.obs_dtype = np.dtype(np.float32) if space_dtype.kind == "f" else space_dtype
        self.sample_obs_dtype = self.obs_dtype if self.is_image else np.dtype(np.float32)

        k = self.frame_stack
        if frame_capacity is None:
            if self.is_image:
                frame_capacity = self.buffer_size + math.ceil(self.buffer_size / 32) + k + 1
            else:  # small frames: room for the worst case (episodes of one step), never drop early
                frame_capacity = (k + 1) * self.buffer_size + 1
        if frame_capacity < self.buffer_size + k + 1:
            raise ValueError(f"frame_capacity must be >= buffer_size // n_envs + frame_stack + 1, got {frame_capacity}")
        self.frame_capacity = int(frame_capacity)
        self.frame_nbytes = int(np.prod(self.frame_shape)) * self.obs_dtype.itemsize

        # Small per-transition fields (allocated in full: a few tens of bytes per transition)
        shape = (self.buffer_size, self.n_envs)
        self.actions = np.zeros((*shape, self.action_dim), dtype=self._maybe_cast_dtype(action_space.dtype))
        self.rewards = np.zeros(shape, dtype=np.float32)
        self.dones = np.zeros(shape, dtype=np.float32)
        self.timeouts = np.zeros(shape, dtype=np.float32)
        self.frame_pos = np.zeros(shape, dtype=np.int64)
        self._last_next_obs = np.zeros((self.n_envs, *self.obs_shape), dtype=self.obs_dtype)
        self._reset_counters()

        frames_nbytes = self.n_envs * self.frame_capacity * self.frame_nbytes
        small_nbytes = sum(
            a.nbytes
            for a in (self.actions, self.rewards, self.dones, self.timeouts, self.frame_pos, self._last_next_obs)
        )
        self.nbytes_estimate = int(frames_nbytes + small_nbytes)
        self.bytes_per_transition = self.nbytes_estimate / (self.buffer_size * self.n_envs)
        self._report_memory()

        self.storage = storage
        self._allocate_frames()

    # ------------------------------------------------------------------ setup

    @staticmethod
    def with_env_frame_layout(
        replay_buffer_kwargs: dict[str, Any], env: VecEnv | None, observation_space: spaces.Space
    ) -> dict[str, Any]:
        """
        ``replay_buffer_kwargs`` completed by the frame layout that ``env`` declares (:func:`env_frame_layout`),
        unless ``frame_stack`` or ``frame_channels`` is already given (the user's choice wins). Called by
        ``HomomorphicTD3`` / ``HomomorphicSAC`` before they build the buffer.

        :return: a new dict
        """
        kwargs = dict(replay_buffer_kwargs)
        if kwargs.get("frame_stack") is None and kwargs.get("frame_channels") is None:
            kwargs.update(env_frame_layout(env, observation_space) or {})
        return kwargs

    def _infer_frames(self, frame_stack: int | None, frame_channels: int | None) -> tuple[int, int]:
        """:return: (frames per observation, size of a frame along axis 0)"""
        if len(self.obs_shape) == 0:
            raise NotImplementedError(f"{type(self).__name__} needs observations with at least one dimension")
        n_total = self.obs_shape[0]
        for name, value in (("frame_stack", frame_stack), ("frame_channels", frame_channels)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
                raise ValueError(f"{name} must be an int >= 1 (or None), got {value!r}")
        if frame_stack is None and frame_channels is None:
            # Nothing says how the observation is made of frames: store it whole (always correct)
            if self.is_image and n_total > 1:
                _warn_unknown_frame_layout(type(self).__name__, self.obs_shape)
            frame_channels = n_total
        if frame_stack is None:
            assert frame_channels is not None
            frame_stack = n_total // frame_channels
        if frame_channels is None:
            frame_channels = n_total // frame_stack
        if frame_stack * frame_channels != n_total:
            raise ValueError(
                f"Observation shape {self.obs_shape} is not a stack of frame_stack={frame_stack} frames of "
                f"frame_channels={frame_channels} channels along axis 0"
            )
        return int(frame_stack), int(frame_channels)

    def _memory(self) -> tuple[int, int] | None:
        """:return: (available, total) bytes of RAM, or None without psutil"""
        if psutil is None:  # pragma: no cover
            return None
        mem = psutil.virtual_memory()
        return int(mem.available), int(mem.total)

    def _report_memory(self) -> None:
        n = self.buffer_size * self.n_envs
        msg = (
            f"{type(self).__name__}: the full buffer ({n} transitions, observations {self.obs_shape} "
            f"{self.obs_dtype}, {self.frame_stack} frame(s) of {self.frame_shape}) takes about "
            f"{_gib(self.nbytes_estimate)} ({self.bytes_per_transition / 1024:.1f} KiB a transition)"
        )
        logger.info(msg)
        mem = self._memory()
        if mem is None:
            return
        available, total = mem
        if self.nbytes_estimate > available:
            which = "total" if self.nbytes_estimate > total else "available"
            fits = int(available // self.bytes_per_transition)
            warnings.warn(
                f"{msg}, more than this machine's {which} memory ({_gib(total)} total, {_gib(available)} "
                f"available). Storage grows as the buffer fills; a MemoryError will be raised when it cannot "
                f"grow any more (after roughly {fits} transitions). Use a smaller buffer_size (<= {fits}) "
                "to keep the whole buffer in memory."
            )

    def _allocate_frames(self) -> None:
        """Create the (lazily committed) frame store."""
        n_frames = self.n_envs * self.frame_capacity
        self._chunk_frames = max(1, _CHUNK_BYTES // self.frame_nbytes)
        n_chunks = -(-n_frames // self._chunk_frames)
        self._chunk_ready = np.zeros(n_chunks, dtype=bool)
        self._frames: np.ndarray | None = None
        self._out_pool: list[np.ndarray] = []  # recycled output arrays, see _output_array()
        self._out_pool_refs: list[int] = []
        self._segments: list[np.ndarray | None] | None = None
        if self.storage in ("auto", "contiguous") and hasattr(mmap, "MAP_PRIVATE"):
            flags = mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | (_MAP_NORESERVE or 0)
            try:
                self._mmap = mmap.mmap(-1, n_frames * self.frame_nbytes, flags=flags)
                self._frames = np.frombuffer(self._mmap, dtype=self.obs_dtype).reshape(n_frames, *self.frame_shape)
            except (OSError, ValueError, OverflowError) as e:
                if self.storage == "contiguous":
                    raise MemoryError(
                        f"Cannot reserve {_gib(n_frames * self.frame_nbytes)} for the frame store of "
                        f"buffer_size={self.buffer_size * self.n_envs} ({e}): use a smaller buffer_size "
                        "or storage='chunks'"
                    ) from e
        elif self.storage == "contiguous":
            raise MemoryError("storage='contiguous' needs an mmap with MAP_PRIVATE (POSIX); use storage='chunks'")
        if self._frames is None:
            self._segments = [None] * n_chunks

    def _reset_counters(self) -> None:
        self.pos = 0
        self.full = False
        self._n_added = 0  # number of add() calls (absolute index of the next transition)
        self._first_valid = np.zeros(self.n_envs, dtype=np.int64)  # absolute index of the oldest valid transition
        self._frames_written = np.zeros(self.n_envs, dtype=np.int64)  # absolute number of the next frame
        self._need_start = np.ones(self.n_envs, dtype=bool)  # next obs of this env starts an episode

    def reset(self) -> None:
        """Forget all transitions (the allocated storage is kept)."""
        self._reset_counters()

    # ---------------------------------------------------------- frame store

    def _pieces(self, env_idx: int, start: int, count: int) -> Iterator[tuple[int, int, int]]:
        """
        Split ``count`` consecutive absolute frames of an env into runs contiguous in one chunk.

        :return: iterator of (flat slot, run length, offset of the run in the ``count`` frames)
        """
        done = 0
        while done < count:
            slot = (start + done) % self.frame_capacity
            flat = env_idx * self.frame_capacity + slot
            chunk_end = (flat // self._chunk_frames + 1) * self._chunk_frames
            run = min(count - done, self.frame_capacity - slot, chunk_end - flat)
            yield flat, run, done
            done += run

    def _ensure(self, env_idx: int, start: int, count: int) -> None:
        """Make sure the chunks holding these frames are allocated/committed (checking memory first)."""
        for flat, run, _ in self._pieces(env_idx, start, count):
            for chunk in range(flat // self._chunk_frames, (flat + run - 1) // self._chunk_frames + 1):
                if self._chunk_ready[chunk]:
                    continue
                chunk_len = min(self._chunk_frames, self.n_envs * self.frame_capacity - chunk * self._chunk_frames)
                self._check_can_grow(chunk_len * self.frame_nbytes)
                if self._segments is not None:
                    try:
                        self._segments[chunk] = np.empty((chunk_len, *self.frame_shape), dtype=self.obs_dtype)
                    except MemoryError as e:
                        raise self._memory_error(chunk_len * self.frame_nbytes, None) from e
                self._chunk_ready[chunk] = True

    def _check_can_grow(self, n_bytes: int) -> None:
        mem = self._memory()
        if mem is None:  # pragma: no cover
            return
        available, total = mem
        headroom = min(512 * 1024**2, total // 20)
        if n_bytes + headroom > available:
            raise self._memory_error(n_bytes, available)

    def _memory_error(self, n_bytes: int, available: int | None) -> MemoryError:
        stored = int(np.sum(self._n_added - self._first_valid))
        avail = "" if available is None else f", {_gib(available)} available"
        return MemoryError(
            f"{type(self).__name__}: cannot grow the frame store by {_gib(n_bytes)}{avail} after {stored} "
            f"transitions; the full buffer (buffer_size={self.buffer_size * self.n_envs}) needs "
            f"{_gib(self.nbytes_estimate)}. Use a smaller buffer_size (about {max(stored, 1)} fits here)."
        )

    def _write(self, env_idx: int, start: int, frames: np.ndarray) -> None:
        """Write consecutive absolute frames ``start, start + 1, ...`` of an env (chunks must be ready)."""
        for flat, run, offset in self._pieces(env_idx, start, len(frames)):
            if self._frames is not None:
                self._frames[flat : flat + run] = frames[offset : offset + run]
            else:
                assert self._segments is not None
                chunk, off = divmod(flat, self._chunk_frames)
                self._segments[chunk][off : off + run] = frames[offset : offset + run]  # type: ignore[index]

    def _read(self, env_idx: int, start: int, count: int) -> list[np.ndarray]:
        """:return: views on consecutive absolute frames of an env, split at chunk boundaries"""
        out = []
        for flat, run, _ in self._pieces(env_idx, start, count):
            if self._frames is not None:
                out.append(self._frames[flat : flat + run])
            else:
                assert self._segments is not None
                chunk, off = divmod(flat, self._chunk_frames)
                out.append(self._segments[chunk][off : off + run])  # type: ignore[index]
        return out

    def _gather(self, env_indices: np.ndarray, frame_ids: np.ndarray) -> np.ndarray:
        """
        :param env_indices: shape (batch,)
        :param frame_ids: absolute frame numbers, shape (batch, m)
        :return: the frames, shape (batch, m, *frame_shape)
        """
        flat = env_indices[:, None] * self.frame_capacity + frame_ids % self.frame_capacity
        out = self._output_array((*flat.shape, *self.frame_shape))
        out_flat = out.reshape(-1, *self.frame_shape)
        if self._frames is not None:
            # one gather into a warm output; "clip" avoids np.take's buffered (slow) "raise" mode with out=, and
            # the indices are in range by construction
            np.take(self._frames, flat.ravel(), axis=0, out=out_flat, mode="clip")
        else:
            assert self._segments is not None
            chunk, off = np.divmod(flat.ravel(), self._chunk_frames)
            order = np.argsort(chunk, kind="stable")
            sorted_chunk = chunk[order]
            bounds = np.flatnonzero(np.diff(sorted_chunk)) + 1
            for rows in np.split(order, bounds):
                out_flat[rows] = self._segments[chunk[rows[0]]][off[rows]]  # type: ignore[index]
        return out

    def _output_array(self, shape: tuple[int, ...]) -> np.ndarray:
        """
        An array for a gathered batch of observations, recycled from earlier samples when nothing refers to it
        any more (the tensors returned by ``as_tensor``/``from_numpy`` keep their array alive). Writing into
        warm memory instead of fresh pages makes the gather about twice as fast.

        :param shape: shape of the array
        :return: an array of that shape, of the observations' dtype
        """
        pool = self._out_pool
        free = [i for i in range(len(pool)) if self._refcount(i) <= self._out_pool_refs[i]]
        for i in free:
            if pool[i].shape == shape:
                return pool[i]
        if len(pool) >= self._OUT_POOL_SIZE:
            if not free:
                return np.empty(shape, dtype=self.obs_dtype)  # every pooled array is in use: not pooled
            del pool[free[0]], self._out_pool_refs[free[0]]
        pool.append(np.empty(shape, dtype=self.obs_dtype))
        # references of a free array, counted the same way (before any local name is bound to it)
        self._out_pool_refs.append(self._refcount(len(pool) - 1))
        return pool[-1]

    def _refcount(self, i: int) -> int:
        return sys.getrefcount(self._out_pool[i])

    @property
    def nbytes_allocated(self) -> int:
        """Bytes actually allocated (or committed) so far: frame chunks in use plus the small arrays."""
        n_frames = self.n_envs * self.frame_capacity
        chunks = np.flatnonzero(self._chunk_ready)
        chunk_lens = np.minimum(self._chunk_frames, n_frames - chunks * self._chunk_frames)
        small = (self.actions, self.rewards, self.dones, self.timeouts, self.frame_pos, self._last_next_obs)
        return int(chunk_lens.sum()) * self.frame_nbytes + sum(a.nbytes for a in small)

    # ------------------------------------------------------------------ add

    def _check_obs(self, obs: np.ndarray, name: str) -> np.ndarray:
        obs = np.asarray(obs)
        if isinstance(self.observation_space, spaces.Discrete):
            obs = obs.reshape((self.n_envs, *self.obs_shape))
        if obs.shape != (self.n_envs, *self.obs_shape):
            raise ValueError(
                f"{name} has shape {obs.shape}, expected (n_envs, *observation_space.shape) = "
                f"{(self.n_envs, *self.obs_shape)}"
            )
        ok = obs.dtype == self.obs_dtype if self.is_image else np.can_cast(obs.dtype, self.obs_dtype, "same_kind")
        if not ok:
            raise ValueError(
                f"{name} has dtype {obs.dtype}, which does not match the observation space "
                f"({self.observation_space.dtype}, stored as {self.obs_dtype})"
            )
        return obs.astype(self.obs_dtype, copy=False)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """
        Add one step of every env (SB3's ``_store_transition`` convention: at an episode end ``next_obs`` is
        the real terminal observation and the next call's ``obs`` the reset observation).

        :param obs: o_t, shape ``(n_envs, *obs_shape)``
        :param next_obs: o_{t+1}, the real one at episode ends
        :param action: a_t
        :param reward: r_t
        :param done: episode end (termination or truncation)
        :param infos: per-env info dicts (``"TimeLimit.truncated"`` marks a truncation)
        """
        obs = self._check_obs(obs, "obs")
        next_obs = self._check_obs(next_obs, "next_obs")
        action = np.asarray(action).reshape((self.n_envs, self.action_dim))
        reward = np.asarray(reward, dtype=np.float32).reshape(self.n_envs)
        done = np.asarray(done).reshape(self.n_envs).astype(bool)
        if len(infos) != self.n_envs:
            raise ValueError(f"infos has {len(infos)} entries, expected n_envs={self.n_envs}")
        truncated = np.zeros(self.n_envs, dtype=bool)
        if self.handle_timeout_termination:
            truncated = np.array([bool(info.get("TimeLimit.truncated", False)) for info in infos])
        k, fc = self.frame_stack, self.frame_channels

        # Check everything (and reserve memory) before changing anything
        starts = self._need_start.copy()
        prev = (self.pos - 1) % self.buffer_size
        # An episode end written into ``dones`` from outside since the last add(): SB3's ``_setup_learn`` does so
        # (with optimize_memory_usage=True, before it resets the env) to cut the last trajectory. It is stored as
        # a truncation (bootstrap), and the next obs starts an episode.
        cut = ~starts & (self.dones[prev] > 0) if self._n_added > 0 else np.zeros(self.n_envs, dtype=bool)
        starts |= cut
        broken = np.zeros(self.n_envs, dtype=bool)
        equal_nan = self.obs_dtype.kind == "f"
        for e in range(self.n_envs):
            if not starts[e] and not np.array_equal(obs[e], self._last_next_obs[e], equal_nan=equal_nan):
                broken[e] = starts[e] = True
            if (
                self.check_frame_stack
                and k > 1
                and not np.array_equal(obs[e][fc:], next_obs[e][:-fc], equal_nan=equal_nan)
            ):
                raise ValueError(
                    f"Frame stacks do not chain (env {e}): the {k - 1} older frames of next_obs differ from the "
                    f"{k - 1} newer frames of obs, with frame_stack={k}, frame_channels={fc} for observations "
                    f"{self.obs_shape} (frames along axis 0, oldest first). Pass the right frame_stack / "
                    "frame_channels (frame_stack=1 stores whole observations), or check_frame_stack=False to "
                    "skip this check."
                )
            self._ensure(e, int(self._frames_written[e]), (k if starts[e] else 0) + 1)

        if broken.any():
            if not getattr(self, "_warned_broken", False):
                warnings.warn(
                    f"{type(self).__name__}: obs of env(s) {np.flatnonzero(broken).tolist()} differs from the "
                    "previous next_obs although that transition did not end an episode (e.g. learn() called "
                    "again with an env reset); the previous transition is stored as truncated."
                )
                self._warned_broken = True
            self.dones[prev, broken] = 1.0
            self.timeouts[prev, broken] = 1.0
        self.timeouts[prev, cut] = 1.0

        for e in range(self.n_envs):
            w = int(self._frames_written[e])
            if starts[e]:
                self._write(e, w, obs[e].reshape(k, *self.frame_shape))
                w += k
            self.frame_pos[self.pos, e] = w - 1
            self._write(e, w, next_obs[e].reshape(k, *self.frame_shape)[-1:])
            self._frames_written[e] = w + 1
        self._last_next_obs[:] = next_obs
        self._need_start[:] = done
        self.actions[self.pos] = action
        self.rewards[self.pos] = reward
        self.dones[self.pos] = done
        self.timeouts[self.pos] = truncated & done

        self._n_added += 1
        self.pos = self._n_added % self.buffer_size
        self.full = self.full or self._n_added >= self.buffer_size
        self._update_valid()

    def _update_valid(self) -> None:
        """Drop transitions overwritten in the transition ring or whose oldest frame was overwritten."""
        np.maximum(self._first_valid, self._n_added - self.buffer_size, out=self._first_valid)
        oldest_frame = self._frames_written - self.frame_capacity
        for e in range(self.n_envs):
            first = int(self._first_valid[e])
            while (
                first < self._n_added
                and self.frame_pos[first % self.buffer_size, e] - (self.frame_stack - 1) < oldest_frame[e]
            ):
                first += 1
                if not getattr(self, "_warned_frames", False):
                    warnings.warn(
                        f"{type(self).__name__}: episodes are short, the frame store of env {e} is full before the "
                        f"transition ring; older transitions are dropped early (the buffer holds fewer than "
                        f"buffer_size transitions). Pass a larger frame_capacity to keep them."
                    )
                    self._warned_frames = True
            self._first_valid[e] = first

    # --------------------------------------------------------------- sample

    def size(self) -> int:
        """:return: number of valid transitions per env (the largest over envs)"""
        return int(np.max(self._n_added - self._first_valid))

    def valid_counts(self) -> np.ndarray:
        """:return: number of valid transitions of each env"""
        return self._n_added - self._first_valid

    def _sample_indices(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Draw (ring index, env index) pairs uniformly among the valid transitions (with ``np.random``).

        :return: batch_inds, env_indices
        """
        counts = self.valid_counts()
        total = int(counts.sum())
        if total == 0:
            raise ValueError("Cannot sample from an empty replay buffer")
        draws = np.random.randint(0, total, size=batch_size)
        ends = np.cumsum(counts)
        env_indices = np.searchsorted(ends, draws, side="right")
        absolute = self._first_valid[env_indices] + draws - (ends[env_indices] - counts[env_indices])
        return absolute % self.buffer_size, env_indices

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> HomomorphicReplayBufferSamples:  # type: ignore[override]
        """
        Sample valid transitions uniformly.

        :param batch_size: Number of transitions to sample
        :param env: associated VecEnv, to normalize the observations/rewards when sampling
        :return: n-step and 1-step fields, see :class:`~sb3_hpg.common.type_aliases.HomomorphicReplayBufferSamples`
        """
        batch_inds, env_indices = self._sample_indices(batch_size)
        return self._get_samples(batch_inds, env=env, env_indices=env_indices)

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None, env_indices: np.ndarray | None = None
    ) -> HomomorphicReplayBufferSamples:
        """
        :param batch_inds: indices in the transition ring, shape (batch,)
        :param env: associated VecEnv, to normalize the observations/rewards when sampling
        :param env_indices: env of each sample (drawn at random when None, as in SB3)
        :return: the samples, in the order of ``batch_inds``
        """
        batch_inds = np.asarray(batch_inds, dtype=np.int64).reshape(-1)
        if env_indices is None:
            env_indices = np.random.randint(0, self.n_envs, size=batch_inds.shape)
        env_indices = np.asarray(env_indices, dtype=np.int64).reshape(-1)
        if env_indices.shape != batch_inds.shape:
            raise ValueError("batch_inds and env_indices must have the same length")
        if np.any((batch_inds < 0) | (batch_inds >= self.buffer_size)) or np.any(
            (env_indices < 0) | (env_indices >= self.n_envs)
        ):
            raise IndexError("batch_inds or env_indices out of range")
        newest = self._n_added - 1
        absolute = newest - (newest - batch_inds) % self.buffer_size
        invalid = (absolute < 0) | (absolute < self._first_valid[env_indices])
        if np.any(invalid):
            raise IndexError(f"{int(invalid.sum())} of the requested (index, env) pairs hold no valid transition")

        # n-step window, cut at the first episode end and at the newest transition
        steps = np.arange(self.n_steps)
        window = (batch_inds[:, None] + steps) % self.buffer_size
        envs = env_indices[:, None]
        ended = (self.dones[window, envs] > 0) | (absolute[:, None] + steps >= newest)
        last = np.where(ended.any(axis=1), ended.argmax(axis=1), self.n_steps - 1)
        mask = steps[None, :] <= last[:, None]
        rewards_seq = self._normalize_reward(self.rewards[window, envs], env)
        powers = self.gamma ** np.arange(self.n_steps, dtype=np.float32)
        returns = (rewards_seq * powers * mask).sum(axis=1, keepdims=True)
        discounts = self.gamma ** mask.sum(axis=1, keepdims=True).astype(np.float32)
        last_inds = window[np.arange(len(batch_inds)), last]
        dones = self.dones[last_inds, env_indices] * (1.0 - self.timeouts[last_inds, env_indices])
        one_step_dones = self.dones[batch_inds, env_indices] * (1.0 - self.timeouts[batch_inds, env_indices])

        # Frame stacks: the newest frame of o_{t+j} is frame_pos[t] + j inside an episode. o_t and o_{t+1} are
        # read together (k + 1 frames, returned as two overlapping views), o_{t+k} apart (the same view as
        # o_{t+1} when n = 1).
        k = self.frame_stack
        pos = self.frame_pos[batch_inds, env_indices]
        pair = self._gather(env_indices, pos[:, None] + np.arange(1 - k, 2))
        obs, one_step_next_obs = self._obs_tensors(pair, (0, 1), env)
        if self.n_steps == 1:
            next_obs = one_step_next_obs
        else:
            bootstrap = self._gather(env_indices, (pos + last + 1)[:, None] + np.arange(1 - k, 1))
            (next_obs,) = self._obs_tensors(bootstrap, (0,), env)

        return HomomorphicReplayBufferSamples(
            observations=obs,
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations=next_obs,
            dones=self.to_torch(dones[:, None].astype(np.float32, copy=False)),
            rewards=self.to_torch(returns.astype(np.float32, copy=False)),
            discounts=self.to_torch(discounts.astype(np.float32, copy=False)),
            one_step_next_observations=one_step_next_obs,
            one_step_rewards=self.to_torch(rewards_seq[:, :1].astype(np.float32)),
            one_step_dones=self.to_torch(one_step_dones[:, None].astype(np.float32, copy=False)),
        )

    def _obs_tensors(self, frames: np.ndarray, starts: tuple[int, ...], env: VecNormalize | None) -> list[th.Tensor]:
        """
        :param frames: gathered frames ``(batch, m, *frame_shape)``
        :param starts: first frame of each observation to return
        :param env: associated VecEnv, to normalize the observations
        :return: observations ``(batch, *obs_shape)`` of ``frame_stack`` consecutive frames from each start; for
            images without normalisation, views on one tensor of ``frames`` (moved to the device once)
        """
        k, batch = self.frame_stack, len(frames)
        if self.is_image and env is None:
            tensor = self.to_torch(frames)
            return [tensor[:, s : s + k].reshape(batch, *self.obs_shape) for s in starts]
        out = []
        for s in starts:
            obs = self._normalize_obs(frames[:, s : s + k].reshape(batch, *self.obs_shape), env)
            out.append(self.to_torch(np.asarray(obs, dtype=self.sample_obs_dtype)))
        return out

    def to_torch(self, array: np.ndarray, copy: bool = False) -> th.Tensor:
        """
        Convert a numpy array to a tensor on ``self.device``; sampled arrays are fresh, so no copy by default.

        :param array: the array
        :param copy: copy even on the CPU
        :return: the tensor
        """
        return super().to_torch(array, copy=copy)

    # --------------------------------------------------------------- pickle

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in ("_frames", "_segments", "_mmap", "_chunk_ready", "_out_pool", "_out_pool_refs"):
            state.pop(key, None)
        # Only the frames still needed: from the oldest frame of the oldest valid transition of each env
        saved = []
        for e in range(self.n_envs):
            end = int(self._frames_written[e])
            start = end
            if self._first_valid[e] < self._n_added:
                start = int(self.frame_pos[self._first_valid[e] % self.buffer_size, e]) - (self.frame_stack - 1)
            saved.append((start, self._read(e, start, end - start)))
        state["_saved_frames"] = saved
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        saved = state.pop("_saved_frames")
        self.__dict__.update(state)
        self._allocate_frames()
        for e, (start, pieces) in enumerate(saved):
            while pieces:
                piece = pieces.pop(0)  # free each piece once written
                self._ensure(e, start, len(piece))
                self._write(e, start, piece)
                start += len(piece)
