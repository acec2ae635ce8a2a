"""Tests of NStepFrameStackReplayBuffer against a naive reference buffer and through SB3."""

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import sb3_hpg.common.buffers as buffers_module
from sb3_hpg.common.buffers import NStepFrameStackReplayBuffer
from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples

GAMMA = 0.9
FIELDS = HomomorphicReplayBufferSamples._fields


class Streams:
    """
    ``n_envs`` fake envs fed to a buffer as SB3's ``_store_transition`` does (``next_obs`` is the real
    terminal observation at an episode end, the next ``obs`` the reset observation), with random terminations
    and truncations. Pixel envs stack ``k`` random frames of ``frame_shape`` along axis 0 (the reset
    observation holds ``k`` distinct random frames); state envs emit random vectors.
    Every transition is also recorded, in full, for the reference buffer.
    """

    def __init__(self, n_envs, pixels=True, k=3, frame_shape=(3, 12, 12), state_dim=4, p_end=0.15, seed=0):
        self.rng = np.random.default_rng(seed)
        self.n_envs, self.pixels, self.k, self.frame_shape, self.state_dim = n_envs, pixels, k, frame_shape, state_dim
        self.p_end = p_end
        self.obs_shape = (k * frame_shape[0], *frame_shape[1:]) if pixels else (state_dim,)
        self.observation_space = (
            spaces.Box(0, 255, self.obs_shape, np.uint8) if pixels else spaces.Box(-5, 5, self.obs_shape, np.float32)
        )
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)
        self.records = [[] for _ in range(n_envs)]
        self.obs = np.stack([self._reset_obs() for _ in range(n_envs)])

    @property
    def layout(self):
        """The frame-stack kwargs of the buffer (the layout the env would declare)."""
        return dict(frame_stack=self.k) if self.pixels else {}

    def buffer(self, buffer_size, **kwargs):
        """A buffer for these streams (on the CPU, gamma GAMMA, the streams' frame layout unless given)."""
        kwargs = {"gamma": GAMMA, **self.layout, **kwargs}
        return NStepFrameStackReplayBuffer(buffer_size, self.observation_space, self.action_space, "cpu", **kwargs)

    def _frame(self):
        return self.rng.integers(0, 256, size=self.frame_shape, dtype=np.uint8)

    def _reset_obs(self):
        if self.pixels:
            return np.concatenate([self._frame() for _ in range(self.k)])
        return self.rng.standard_normal(self.state_dim).astype(np.float32)

    def _next(self, obs):
        if self.pixels:
            return np.concatenate([obs[self.frame_shape[0] :], self._frame()])
        return self.rng.standard_normal(self.state_dim).astype(np.float32)

    def step(self, buffer=None):
        """Make one step in every env, add it to the buffer and the records; return the add() arguments."""
        next_obs = np.stack([self._next(o) for o in self.obs])
        actions = self.rng.uniform(-1, 1, size=(self.n_envs, 2)).astype(np.float32)
        rewards = self.rng.standard_normal(self.n_envs).astype(np.float32)
        dones = self.rng.random(self.n_envs) < self.p_end
        truncated = dones & (self.rng.random(self.n_envs) < 0.5)
        infos = [{"TimeLimit.truncated": bool(truncated[i])} if dones[i] else {} for i in range(self.n_envs)]
        args = (self.obs.copy(), next_obs.copy(), actions, rewards, dones, infos)
        if buffer is not None:
            buffer.add(*copy.deepcopy(args))
        for i in range(self.n_envs):
            self.records[i].append(
                dict(
                    obs=self.obs[i],
                    next_obs=next_obs[i],
                    action=actions[i],
                    reward=rewards[i],
                    done=dones[i],
                    trunc=truncated[i],
                )
            )
        self.obs = np.stack([self._reset_obs() if dones[i] else next_obs[i] for i in range(self.n_envs)])
        return args


def reference_sample(records, index, n_steps, gamma, handle_timeout=True):
    """The obvious loop-based n-step and 1-step fields of transition ``index`` of one env's records."""
    newest = len(records) - 1
    ret, j = 0.0, 0
    for j in range(n_steps):
        tr = records[index + j]
        ret += gamma**j * float(tr["reward"])
        if tr["done"] or index + j == newest:
            break
    last = records[index + j]
    first = records[index]

    def terminated(tr):
        return float(tr["done"] and not (handle_timeout and tr["trunc"]))

    obs_dtype = np.uint8 if first["obs"].dtype == np.uint8 else np.float32
    return dict(
        observations=first["obs"].astype(obs_dtype),
        actions=first["action"],
        next_observations=last["next_obs"].astype(obs_dtype),
        dones=np.array([terminated(last)]),
        rewards=np.array([ret]),
        discounts=np.array([gamma ** (j + 1)]),
        one_step_next_observations=first["next_obs"].astype(obs_dtype),
        one_step_rewards=np.array([float(first["reward"])]),
        one_step_dones=np.array([terminated(first)]),
    )


def valid_pairs(buffer):
    """All (ring index, env, absolute index) of the valid transitions, from the buffer's bookkeeping."""
    inds, envs, absolute = [], [], []
    for e in range(buffer.n_envs):
        for a in range(int(buffer._first_valid[e]), buffer._n_added):
            inds.append(a % buffer.buffer_size)
            envs.append(e)
            absolute.append(a)
    return np.array(inds), np.array(envs), np.array(absolute)


def check_against_reference(buffer, streams, handle_timeout=True):
    inds, envs, absolute = valid_pairs(buffer)
    samples = buffer._get_samples(inds, env_indices=envs)
    assert isinstance(samples, HomomorphicReplayBufferSamples)
    for name in ("observations", "next_observations", "one_step_next_observations"):
        expected_dtype = th.uint8 if streams.pixels else th.float32
        assert samples._asdict()[name].dtype == expected_dtype
    for name in ("rewards", "dones", "discounts", "one_step_rewards", "one_step_dones"):
        assert samples._asdict()[name].shape == (len(inds), 1)
        assert samples._asdict()[name].dtype == th.float32
    for row, (e, a) in enumerate(zip(envs, absolute, strict=True)):
        ref = reference_sample(streams.records[e], a, buffer.n_steps, buffer.gamma, handle_timeout)
        for name in FIELDS:
            got = samples._asdict()[name][row].numpy()
            if name in ("observations", "next_observations", "one_step_next_observations", "actions"):
                np.testing.assert_array_equal(got, ref[name], err_msg=f"{name} of env {e}, transition {a}")
            else:
                np.testing.assert_allclose(
                    got, ref[name], rtol=1e-5, atol=1e-6, err_msg=f"{name} of env {e}, transition {a}"
                )


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks of a few frames, so that the lazy growth and the chunked gather are exercised."""
    monkeypatch.setattr(buffers_module, "_CHUNK_BYTES", 1000)


@pytest.mark.parametrize("pixels", [True, False])
@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("n_steps", [1, 3, 5])
@pytest.mark.parametrize("storage", ["contiguous", "chunks"])
def test_matches_reference(pixels, n_envs, n_steps, storage, small_chunks):
    streams = Streams(n_envs, pixels=pixels, seed=n_envs * 10 + n_steps)
    per_env = 40
    buffer = NStepFrameStackReplayBuffer(
        per_env * n_envs,
        streams.observation_space,
        streams.action_space,
        device="cpu",
        n_envs=n_envs,
        n_steps=n_steps,
        gamma=GAMMA,
        frame_capacity=3 * per_env,  # no early drop by the frame store here
        storage=storage,
        **streams.layout,
    )
    assert buffer.frame_stack == (3 if pixels else 1)
    assert (buffer._frames is None) == (storage == "chunks")
    for t in range(1, 131):
        streams.step(buffer)
        if t in (1, 7, 40, 41, 97, 130):  # partly filled, exactly full, wrapped at several positions
            assert np.all(buffer.valid_counts() == min(t, per_env))
            assert buffer.size() == min(t, per_env)
            check_against_reference(buffer, streams)
    # sample() draws only valid pairs, all of them, and returns what _get_samples returns for them
    np.random.seed(1)
    inds, envs = buffer._sample_indices(4000)
    expected = set(zip(*valid_pairs(buffer)[:2], strict=True))
    assert set(zip(inds.tolist(), envs.tolist(), strict=True)) == expected
    np.random.seed(2)
    sampled = buffer.sample(64)
    np.random.seed(2)
    inds, envs = buffer._sample_indices(64)
    direct = buffer._get_samples(inds, env_indices=envs)
    for a, b in zip(sampled, direct, strict=True):
        assert th.equal(a, b)


def test_frame_stack_of_state_vectors():
    """frame_stack also applies to stacked state vectors (frames along axis 0)."""
    streams = Streams(2, pixels=True, k=2, frame_shape=(3,), seed=5)
    streams.observation_space = spaces.Box(0, 255, streams.obs_shape, np.uint8)
    buffer = streams.buffer(60, n_envs=2, n_steps=3, frame_stack=2, frame_capacity=100)
    assert buffer.frame_shape == (3,) and not buffer.is_image
    for _ in range(50):
        streams.step(buffer)
    streams.pixels = False  # reference: non-image observations are returned as float32
    check_against_reference(buffer, streams)


def test_short_episodes_drop_oldest_transitions(small_chunks):
    """When the frame store fills before the transition ring, the oldest transitions become invalid, never wrong."""
    streams = Streams(2, pixels=True, p_end=0.4, seed=3)
    buffer = streams.buffer(100, n_envs=2, n_steps=3, frame_stack=3)
    assert buffer.frame_capacity == 50 + 2 + 3 + 1
    with pytest.warns(UserWarning, match="frame_capacity"):
        for _ in range(150):
            streams.step(buffer)
    counts = buffer.valid_counts()
    assert np.all(counts < 50) and np.all(counts > 10)
    check_against_reference(buffer, streams)
    np.random.seed(0)
    inds, envs = buffer._sample_indices(2000)
    assert set(zip(inds.tolist(), envs.tolist(), strict=True)) == set(zip(*valid_pairs(buffer)[:2], strict=True))


def make_buffer(n_steps=3, pixels=True, n_envs=1, buffer_size=50, **kwargs):
    streams = Streams(n_envs, pixels=pixels)
    buffer = streams.buffer(buffer_size, n_envs=n_envs, n_steps=n_steps, **kwargs)
    return buffer, streams


def add_episode(buffer, streams, length, end):
    """Add one episode of ``length`` steps to a 1-env buffer, ending by "terminated", "truncated" or None."""
    obs = streams._reset_obs()
    out = []
    for t in range(length):
        next_obs = streams._next(obs)
        done = end is not None and t == length - 1
        infos = [{"TimeLimit.truncated": end == "truncated", "terminal_observation": next_obs} if done else {}]
        buffer.add(
            obs[None], next_obs[None], np.zeros((1, 2), np.float32), np.array([1.0 + t]), np.array([done]), infos
        )
        out.append((obs, next_obs))
        obs = next_obs
    return out


@pytest.mark.parametrize("end", ["terminated", "truncated"])
def test_episode_end(end):
    buffer, streams = make_buffer(n_steps=3)
    ep = add_episode(buffer, streams, 4, end)
    add_episode(buffer, streams, 5, None)  # next episode (its reset observation differs from the terminal one)
    s = buffer._get_samples(np.array([2, 3]), env_indices=np.array([0, 0]))
    terminal_obs = ep[-1][1]
    for row in range(2):
        # bootstrap (or not) from the real terminal observation, never the next reset observation
        np.testing.assert_array_equal(s.next_observations[row].numpy(), terminal_obs)
        assert s.dones[row].item() == float(end == "terminated")
    np.testing.assert_array_equal(s.one_step_next_observations[1].numpy(), terminal_obs)
    assert s.one_step_dones[1].item() == float(end == "terminated")
    assert s.one_step_dones[0].item() == 0.0
    np.testing.assert_allclose(s.discounts.numpy().ravel(), [GAMMA**2, GAMMA], rtol=1e-6)
    np.testing.assert_allclose(s.rewards.numpy().ravel(), [3 + GAMMA * 4, 4], rtol=1e-6)
    # with handle_timeout_termination=False a truncation is a termination
    buffer, streams = make_buffer(n_steps=3, handle_timeout_termination=False)
    add_episode(buffer, streams, 4, end)
    add_episode(buffer, streams, 2, None)
    assert buffer._get_samples(np.array([3]), env_indices=np.array([0])).dones.item() == 1.0


def test_newest_transition_is_cut():
    """The window never crosses the write cursor: the newest transition bootstraps from its own next obs."""
    buffer, streams = make_buffer(n_steps=3, buffer_size=6)
    ep = add_episode(buffer, streams, 8, None)  # wraps: ring holds steps 2..7, pos = 2
    assert buffer.pos == 2
    s = buffer._get_samples(np.array([0, 1, 2]), env_indices=np.zeros(3, int))  # steps 6, 7 (newest), 2
    np.testing.assert_array_equal(s.next_observations[0].numpy(), ep[7][1])
    np.testing.assert_array_equal(s.next_observations[1].numpy(), ep[7][1])
    np.testing.assert_array_equal(s.next_observations[2].numpy(), ep[4][1])
    np.testing.assert_allclose(s.discounts.numpy().ravel(), [GAMMA**2, GAMMA, GAMMA**3], rtol=1e-6)
    np.testing.assert_allclose(s.rewards.numpy().ravel(), [7 + GAMMA * 8, 8, 3 + GAMMA * 4 + GAMMA**2 * 5], rtol=1e-6)
    assert np.all(s.dones.numpy() == 0)


@pytest.mark.filterwarnings("ignore:.*frame store")
@pytest.mark.parametrize("pixels", [True, False])
def test_one_step_fields_equal_n_step_fields_for_n1(pixels):
    buffer, streams = make_buffer(n_steps=1, pixels=pixels, n_envs=2, buffer_size=40)
    for _ in range(35):
        streams.step(buffer)
    inds, envs, _ = valid_pairs(buffer)
    s = buffer._get_samples(inds, env_indices=envs)
    assert th.equal(s.next_observations, s.one_step_next_observations)
    assert th.equal(s.rewards, s.one_step_rewards)
    assert th.equal(s.dones, s.one_step_dones)
    assert th.allclose(s.discounts, th.full_like(s.discounts, GAMMA))


def test_discontinuity_truncates_previous_transition():
    """An obs that does not continue the previous (not done) transition starts a new episode."""
    buffer, streams = make_buffer(n_steps=3)
    ep = add_episode(buffer, streams, 3, None)
    with pytest.warns(UserWarning, match="truncated"):
        ep2 = add_episode(buffer, streams, 3, None)
    s = buffer._get_samples(np.array([1, 2]), env_indices=np.array([0, 0]))
    np.testing.assert_array_equal(s.next_observations[1].numpy(), ep[2][1])
    np.testing.assert_array_equal(s.next_observations[0].numpy(), ep[2][1])
    assert np.all(s.dones.numpy() == 0)
    np.testing.assert_allclose(s.discounts.numpy().ravel(), [GAMMA**2, GAMMA], rtol=1e-6)
    s = buffer._get_samples(np.array([3]), env_indices=np.array([0]))
    np.testing.assert_array_equal(s.observations[0].numpy(), ep2[0][0])
    np.testing.assert_array_equal(s.next_observations[0].numpy(), ep2[2][1])


def test_same_as_sb3_nstep_buffer_for_states():
    """For state obs (and VecNormalize's normalisation hooks) the n-step fields are those of SB3's NStepReplayBuffer."""
    n_envs, size = 2, 60
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * n_envs), gamma=GAMMA)
    venv.reset()
    for _ in range(20):  # fit the running statistics
        venv.step(np.random.uniform(-2, 2, size=(n_envs, 1)).astype(np.float32))
    streams = Streams(n_envs, pixels=False, state_dim=3, seed=7)
    kwargs = dict(device="cpu", n_envs=n_envs, n_steps=3, gamma=GAMMA)
    ours = NStepFrameStackReplayBuffer(size, streams.observation_space, streams.action_space, **kwargs)
    sb3 = NStepReplayBuffer(size, streams.observation_space, streams.action_space, **kwargs)
    for _ in range(77):
        args = streams.step(ours)
        sb3.add(*args)
    inds = np.arange(size // n_envs)
    for env in (None, venv):
        np.random.seed(3)
        ref = sb3._get_samples(inds, env=env)
        np.random.seed(3)
        env_indices = np.random.randint(0, n_envs, size=inds.shape)
        got = ours._get_samples(inds, env=env, env_indices=env_indices)
        for name in ReplayBufferSamplesFields:
            th.testing.assert_close(got._asdict()[name], getattr(ref, name).float(), rtol=1e-6, atol=1e-6)


ReplayBufferSamplesFields = ("observations", "actions", "next_observations", "dones", "rewards", "discounts")


def assert_same_samples(a, b):
    inds, envs, _ = valid_pairs(a)
    np.testing.assert_array_equal(valid_pairs(b)[0], inds)
    sa = a._get_samples(inds, env_indices=envs)
    sb = b._get_samples(inds, env_indices=envs)
    for x, y in zip(sa, sb, strict=True):
        assert th.equal(x, y)


@pytest.mark.filterwarnings("ignore:.*frame store")
@pytest.mark.parametrize("storage", ["contiguous", "chunks"])
def test_pickle_round_trip(storage, small_chunks):
    streams = Streams(2, pixels=True, seed=11)
    buffer = streams.buffer(80, n_envs=2, n_steps=3, storage=storage, frame_stack=3)
    for _ in range(100):
        streams.step(buffer)
    loaded = pickle.loads(pickle.dumps(buffer, protocol=pickle.HIGHEST_PROTOCOL))
    assert_same_samples(buffer, loaded)
    # the loaded buffer goes on exactly like the original (episode state, write cursors)
    for _ in range(30):
        args = streams.step(buffer)
        loaded.add(*copy.deepcopy(args))
    assert_same_samples(buffer, loaded)
    check_against_reference(loaded, streams)
    assert loaded.nbytes_allocated <= buffer.nbytes_allocated


class TinyImageEnv(gym.Env):
    """
    Channel-first stack of 3 RGB frames (36x36); frame pixels encode (episode id, step) for checks. Random
    terminations; truncation by a TimeLimit wrapper.
    """

    def __init__(self, seed=0):
        self.observation_space = spaces.Box(0, 255, (9, 36, 36), np.uint8)
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)
        self._rng = np.random.default_rng(seed)
        self.episode = 0

    def _frame(self):
        frame = self._rng.integers(0, 256, size=(3, 36, 36), dtype=np.uint8)
        frame[0, 0, 0], frame[0, 0, 1] = self.episode % 256, self.t % 256
        return frame

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        self.frames = [self._frame() for _ in range(3)]  # distinct reset frames
        return np.concatenate(self.frames), {}

    def step(self, action):
        self.t += 1
        self.frames = [*self.frames[1:], self._frame()]
        terminated = bool(self._rng.random() < 0.03) and self.t < 20  # t = 20: truncation only
        return np.concatenate(self.frames), float(action[0]), terminated, False, {}


def make_tiny_env(seed):
    return lambda: gym.wrappers.TimeLimit(TinyImageEnv(seed), max_episode_steps=20)


def test_sb3_collection_flow_with_pixels():
    """Through SB3's own collection (VecEnv auto-reset, terminal_observation, TimeLimit.truncated), 2 envs."""
    env = DummyVecEnv([make_tiny_env(0), make_tiny_env(1)])
    model = TD3(
        "CnnPolicy",
        env,
        buffer_size=400,
        learning_starts=1000,
        replay_buffer_class=NStepFrameStackReplayBuffer,
        replay_buffer_kwargs=dict(n_steps=3, gamma=0.99, frame_capacity=400, frame_stack=3),
        seed=0,
        device="cpu",
    )
    model.learn(600)
    buffer = model.replay_buffer
    assert isinstance(buffer, NStepFrameStackReplayBuffer) and buffer.frame_stack == 3
    inds, envs, _ = valid_pairs(buffer)
    assert len(inds) == 400
    s = buffer._get_samples(inds, env_indices=envs)
    obs, nxt, one = (
        x.numpy()[:, 6, 0, :2].astype(int) for x in (s.observations, s.next_observations, s.one_step_next_observations)
    )
    k = np.round(np.log(s.discounts.numpy().ravel()) / np.log(0.99)).astype(int)
    # the bootstrap observation is k steps later in the same episode (the real terminal observation at ends)
    np.testing.assert_array_equal(nxt[:, 0], obs[:, 0])
    np.testing.assert_array_equal(nxt[:, 1], (obs[:, 1] + k) % 256)
    np.testing.assert_array_equal(one[:, 0], obs[:, 0])
    np.testing.assert_array_equal(one[:, 1], (obs[:, 1] + 1) % 256)
    # terminations give dones = 1, truncations (t = 20) never; windows shorter than 3 end at one of them, or
    # at the newest transition of an env (at most 2 windows an env)
    dones = s.dones.numpy().ravel() > 0
    truncated = nxt[:, 1] == 20
    assert dones.any() and truncated.any() and not np.any(dones & truncated)
    assert np.sum((k < 3) & ~dones & ~truncated) <= 4


@pytest.mark.parametrize("policy", ["MlpPolicy", "CnnPolicy"])
def test_sb3_td3_learns_and_save_load(policy, tmp_path):
    env = gym.make("Pendulum-v1") if policy == "MlpPolicy" else DummyVecEnv([make_tiny_env(0)])
    model = TD3(
        policy,
        env,
        buffer_size=500,
        batch_size=32,
        learning_starts=50,
        replay_buffer_class=NStepFrameStackReplayBuffer,
        replay_buffer_kwargs=dict(n_steps=3, gamma=0.99),
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=0,
        device="cpu",
    )
    model.learn(250)
    assert model._n_updates > 0
    assert isinstance(model.replay_buffer, NStepFrameStackReplayBuffer) and isinstance(
        model.replay_buffer, ReplayBuffer
    )
    assert isinstance(model.replay_buffer.sample(8), HomomorphicReplayBufferSamples)
    path = tmp_path / "buffer.pkl"
    model.save_replay_buffer(path)
    model2 = TD3(policy, env, buffer_size=10, replay_buffer_class=NStepFrameStackReplayBuffer, device="cpu")
    model2.load_replay_buffer(path)
    assert isinstance(model2.replay_buffer, NStepFrameStackReplayBuffer)
    assert_same_samples(model.replay_buffer, model2.replay_buffer)
    with pytest.warns(UserWarning, match="stored as truncated"):
        model2.learn(20)  # collection goes on with the loaded buffer (learn() resets the env: a discontinuity)
    assert model2.replay_buffer._n_added == model.replay_buffer._n_added + 20


def test_bad_inputs():
    box = spaces.Box(0, 255, (9, 12, 12), np.uint8)
    act = spaces.Box(-1, 1, (2,), np.float32)
    with pytest.raises(ValueError, match="n_steps must be >= 1"):
        NStepFrameStackReplayBuffer(10, box, act, n_steps=0)
    with pytest.raises(ValueError, match="larger than the capacity"):
        NStepFrameStackReplayBuffer(10, box, act, n_envs=2, n_steps=6)
    with pytest.raises(NotImplementedError, match="Dict observation spaces"):
        NStepFrameStackReplayBuffer(10, spaces.Dict({"a": box}), act)
    with pytest.raises(ValueError, match="not a stack of frame_stack=2"):
        NStepFrameStackReplayBuffer(10, box, act, frame_stack=2)
    with pytest.raises(ValueError, match="not a stack"):
        NStepFrameStackReplayBuffer(10, box, act, frame_stack=3, frame_channels=2)

    for bad in (0, -1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="frame_stack must be an int >= 1"):
            NStepFrameStackReplayBuffer(10, box, act, frame_stack=bad)
    with pytest.raises(ValueError, match="frame_channels must be an int >= 1"):
        NStepFrameStackReplayBuffer(10, box, act, frame_channels=0)

    buffer = NStepFrameStackReplayBuffer(10, box, act, device="cpu", n_steps=2, frame_stack=3)
    obs = np.zeros((1, 9, 12, 12), np.uint8)
    args = (np.zeros((1, 2), np.float32), np.zeros(1), np.zeros(1, bool), [{}])
    with pytest.raises(ValueError, match="shape"):
        buffer.add(np.zeros((1, 9, 12, 11), np.uint8), obs, *args)
    with pytest.raises(ValueError, match="dtype"):
        buffer.add(obs.astype(np.float32), obs, *args)
    broken = obs.copy()
    broken[0, 0] = 1  # the oldest frame of next_obs is not the middle frame of obs
    with pytest.raises(ValueError, match="Frame stacks do not chain"):
        buffer.add(obs, broken, *args)
    assert buffer.size() == 0  # nothing was stored by the failed calls
    NStepFrameStackReplayBuffer(10, box, act, device="cpu", frame_stack=3, check_frame_stack=False).add(
        obs, broken, *args
    )
    with pytest.raises(ValueError, match="empty"):
        buffer.sample(4)
    buffer.add(obs, obs, *args)
    with pytest.raises(IndexError, match="no valid transition"):
        buffer._get_samples(np.array([0, 1]), env_indices=np.array([0, 0]))
    state = spaces.Box(-1, 1, (3,), np.float32)
    buffer = NStepFrameStackReplayBuffer(10, state, act, device="cpu")
    with pytest.raises(ValueError, match="dtype"):
        buffer.add(np.zeros((1, 3), np.complex64), np.zeros((1, 3), np.float32), *args)
    buffer.add(np.zeros((1, 3), np.float64), np.zeros((1, 3), np.float64), *args)  # float64 is cast to float32


@pytest.mark.filterwarnings("ignore:.*nothing says how")
def test_frame_layout_is_given_never_guessed():
    act = spaces.Box(-1, 1, (2,), np.float32)

    def frames(shape, dtype=np.uint8, **kwargs):
        b = NStepFrameStackReplayBuffer(10, spaces.Box(0, 255, shape, dtype), act, **kwargs)
        return b.frame_stack, b.frame_channels

    # without a layout, every observation is one frame, whatever its channel count
    for shape in [(9, 84, 84), (3, 84, 84), (4, 84, 84), (2, 40, 40), (10, 41, 40), (84, 84, 9)]:
        assert frames(shape) == (1, shape[0])
    assert frames((9, 84, 84), frame_stack=3) == (3, 3)
    assert frames((4, 84, 84), frame_stack=4) == (4, 1)  # grayscale stack (Atari)
    assert frames((9, 84, 84), frame_channels=3) == (3, 3)
    assert frames((9, 84, 84), frame_channels=9) == (1, 9)
    assert frames((12, 84, 84), frame_stack=3) == (3, 4)
    assert frames((9, 84, 84), frame_stack=3, frame_channels=3) == (3, 3)
    assert frames((9, 84, 84), dtype=np.float32) == (1, 9)  # not an image
    assert frames((6,), dtype=np.float32) == (1, 6)


@pytest.mark.filterwarnings("ignore:.*frame store")
def test_memory_estimate_matches_allocation(small_chunks):
    streams = Streams(2, pixels=True, seed=2)
    for storage in ("contiguous", "chunks"):
        buffer = streams.buffer(60, n_envs=2, storage=storage, frame_stack=3)
        frames = 2 * buffer.frame_capacity * buffer.frame_nbytes
        small = sum(a.nbytes for a in (buffer.actions, buffer.rewards, buffer.dones, buffer.timeouts, buffer.frame_pos))
        assert buffer.nbytes_estimate == frames + small + buffer._last_next_obs.nbytes
        assert buffer.nbytes_allocated < buffer.nbytes_estimate / 5
        for _ in range(80):  # more frames than the frame rings hold
            streams.step(buffer)
        assert buffer.nbytes_allocated == buffer.nbytes_estimate
        if storage == "chunks":
            arrays = [s for s in buffer._segments if s is not None]
            assert sum(a.nbytes for a in arrays) == frames
        else:
            assert buffer._frames.nbytes == frames


def test_default_size_is_lazy():
    """The paper's default (1e6 transitions of 9x84x84, ~21 GB) is created and used without allocating it."""
    space = spaces.Box(0, 255, (9, 84, 84), np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the estimate may exceed this machine's memory
        buffer = NStepFrameStackReplayBuffer(
            1_000_000, space, spaces.Box(-1, 1, (6,), np.float32), "cpu", n_steps=3, frame_stack=3
        )
    per_transition = buffer.nbytes_estimate / 1e6
    assert 3 * 84 * 84 < per_transition < 1.05 * 3 * 84 * 84 + 100  # one frame, the margin, small fields
    assert per_transition < 2 * 9 * 84 * 84 / 5
    obs = np.zeros((1, 9, 84, 84), np.uint8)
    for _ in range(10):
        buffer.add(obs, obs, np.zeros((1, 6)), np.zeros(1), np.zeros(1, bool), [{}])
    assert buffer.sample(4).observations.shape == (4, 9, 84, 84)
    assert buffer.nbytes_allocated < 200 * 1024**2


def test_memory_warning_and_error(monkeypatch):
    space = spaces.Box(0, 255, (9, 12, 12), np.uint8)
    act = spaces.Box(-1, 1, (2,), np.float32)
    monkeypatch.setattr(NStepFrameStackReplayBuffer, "_memory", lambda self: (50_000, 100_000))
    with pytest.warns(UserWarning, match=r"more than this machine's total memory.*smaller buffer_size"):
        buffer = NStepFrameStackReplayBuffer(1000, space, act, device="cpu")
    obs = np.zeros((1, 9, 12, 12), np.uint8)
    with pytest.raises(MemoryError, match=r"buffer_size=1000.*smaller buffer_size"):
        buffer.add(obs, obs, np.zeros((1, 2)), np.zeros(1), np.zeros(1, bool), [{}])
    assert buffer.size() == 0
    monkeypatch.setattr(NStepFrameStackReplayBuffer, "_memory", lambda self: (10**9, 2 * 10**12))
    with pytest.warns(UserWarning, match="available memory"):
        NStepFrameStackReplayBuffer(10**5, spaces.Box(0, 255, (9, 84, 84), np.uint8), act, device="cpu")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        NStepFrameStackReplayBuffer(100, space, act, device="cpu", frame_stack=3)  # fits: no warning


@pytest.mark.parametrize("storage", ["contiguous", "chunks"])
def test_sampled_batches_are_never_overwritten(storage):
    """Output arrays are recycled only once nothing refers to them: a batch (or a view of it) that is kept stays intact."""
    streams = Streams(1, pixels=True, seed=4)
    buffer = streams.buffer(50, n_steps=3, storage=storage, frame_capacity=150, frame_stack=3)
    for _ in range(50):
        streams.step(buffer)
    kept = [buffer.sample(16) for _ in range(4)]
    copies = [[x.clone() for x in batch] for batch in kept]
    view = kept[0].next_observations[:, :3]
    view_copy = view.clone()
    del kept[0]
    for _ in range(20):
        buffer.sample(16)
    for batch, batch_copy in zip(kept, copies[1:], strict=True):
        for x, y in zip(batch, batch_copy, strict=True):
            assert th.equal(x, y)
    assert th.equal(view, view_copy)
    assert len(buffer._out_pool) <= buffer._OUT_POOL_SIZE
    # once released, the arrays are reused
    del kept, view
    pool_ids = {id(a) for a in buffer._out_pool}
    batch = buffer.sample(16)
    assert batch.observations.numpy().base is not None or id(batch.observations.numpy()) in pool_ids
    assert any(np.shares_memory(batch.observations.numpy(), a) for a in buffer._out_pool)


def test_discrete_observations():
    """Discrete observations (SB3 shape (1,)) with several envs: stored as integers, returned as float32."""
    space = spaces.Discrete(7)
    buffer = NStepFrameStackReplayBuffer(20, space, spaces.Box(-1, 1, (1,), np.float32), "cpu", n_envs=2, n_steps=2)
    obs = np.array([1, 2])
    for t in range(5):
        next_obs = (obs + 1) % 7
        buffer.add(obs, next_obs, np.zeros((2, 1)), np.array([t, -t]), np.array([False, t == 2]), [{}, {}])
        obs = np.where([False, t == 2], [0, 0], next_obs)
    s = buffer._get_samples(np.array([0, 0, 2]), env_indices=np.array([0, 1, 1]))
    assert s.observations.dtype == th.float32 and s.observations.shape == (3, 1)
    np.testing.assert_array_equal(s.observations.numpy().ravel(), [1, 2, 4])
    np.testing.assert_array_equal(s.next_observations.numpy().ravel(), [3, 4, 5])
    np.testing.assert_array_equal(s.dones.numpy().ravel(), [0, 0, 1])
    np.testing.assert_allclose(s.rewards.numpy().ravel(), [0 + 0.99 * 1, 0 - 0.99 * 1, -2])


@pytest.mark.filterwarnings("ignore:.*frame store")
def test_image_observations_are_views_on_one_gather():
    buffer, streams = make_buffer(n_steps=3, n_envs=2, buffer_size=40)
    for _ in range(30):
        streams.step(buffer)
    s = buffer.sample(8)
    assert s.observations.data_ptr() != s.one_step_next_observations.data_ptr()
    assert s.observations.untyped_storage().data_ptr() == s.one_step_next_observations.untyped_storage().data_ptr()
    # o_{t+1}'s older frames are o_t's newer frames, read once
    assert th.equal(s.observations[:, 3:], s.one_step_next_observations[:, :-3])
    buffer, streams = make_buffer(n_steps=1)
    for _ in range(10):
        streams.step(buffer)
    s = buffer.sample(8)
    assert s.next_observations is s.one_step_next_observations


def test_storage_fallback_when_no_reservation(monkeypatch):
    """storage="auto" falls back to separate chunks when the address space cannot be reserved."""

    def failing_mmap(*args, **kwargs):
        raise OSError("no address space")

    monkeypatch.setattr(buffers_module.mmap, "mmap", failing_mmap)
    streams = Streams(1, pixels=True, seed=9)
    buffer = streams.buffer(30, n_steps=2, frame_stack=3)
    assert buffer._frames is None and buffer._segments is not None
    for _ in range(20):
        streams.step(buffer)
    check_against_reference(buffer, streams)
    with pytest.raises(MemoryError, match=r"buffer_size=30.*smaller buffer_size"):
        streams.buffer(30, storage="contiguous", frame_stack=3)


# ---------------------------------------------------------------------------------------------- frame layout


@pytest.mark.filterwarnings("ignore:.*nothing says how")
@pytest.mark.parametrize("channels", [2, 4, 10])
def test_unstacked_images_of_any_channel_count(channels):
    """Images that are not frame stacks (every observation new, as SB3's FakeImageEnv) are stored and sampled
    exactly, whatever their channel count (a channel-count guess used to fail on the first add)."""
    streams = Streams(2, pixels=True, k=1, frame_shape=(channels, 9, 8), seed=channels)
    buffer = streams.buffer(60, n_envs=2, n_steps=3, frame_stack=None, frame_capacity=100)
    assert (buffer.frame_stack, buffer.frame_channels) == (1, channels)
    for _ in range(45):
        streams.step(buffer)
    check_against_reference(buffer, streams)


@pytest.mark.filterwarnings("ignore:.*nothing says how")
def test_stacks_stored_whole_without_a_layout_match_reference():
    """A frame stack stored without its layout: each observation whole, the same samples (only more memory)."""
    streams = Streams(2, pixels=True, seed=21)
    kwargs = dict(n_envs=2, n_steps=3, gamma=GAMMA, frame_capacity=120)  # no early drop in either
    whole = streams.buffer(60, frame_stack=None, **kwargs)
    stacked = streams.buffer(60, frame_stack=3, **kwargs)
    for _ in range(45):
        args = streams.step(whole)
        stacked.add(*copy.deepcopy(args))
    check_against_reference(whole, streams)
    assert_same_samples(whole, stacked)
    assert whole.frame_nbytes == 3 * stacked.frame_nbytes


def test_unknown_image_layout_is_said_once(monkeypatch):
    monkeypatch.setattr(buffers_module, "_warned_unknown_layout", False)
    act = spaces.Box(-1, 1, (2,), np.float32)
    box = spaces.Box(0, 255, (9, 12, 12), np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        NStepFrameStackReplayBuffer(10, box, act, frame_stack=3)  # given: nothing to say
        NStepFrameStackReplayBuffer(10, box, act, frame_stack=1)
        NStepFrameStackReplayBuffer(10, spaces.Box(0, 255, (1, 12, 12), np.uint8), act)  # one channel: one frame
        NStepFrameStackReplayBuffer(10, spaces.Box(-1, 1, (9,), np.float32), act)  # not an image
    with pytest.warns(UserWarning, match=r"\(9, 12, 12\).*stored whole.*frame_stack=k"):
        NStepFrameStackReplayBuffer(10, box, act)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        NStepFrameStackReplayBuffer(10, spaces.Box(0, 255, (4, 12, 12), np.uint8), act)  # said once per process


class StackedStateEnv(gym.Env):
    """Random 3-d states; ``metadata`` as given."""

    observation_space = spaces.Box(-1, 1, (6,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, metadata=None, shape=(6,)):
        self.metadata = metadata or {}
        self.observation_space = spaces.Box(-1, 1, shape, np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def test_env_frame_layout():
    from stable_baselines3.common.vec_env import VecFrameStack, VecTransposeImage

    from sb3_hpg.common.buffers import FRAME_STACK_METADATA_KEY, env_frame_layout

    def layout(venv):
        return env_frame_layout(venv, venv.observation_space)

    def box_env(shape, metadata=None):
        def make():
            env = StackedStateEnv(metadata, shape)
            env.observation_space = spaces.Box(0, 255, shape, np.uint8)
            return env

        return make

    # SB3's VecFrameStack: channel-last images then VecTransposeImage (SB3's automatic wrap), channel-first
    # images, state vectors
    venv = VecTransposeImage(VecFrameStack(DummyVecEnv([box_env((20, 24, 3))]), 4))
    assert venv.observation_space.shape == (12, 20, 24)
    assert layout(venv) == {"frame_stack": 4, "frame_channels": 3}
    venv = VecFrameStack(DummyVecEnv([box_env((3, 12, 12))]), 2, channels_order="first")
    assert layout(venv) == {"frame_stack": 2, "frame_channels": 3}
    assert layout(VecFrameStack(DummyVecEnv([lambda: StackedStateEnv()]), 3)) == {"frame_stack": 3, "frame_channels": 6}
    # channel-last stack without the transposition (frames along the last axis): not usable, None
    assert layout(VecFrameStack(DummyVecEnv([box_env((20, 24, 3))]), 4)) is None
    assert layout(VecFrameStack(DummyVecEnv([lambda: StackedStateEnv(shape=(2, 3))]), 4)) is None
    # the outermost stacking wins over what the inner env declares
    declared = {FRAME_STACK_METADATA_KEY: {"num_frames": 2, "frame_channels": 3}}
    venv = VecFrameStack(DummyVecEnv([box_env((6, 12, 12), declared)]), 2, channels_order="first")
    assert layout(venv) == {"frame_stack": 2, "frame_channels": 6}
    # gymnasium's FrameStackObservation: frames along a new leading axis
    venv = DummyVecEnv([lambda: gym.wrappers.FrameStackObservation(gym.make("Pendulum-v1"), 5)] * 2)
    assert layout(venv) == {"frame_stack": 5, "frame_channels": 1}
    # env.metadata (hpg_envs' pixel envs), also through VecNormalize; must fit the observation shape
    assert layout(VecNormalize(DummyVecEnv([box_env((6, 12, 12), declared)] * 2))) == {
        "frame_stack": 2,
        "frame_channels": 3,
    }
    assert layout(DummyVecEnv([box_env((9, 12, 12), declared)])) is None  # changed by a wrapper: not trusted
    assert layout(DummyVecEnv([box_env((9, 12, 12))])) is None  # nothing declared
    assert env_frame_layout(None, spaces.Box(0, 255, (9, 12, 12), np.uint8)) is None
    with pytest.raises(ValueError, match=r"metadata\['frame_stack'\] must be a dict"):
        layout(DummyVecEnv([box_env((6, 12, 12), {FRAME_STACK_METADATA_KEY: 2})]))
    # the user's choice wins
    venv = DummyVecEnv([box_env((6, 12, 12), declared)])
    assert NStepFrameStackReplayBuffer.with_env_frame_layout({}, venv, venv.observation_space) == {
        "frame_stack": 2,
        "frame_channels": 3,
    }
    user = {"frame_stack": 1}
    assert NStepFrameStackReplayBuffer.with_env_frame_layout(user, venv, venv.observation_space) == user


def test_sb3_cut_of_the_last_trajectory_is_a_truncation():
    """SB3's ``_setup_learn`` (optimize_memory_usage=True, learn() again) writes ``dones[pos - 1] = True`` before it
    resets the env: stored as a truncation (bootstrap), and the next obs starts an episode, without a warning."""
    buffer, streams = make_buffer(n_steps=3, optimize_memory_usage=True)
    assert buffer.optimize_memory_usage
    ep = add_episode(buffer, streams, 3, None)
    buffer.dones[(buffer.pos - 1) % buffer.buffer_size] = True  # what SB3 does
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ep2 = add_episode(buffer, streams, 3, None)
    s = buffer._get_samples(np.array([0, 2, 3]), env_indices=np.zeros(3, int))
    np.testing.assert_array_equal(s.next_observations[0].numpy(), ep[2][1])  # cut at the end of the trajectory
    np.testing.assert_array_equal(s.next_observations[1].numpy(), ep[2][1])
    assert np.all(s.dones.numpy() == 0)  # a truncation: bootstrap
    np.testing.assert_allclose(s.discounts.numpy().ravel(), [GAMMA**3, GAMMA, GAMMA**3], rtol=1e-6)
    np.testing.assert_array_equal(s.observations[2].numpy(), ep2[0][0])  # the new episode's frames
    np.testing.assert_array_equal(s.next_observations[2].numpy(), ep2[2][1])
