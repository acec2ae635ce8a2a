"""
DrQV2 and DrQ, the cores of the TD3 and SAC families: their updates, layouts, schedules, save/load and zoo runs, and
the exact ablations (HomomorphicTD3 / HomomorphicSAC with ``abstract_side=False`` equal DrQV2 / DrQ bit for bit).
"""

import contextlib
import inspect
import io

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from algo_helpers import changed, filled, grads_nonzero, params, zero_grads
from toy_envs import PointImageEnv

from sb3_hpg import DBC, DrQ, DrQV2, HomomorphicSAC, HomomorphicTD3
from sb3_hpg.common.torch_layers import DrQv2Encoder
from sb3_hpg.drqv2.algo import clipped_noisy_action
from sb3_hpg.sac.algo import DEFAULT_TABLES
from sb3_hpg.td3.algo import DEFAULT_TABLES as TD3_DEFAULT_TABLES

SMALL = dict(net_arch=[32, 32])
SMALL_PIXELS = dict(net_arch=[32, 32], features_extractor_kwargs=dict(features_dim=16))


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def make(algo_class, pixels: bool = True, policy_kwargs: dict | None = None, **kwargs):
    env = PointImageEnv(size=16, max_steps=20) if pixels else gym.make("Pendulum-v1")
    base = SMALL_PIXELS if pixels else SMALL
    kwargs = {"n_steps": 3, "learning_starts": 64, "batch_size": 16, "buffer_size": 500, "seed": 0, **kwargs}
    return algo_class(
        "CnnPolicy" if pixels else "MlpPolicy", env, policy_kwargs={**base, **(policy_kwargs or {})}, **kwargs
    )


def state(model) -> dict[str, th.Tensor]:
    return {name: value.detach().clone() for name, value in model.policy.state_dict().items()}


def assert_same_update(a, b) -> None:
    """Every weight of both policies equal bit for bit, and the same optimiser states."""
    sa, sb = state(a), state(b)
    assert sorted(sa) == sorted(sb)
    different = [name for name in sa if not th.equal(sa[name], sb[name])]
    assert not different, different
    for name in ["actor", "critic"]:
        oa, ob = getattr(a, name).optimizer.state_dict()["state"], getattr(b, name).optimizer.state_dict()["state"]
        assert all(th.equal(oa[k][s], ob[k][s]) for k in oa for s in oa[k]), name


# ---------------------------------------------------------------------------- the exact ablations


@pytest.mark.parametrize("pixels", [True, False])
def test_homomorphic_td3_without_abstract_side_is_drqv2_bit_for_bit(pixels: bool) -> None:
    # each model right after its construction: SB3 seeds torch's global RNG there, and learn() draws from it
    ablation = make(HomomorphicTD3, pixels, abstract_side=False)
    ablation.learn(300)
    # DrQV2 with HomomorphicTD3's defaults (the paper's table on pixels, SB3 TD3's settings on states) and its
    # layout (shared trunk, target encoder)
    table = TD3_DEFAULT_TABLES["paper" if pixels else "states"]
    drqv2 = make(
        DrQV2,
        pixels,
        **{name: value for name, value in table.items() if name != "n_steps"},
        policy_kwargs=dict(separate_trunks=False),
        train_freq=1,
        policy_delay=2,
        target_update_interval=2,
    )
    drqv2.learn(300)
    assert ablation.policy.homomorphism is None and ablation.policy.abstract_critic is None
    assert_same_update(ablation, drqv2)
    assert ablation.last_train_logs == drqv2.last_train_logs
    # and the abstract side, switched on, changes the update
    full = make(HomomorphicTD3, pixels)
    full.learn(300)
    assert not th.equal(state(full)["actor.mu.0.weight"], state(drqv2)["actor.mu.0.weight"])


@pytest.mark.parametrize("abstract_policy", ["separate", "pushforward"])
@pytest.mark.parametrize("pixels", [True, False])
def test_homomorphic_sac_without_abstract_side_is_drq_bit_for_bit(pixels: bool, abstract_policy: str) -> None:
    ablation = make(HomomorphicSAC, pixels, abstract_side=False, abstract_policy=abstract_policy)
    ablation.learn(300)
    # DrQ with HomomorphicSAC's defaults: the paper's table on pixels, SB3 SAC's settings on states
    table = DEFAULT_TABLES["paper" if pixels else "states"]
    drq_arguments = inspect.signature(DrQ.__init__).parameters
    settings = {name: value for name, value in table.items() if name in drq_arguments and name != "n_steps"}
    drq = make(DrQ, pixels, **settings, target_augmentations=1, q_augmentations=1)
    drq.learn(300)
    assert ablation.policy.homomorphism is None and ablation.policy.abstract_actor is None
    assert_same_update(ablation, drq)
    assert th.equal(ablation.log_ent_coef, drq.log_ent_coef)
    assert ablation.last_train_logs == drq.last_train_logs
    full = make(HomomorphicSAC, pixels, abstract_policy=abstract_policy, lifting_samples=4)
    full.learn(300)
    assert not th.equal(state(full)["actor.mu.weight"], state(drq)["actor.mu.weight"])


def test_the_ablation_saves_loads_and_logs_no_abstract_key(tmp_path) -> None:
    for algo_class in (HomomorphicTD3, HomomorphicSAC):
        model = make(algo_class, pixels=False, abstract_side=False, learning_starts=30)
        model.learn(60)
        assert not any("abstract" in key or "value_equivalence" in key for key in model.last_train_logs)
        model.save(tmp_path / "ablation.zip")
        loaded = algo_class.load(tmp_path / "ablation.zip", env=gym.make("Pendulum-v1"))
        assert loaded.abstract_side is False and loaded.policy.homomorphism is None
        loaded.learn(20, reset_num_timesteps=False)
        assert loaded.num_timesteps == 80


def test_ablation_rejects_options_that_need_the_abstract_side() -> None:
    with pytest.raises(ValueError, match="abstract_side=False"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", abstract_side=False, hpg_update="hpg_only")
    with pytest.raises(ValueError, match="abstract_side=False"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", abstract_side=False, hpg_update="hpg_only")
    with pytest.raises(ValueError, match="abstract_side must be True or False"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", abstract_side="no")


# ---------------------------------------------------------------------------- DrQV2


@pytest.fixture(scope="module")
def drqv2_pixels() -> DrQV2:
    return filled(make(DrQV2, pixels=True))


def test_drqv2_layout_is_drqv2s(drqv2_pixels: DrQV2) -> None:
    policy = drqv2_pixels.policy
    encoder = policy.critic.features_extractor
    assert isinstance(encoder, DrQv2Encoder) and isinstance(encoder.trunk, th.nn.Identity)  # convolutions only
    assert policy.actor.features_extractor is encoder and not drqv2_pixels.target_actor  # DrQ-v2: online actor's a'
    # SB3 TD3's target actor is there all the same (its own trunk and head, on the target encoder)
    assert policy.actor_target.features_extractor is policy.critic_target.features_extractor
    assert policy.actor_target.trunk is not policy.actor.trunk
    assert policy.actor.trunk[0].out_features == policy.critic.trunk[0].out_features == 16
    assert policy.actor.trunk is not policy.critic.trunk
    assert drqv2_pixels.target_encoder is False and drqv2_pixels.train_freq.frequency == 2
    assert (drqv2_pixels.policy_delay, drqv2_pixels.target_update_interval) == (1, 1)
    actor_optimised = {p for group in policy.actor.optimizer.param_groups for p in group["params"]}
    assert actor_optimised == set(policy.actor.trunk.parameters()) | set(policy.actor.mu.parameters())
    # published defaults: hidden 1024 (policy), lr 1e-4, batch 256, n-step 3, tau 0.01, clip 0.3
    default = DrQV2("CnnPolicy", PointImageEnv(size=16), buffer_size=10)
    assert default.policy.net_arch == [1024, 1024] and default.learning_rate == 1e-4
    assert (default.batch_size, default.n_steps, default.tau, default.target_noise_clip) == (256, 3, 0.01, 0.3)
    assert default.policy.trunk_dim == 50


def test_drqv2_gradient_routing(drqv2_pixels: DrQV2) -> None:
    model, policy = drqv2_pixels, drqv2_pixels.policy
    zero_grads(model)
    critic_loss, _, _ = model._critic_loss(model._sample_encoded_batch(16))
    critic_loss.backward()
    assert grads_nonzero(policy.critic.features_extractor) and grads_nonzero(policy.critic.trunk)
    assert not grads_nonzero(policy.actor.trunk) and not grads_nonzero(policy.actor.mu)
    assert not grads_nonzero(policy.critic_target)
    # the actor step moves the actor (trunk and MLP) only
    frozen = [policy.critic, policy.critic_target]
    before = [params(module) for module in frozen]
    actor_trunk, actor_mu = params(policy.actor.trunk), params(policy.actor.mu)
    model._update_actor(model._sample_encoded_batch(16), model._new_logs())
    assert changed(actor_trunk, policy.actor.trunk) and changed(actor_mu, policy.actor.mu)
    assert not any(changed(b, module) for b, module in zip(before, frozen, strict=True))


def test_drqv2_next_states_through_the_online_encoder(drqv2_pixels: DrQV2) -> None:
    """target_encoder=False (DrQ-v2): the target critic's copy of the encoder is not read."""
    model = drqv2_pixels
    batch_data = model.replay_buffer.sample(8)
    th.manual_seed(3)
    first = model._critic_loss(model._encode_batch(batch_data))[0]
    for p in model.policy.critic_target.features_extractor.parameters():
        p.data.add_(1.0)
    th.manual_seed(3)
    second = model._critic_loss(model._encode_batch(batch_data))[0]
    assert th.equal(first, second)


def test_clipped_noisy_action_is_drqv2s_truncated_normal_sample() -> None:
    mean = th.tensor([[0.0, 0.95, -0.999]], requires_grad=True)
    th.manual_seed(0)
    action = clipped_noisy_action(mean, std=10.0, noise_clip=0.3)
    th.manual_seed(0)
    eps = th.empty(mean.shape).normal_()
    expected = (mean + (eps * 10.0).clamp(-0.3, 0.3)).clamp(-1 + 1e-6, 1 - 1e-6)
    assert th.equal(action, expected)
    assert (action - mean).abs().max() <= 0.3 + 1e-6 and action.abs().max() < 1
    action.sum().backward()
    assert th.equal(mean.grad, th.ones_like(mean))  # straight through the clamp


def test_drqv2_noise_follows_the_exploration_schedule() -> None:
    model = filled(make(DrQV2, pixels=False, exploration_noise_steps=200))
    assert model._noise_std() == pytest.approx(1.0 - 0.9 * 100 / 200)  # 100 env steps: 100 noise draws
    fixed = make(DrQV2, pixels=False, target_policy_noise=0.2)
    assert fixed._noise_std() == 0.2


@pytest.mark.parametrize("algo_class", [DrQV2, DrQ])
def test_schedules_count_gradient_steps_across_train_calls(algo_class) -> None:
    """policy_delay and target_update_interval count gradient steps, not steps inside one train() call."""
    model = filled(make(algo_class, pixels=False, policy_delay=3, target_update_interval=2))
    actor, target = model.policy.actor, model.policy.critic_target
    history = []
    for _ in range(6):
        actor_before, target_before = params(actor), params(target)
        model.train(gradient_steps=1, batch_size=16)
        history.append((changed(actor_before, actor), changed(target_before, target)))
    assert [moved for moved, _ in history] == [False, False, True, False, False, True]
    assert [moved for _, moved in history] == [False, True, False, True, False, True]


def test_drqv2_save_load_round_trip(tmp_path) -> None:
    model = make(DrQV2, pixels=True, learning_starts=40)
    model.learn(100)
    observations = np.stack([model.env.observation_space.sample() for _ in range(4)])
    actions = model.predict(observations, deterministic=True)[0]
    model.save(tmp_path / "drqv2.zip")
    loaded = DrQV2.load(tmp_path / "drqv2.zip", env=PointImageEnv(size=16, max_steps=20))
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], actions)
    assert_same_update(model, loaded)
    assert loaded.policy.separate_trunks and loaded.action_noise.n_calls == model.action_noise.n_calls
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps == 120
    for key in ("critic_loss", "actor_loss", "q_value"):
        assert np.isfinite(loaded.last_train_logs[key])


# ---------------------------------------------------------------------------- DrQ


def test_drq_defaults_and_layout() -> None:
    model = DrQ("CnnPolicy", PointImageEnv(size=16), buffer_size=10)
    assert (model.learning_rate, model.batch_size, model.n_steps, model.tau) == (1e-3, 512, 1, 0.01)
    assert (model.target_augmentations, model.q_augmentations) == (2, 2)
    assert (model.policy_delay, model.target_update_interval, model.learning_starts) == (2, 2, 1000)
    assert th.exp(model.log_ent_coef).item() == pytest.approx(0.1)
    assert model.policy.actor.features_extractor is model.policy.critic.features_extractor
    assert model.augment_images


def test_drq_averages_the_target_over_k_augmentations_and_the_loss_over_m() -> None:
    model = filled(make(DrQ, pixels=True, target_augmentations=2, q_augmentations=2))
    data = model.replay_buffer.sample(8)
    batch = model._encode_batch(data)
    th.manual_seed(5)
    target = model._soft_td_target(batch, data)
    # by hand: the batch's augmentation, then one more of o', each with its own a' ~ pi
    th.manual_seed(5)
    first = model._one_soft_td_target(batch.next_observations, batch.next_features, batch).q_values
    from sb3_hpg.common.augmentation import random_shift

    with th.no_grad():
        shifted = random_shift(data.next_observations, model.augmentation_pad)
        second = model._one_soft_td_target(shifted, model.policy.critic_target_features(shifted), batch).q_values
    assert th.allclose(target.q_values, (first + second) / 2)
    zero_grads(model)
    loss, _, _ = model._critic_loss(batch, data)
    loss.backward()
    assert grads_nonzero(model.policy.critic.features_extractor)
    model.learn(40, reset_num_timesteps=False)
    assert np.isfinite(model.last_train_logs["critic_loss"])


def test_drq_bad_input() -> None:
    assert make(DrQ, pixels=False).target_augmentations == 1  # states: nothing to augment
    with pytest.raises(ValueError, match="need augment_images"):
        make(DrQ, pixels=False, q_augmentations=2)
    with pytest.raises(ValueError, match="target_augmentations and q_augmentations must be 1"):
        make(HomomorphicSAC, pixels=True, target_augmentations=2)
    with pytest.raises(ValueError, match="target_augmentations and q_augmentations must be 1"):
        make(DBC, pixels=True, q_augmentations=2)
    with pytest.raises(ValueError, match="policy_delay must be an integer >= 1"):
        make(DrQ, pixels=True, policy_delay=0)
    with pytest.raises(ValueError, match="ent_coef"):
        make(DrQ, pixels=True, ent_coef="auto_-1")
    with pytest.raises(ValueError, match="separate_trunks"):
        make(DrQV2, pixels=False, policy_kwargs=dict(separate_trunks=True))
    with pytest.raises(ValueError, match="separate_trunks must be False"):
        make(HomomorphicTD3, pixels=True, policy_kwargs=dict(separate_trunks=True))


def test_drq_save_load_round_trip(tmp_path) -> None:
    model = make(DrQ, pixels=False, target_augmentations=1, q_augmentations=1, learning_starts=40)
    model.learn(100)
    model.save(tmp_path / "drq.zip")
    loaded = DrQ.load(tmp_path / "drq.zip", env=gym.make("Pendulum-v1"))
    assert_same_update(model, loaded)
    assert th.equal(model.log_ent_coef, loaded.log_ent_coef)
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps == 120


# ---------------------------------------------------------------------------- zoo


@pytest.mark.parametrize(
    ("algo", "env_id", "env_kwargs"),
    [
        ("drqv2", "DMC-cartpole-swingup-pixels-v0", ["max_episode_steps:10", "height:32", "width:32"]),
        ("drq", "DMC-cartpole-swingup-pixels-v0", ["max_episode_steps:10", "height:32", "width:32"]),
        ("drqv2", "MountainCar3D-v0", ["max_episode_steps:20"]),
        ("drq", "MountainCar3D-v0", ["max_episode_steps:20"]),
    ],
)
def test_zoo_train_and_enjoy(algo: str, env_id: str, env_kwargs: list[str], tmp_path) -> None:
    from sb3_hpg.zoo.cli import main

    tiny = ["learning_starts:10", "batch_size:8", "buffer_size:500"]
    args = ["train", "--algo", algo, "--env", env_id, "-f", str(tmp_path), "-n", "40", "--seed", "0"]
    args += ["--eval-freq", "20", "--eval-episodes", "1", "--log-interval", "1", "--env-kwargs", *env_kwargs]
    args += ["-params", *tiny]
    output = io.StringIO()
    with contextlib.redirect_stdout(output):
        assert main(args) == 0
    assert f"zoo_hyperparams/{algo}.yml" in output.getvalue()
    run = tmp_path / algo / f"{env_id}_1"
    assert (run / f"{env_id}.zip").is_file() and (run / "evaluations.npz").is_file()
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["enjoy", "--algo", algo, "--env", env_id, "-f", str(tmp_path), "-n", "15", "--no-render"]) == 0
