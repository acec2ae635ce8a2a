"""Behaviour of HomomorphicTD3: gradient routing, targets, HPG variants, save/load, SB3 conventions, errors."""

import copy

import algo_helpers
import gymnasium as gym
import numpy as np
import pytest
import torch as th
from algo_helpers import SMALL_MLP, DictObsEnv, FloatImageEnv, changed, filled, grads_nonzero, params, zero_grads
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from toy_envs import PointImageEnv

import sb3_hpg.td3.algo
from sb3_hpg import HomomorphicTD3
from sb3_hpg.common.noise import LinearNormalActionNoise


def make_model(pixels: bool = True, **kwargs) -> HomomorphicTD3:
    return algo_helpers.make_model(HomomorphicTD3, pixels, **kwargs)


@pytest.fixture(scope="module")
def pixel_model() -> HomomorphicTD3:
    return filled(make_model(pixels=True))


def test_shared_encoder_layout(pixel_model: HomomorphicTD3) -> None:
    policy = pixel_model.policy
    encoder = policy.critic.features_extractor
    assert policy.actor.features_extractor is encoder
    # SB3 TD3's target actor exists (on the target encoder); the target action comes from it only with target_actor
    assert policy.actor_target.features_extractor is policy.critic_target.features_extractor
    assert not pixel_model.target_actor
    assert policy.critic_target.features_extractor is not encoder
    actor_optimised = {p for group in policy.actor.optimizer.param_groups for p in group["params"]}
    critic_optimised = {p for group in policy.critic.optimizer.param_groups for p in group["params"]}
    assert not actor_optimised & set(encoder.parameters()), "the actor must not step the critic-trained encoder"
    assert set(encoder.parameters()) <= critic_optimised
    # each parameter once in the Polyak lists (a shared encoder is not averaged twice)
    assert len(pixel_model._online_parameters) == len(set(pixel_model._online_parameters))


def test_abstract_critic_loss_trains_q_bar_f_g_and_the_encoder_by_default(pixel_model: HomomorphicTD3) -> None:
    """The paper's L_abstract_critic(psi_bar, phi, eta): the abstract TD gradient reaches f, g and E too."""
    assert pixel_model.detach_abstract_critic_inputs is False
    zero_grads(pixel_model)
    losses = pixel_model._critic_losses(pixel_model._sample_encoded_batch(16))
    losses.abstract_critic.backward()
    policy = pixel_model.policy
    hom = policy.homomorphism
    for module in [policy.abstract_critic, hom.state_encoder, hom.action_encoder, policy.critic.features_extractor]:
        assert grads_nonzero(module)
    for module in [hom.transition_model, hom.reward_model, th.nn.ModuleList(policy.critic.q_networks), policy.actor.mu]:
        assert not grads_nonzero(module)


def test_detached_abstract_critic_reaches_only_the_abstract_critic(pixel_model: HomomorphicTD3) -> None:
    """The authors' form (detach_abstract_critic_inputs=True): Q_bar alone learns from its TD loss."""
    model = copy.deepcopy(pixel_model)
    model.detach_abstract_critic_inputs = True
    zero_grads(model)
    losses = model._critic_losses(model._sample_encoded_batch(16))
    losses.abstract_critic.backward()
    policy = model.policy
    assert grads_nonzero(policy.abstract_critic)
    for module in [policy.critic.features_extractor, policy.homomorphism, policy.critic, policy.actor]:
        assert not grads_nonzero(module)


def test_homomorphism_loss_moves_f_g_models_and_encoder(pixel_model: HomomorphicTD3) -> None:
    zero_grads(pixel_model)
    losses = pixel_model._critic_losses(pixel_model._sample_encoded_batch(16))
    losses.homomorphism.backward()
    hom = pixel_model.policy.homomorphism
    for module in [hom.state_encoder, hom.action_encoder, hom.transition_model, hom.reward_model]:
        assert grads_nonzero(module)
    assert grads_nonzero(pixel_model.policy.critic.features_extractor)
    assert not grads_nonzero(pixel_model.policy.abstract_critic)
    assert not grads_nonzero(pixel_model.policy.actor.mu)
    # each part of L_h separately: the lax loss trains f (and E) only, g learns from the models' terms
    zero_grads(pixel_model)
    losses = pixel_model._critic_losses(pixel_model._sample_encoded_batch(16))
    losses.homomorphism_parts.lax_bisimulation.backward()
    assert grads_nonzero(hom.state_encoder) and grads_nonzero(pixel_model.policy.critic.features_extractor)
    assert not grads_nonzero(hom.action_encoder) and not grads_nonzero(hom.transition_model)


def test_critic_loss_trains_the_encoder(pixel_model: HomomorphicTD3) -> None:
    zero_grads(pixel_model)
    losses = pixel_model._critic_losses(pixel_model._sample_encoded_batch(16))
    losses.critic.backward()
    assert grads_nonzero(pixel_model.policy.critic.features_extractor)
    assert not grads_nonzero(pixel_model.policy.homomorphism)


def test_actor_update_leaves_encoder_and_critics_unchanged(pixel_model: HomomorphicTD3) -> None:
    policy = pixel_model.policy
    frozen = [policy.critic, policy.critic_target, policy.homomorphism, policy.abstract_critic]
    before = [params(m) for m in frozen]
    actor_before = params(policy.actor.mu)
    batch = pixel_model._sample_encoded_batch(16)
    pixel_model._update_actor(batch, pixel_model._new_logs())
    assert changed(actor_before, policy.actor.mu)
    for b, module in zip(before, frozen, strict=True):
        assert not changed(b, module)


@pytest.mark.parametrize("hpg_update", ["sum", "hpg_only"])
def test_hpg_term_changes_the_actor_gradient(pixel_model: HomomorphicTD3, hpg_update: str) -> None:
    th.manual_seed(0)
    batch = pixel_model._sample_encoded_batch(16)
    actor = pixel_model.policy.actor.mu

    def actor_grad(which: str) -> th.Tensor:
        zero_grads(pixel_model)
        th.manual_seed(1)  # the same actor-loss action noise in every call
        losses = pixel_model._actor_losses(batch)
        dpg, hpg = losses["actor_loss"], losses["hpg_loss"]
        {"dpg": dpg, "hpg": hpg, "sum": dpg + hpg}[which].backward()
        return th.cat([p.grad.flatten() for p in actor.parameters()])

    dpg_grad, hpg_grad, sum_grad = actor_grad("dpg"), actor_grad("hpg"), actor_grad("sum")
    assert hpg_grad.abs().sum() > 0
    assert not th.allclose(dpg_grad, sum_grad)
    assert th.allclose(sum_grad, dpg_grad + hpg_grad, atol=1e-6)

    # the update applied by _update_actor follows the chosen variant
    model = copy.deepcopy(pixel_model)
    model.hpg_update = hpg_update
    start = params(model.policy.actor.mu)
    model.policy.actor.optimizer = th.optim.SGD(model.policy.actor_parameters(), lr=1.0)
    th.manual_seed(1)
    model._update_actor(batch, model._new_logs())
    expected = sum_grad if hpg_update == "sum" else hpg_grad
    step = th.cat([(s - p.detach()).flatten() for s, p in zip(start, model.policy.actor.mu.parameters(), strict=True)])
    assert th.allclose(step, expected, atol=1e-5)


def test_independent_variant_takes_two_actor_steps(pixel_model: HomomorphicTD3) -> None:
    model = copy.deepcopy(pixel_model)
    model.hpg_update = "independent"
    calls = []
    original_step = model.policy.actor.optimizer.step
    model.policy.actor.optimizer.step = lambda *a, **k: (calls.append(1), original_step(*a, **k))  # type: ignore[method-assign]
    model._update_actor(model._sample_encoded_batch(16), model._new_logs())
    assert len(calls) == 2


@pytest.mark.parametrize("pixels", [True, False])
def test_targets_move_only_by_polyak(pixels: bool) -> None:
    tau = 0.3
    model = filled(make_model(pixels=pixels, tau=tau, policy_delay=2))
    online, target = model._online_parameters, model._target_parameters
    target_before = [t.detach().clone() for t in target]
    model.train(gradient_steps=1, batch_size=16)  # _n_updates = 1: no target update yet
    assert all(th.equal(b, t) for b, t in zip(target_before, target, strict=True))
    model.train(gradient_steps=1, batch_size=16)  # second update: Polyak with the new online weights
    for b, o, t in zip(target_before, online, target, strict=True):
        assert th.allclose(t, (1 - tau) * b + tau * o.detach(), atol=1e-6)
    # every target network is covered, the target encoder included
    policy = model.policy
    covered = set(target)
    for module in [policy.critic_target, policy.abstract_critic_target]:
        assert set(module.parameters()) <= covered


def test_tau_zero_and_zero_learning_rate_freeze_networks() -> None:
    model = filled(make_model(pixels=True, tau=0.0, learning_rate=0.0, policy_delay=1))
    policy = model.policy
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    model.train(gradient_steps=3, batch_size=16)
    for name, p in policy.named_parameters():
        assert th.equal(before[name], p), name


def test_every_optimiser_follows_the_lr_schedule() -> None:
    model = filled(make_model(pixels=False, learning_rate=lambda progress: 1e-3 * progress))
    model.train(gradient_steps=1, batch_size=16)
    optimizers = [
        model.actor.optimizer,
        model.critic.optimizer,
        model.policy.homomorphism.optimizer,
        model.policy.abstract_critic.optimizer,
    ]
    lrs = {group["lr"] for opt in optimizers for group in opt.param_groups}
    assert len(lrs) == 1 and lrs.pop() < 1e-3


def test_own_actor_encoder_is_trained_by_the_actor_loss() -> None:
    model = filled(make_model(pixels=True, policy_kwargs=dict(share_features_extractor=False)))
    policy = model.policy
    assert policy.actor.features_extractor is not policy.critic.features_extractor
    actor_encoder, critic_encoder = params(policy.actor.features_extractor), params(policy.critic.features_extractor)
    model._update_actor(model._sample_encoded_batch(16), model._new_logs())
    assert changed(actor_encoder, policy.actor.features_extractor)
    assert not changed(critic_encoder, policy.critic.features_extractor)


def test_single_critic_shares_the_q_networks() -> None:
    model = make_model(pixels=True, single_critic=True, policy_kwargs=dict(abstract_state_dim=16))
    policy = model.policy
    assert policy.abstract_critic.q_networks[0] is policy.critic.q_networks[0]
    assert policy.abstract_critic_target.q_networks[0] is policy.critic_target.q_networks[0]
    model.learn(120)
    assert "train/value_equivalence_error" in model.logger.name_to_value
    with pytest.raises(ValueError, match="single_critic"):
        make_model(pixels=True, single_critic=True)  # abstract_state_dim 8 != 16 features


@pytest.mark.parametrize("pixels", [True, False])
def test_trains_and_logs_the_homomorphism(pixels: bool) -> None:
    model = make_model(pixels=pixels, learning_starts=50)
    model.learn(300)
    logged = model.logger.name_to_value
    for key in [
        "train/critic_loss",
        "train/abstract_critic_loss",
        "train/actor_loss",
        "train/dpg_loss",
        "train/hpg_loss",
        "train/lax_bisimulation_loss",
        "train/transition_loss",
        "train/reward_loss",
        "train/value_equivalence_error",
        "train/exploration_noise_std",
    ]:
        assert key in logged and np.isfinite(logged[key]), key
    assert model._n_updates == 300 - 50


def test_save_load_round_trip(tmp_path) -> None:
    model = make_model(pixels=True, learning_starts=40)
    model.learn(120)
    observations = np.stack([model.env.observation_space.sample() for _ in range(5)])
    actions = model.predict(observations, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    loaded = HomomorphicTD3.load(tmp_path / "model.zip", env=PointImageEnv(size=16, max_steps=20))
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], actions)
    for (name, p), (loaded_name, lp) in zip(
        model.policy.state_dict().items(), loaded.policy.state_dict().items(), strict=True
    ):
        assert name == loaded_name and th.equal(p, lp), name
    for attr in ["actor.optimizer", "critic.optimizer", "homomorphism.optimizer", "abstract_critic.optimizer"]:
        obj, loaded_obj = model, loaded
        for part in attr.split("."):
            obj, loaded_obj = getattr(obj, part), getattr(loaded_obj, part)
        assert str(obj.state_dict()["state"]) == str(loaded_obj.state_dict()["state"]), attr
    # aliases point at the loaded policy's modules, and the exploration schedule continues
    assert loaded.homomorphism is loaded.policy.homomorphism
    assert loaded.action_noise.n_calls == model.action_noise.n_calls > 0
    assert loaded.hpg_update == model.hpg_update and loaded.n_steps == model.n_steps
    loaded.learn(40, reset_num_timesteps=False)
    assert loaded.num_timesteps == 160
    # without an env (inference), as rl-zoo3's enjoy does
    no_env = HomomorphicTD3.load(tmp_path / "model.zip")
    np.testing.assert_array_equal(no_env.predict(observations, deterministic=True)[0], actions)


def test_seeding_is_reproducible() -> None:
    runs = []
    for _ in range(2):
        model = make_model(pixels=False, learning_starts=30)
        model.learn(80)
        runs.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert th.equal(runs[0], runs[1])


def test_sb3_conventions_set_env_callbacks_progress_bar_vec_env() -> None:
    model = make_model(pixels=False, learning_starts=30)

    class Count(BaseCallback):
        calls = 0

        def _on_step(self) -> bool:
            Count.calls += 1
            return True

    model.learn(60, callback=Count(), progress_bar=True)
    assert Count.calls == 60
    model.set_env(make_vec_env("Pendulum-v1", n_envs=1, seed=1))
    model.learn(60, reset_num_timesteps=False)
    assert model.num_timesteps == 120
    action, _ = model.predict(model.env.observation_space.sample(), deterministic=True)
    assert action.shape == (1,)
    # several parallel envs
    vec_model = HomomorphicTD3(
        "MlpPolicy",
        make_vec_env("Pendulum-v1", n_envs=2, seed=1),
        learning_starts=20,
        batch_size=16,
        buffer_size=200,
        policy_kwargs=SMALL_MLP,
        seed=0,
    )
    vec_model.learn(80)
    assert vec_model.num_timesteps == 80 and vec_model._n_updates > 0


def test_paper_exploration_noise_is_the_linear_schedule() -> None:
    model = make_model(pixels=False, exploration_noise_steps=100, defaults="paper")
    assert isinstance(model.action_noise, LinearNormalActionNoise)
    assert model.action_noise.sigma == pytest.approx(1.0)
    for _ in range(50):
        model.action_noise()
    assert model.action_noise.sigma == pytest.approx(0.55)
    for _ in range(100):
        model.action_noise()
    assert model.action_noise.sigma == pytest.approx(0.1)


TABLE_ATTRIBUTES = (
    "learning_rate", "n_steps", "tau", "target_policy_noise", "target_noise_clip", "target_encoder", "uniform_warmup"
)  # fmt: skip


def table_of(model: HomomorphicTD3) -> dict:
    """The table values as the model holds them (the exploration SDs through its action noise)."""
    noise = model.action_noise
    return {
        **{name: getattr(model, name) for name in TABLE_ATTRIBUTES},
        "exploration_noise_initial": float(noise._initial_sigma[0]),
        "exploration_noise_final": float(noise._final_sigma[0]),
    }


def test_defaults_follow_the_observations_and_given_arguments_win(tmp_path) -> None:
    tables = sb3_hpg.td3.algo.DEFAULT_TABLES
    states = HomomorphicTD3("MlpPolicy", "Pendulum-v1", buffer_size=100)
    assert table_of(states) == tables["states"] and states.replay_buffer.n_steps == 1
    assert states.action_noise.sigma == pytest.approx(0.1)  # constant: SB3's docs' N(0, 0.1)
    assert states.actor.optimizer.param_groups[0]["lr"] == 1e-3 == states.critic.optimizer.param_groups[0]["lr"]
    pixels = HomomorphicTD3("CnnPolicy", PointImageEnv(size=16), buffer_size=100)
    assert table_of(pixels) == tables["paper"] and pixels.replay_buffer.n_steps == 3
    paper = HomomorphicTD3("MlpPolicy", "Pendulum-v1", buffer_size=100, defaults="paper")
    assert table_of(paper) == tables["paper"] and paper.action_noise.sigma == pytest.approx(1.0)
    # given arguments win, None included (target_policy_noise=None: the exploration SD, on the states table too)
    mixed = HomomorphicTD3("MlpPolicy", "Pendulum-v1", buffer_size=100, learning_rate=3e-4, n_steps=2,
                           target_policy_noise=None, exploration_noise_initial=0.5)  # fmt: skip
    assert (mixed.learning_rate, mixed.n_steps, mixed.tau, mixed.target_policy_noise) == (3e-4, 2, 0.005, None)
    assert mixed.action_noise.sigma == pytest.approx(0.5) and mixed.target_noise_clip == 0.5
    for (algo_class, kwargs), table in [
        ((HomomorphicTD3, {}), "states"),
        ((HomomorphicTD3, {"defaults": "paper"}), "paper"),
    ]:
        model = algo_class("MlpPolicy", "Pendulum-v1", buffer_size=100, **kwargs)
        model.save(tmp_path / f"{table}.zip")  # load() with or without a state env: the saved values
        assert table_of(HomomorphicTD3.load(tmp_path / f"{table}.zip")) == tables[table]
        loaded = HomomorphicTD3.load(tmp_path / f"{table}.zip", env=gym.make("Pendulum-v1"))
        assert table_of(loaded) == tables[table] and loaded.replay_buffer.n_steps == tables[table]["n_steps"]
    with pytest.raises(ValueError, match="defaults must be one of"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", defaults="pixels")


def test_states_table_is_sb3_td3s_settings() -> None:
    """The "states" table is SB3 TD3's own hyper-parameters (the ones it is compared with)."""
    table = sb3_hpg.td3.algo.DEFAULT_TABLES["states"]
    td3 = TD3("MlpPolicy", "Pendulum-v1", buffer_size=100)
    assert (td3.learning_rate, td3.tau, td3.target_policy_noise, td3.target_noise_clip) == (
        table["learning_rate"], table["tau"], table["target_policy_noise"], table["target_noise_clip"]
    )  # fmt: skip
    assert table["n_steps"] == 1 and table["exploration_noise_initial"] == table["exploration_noise_final"] == 0.1


def test_same_encoder_class_runs_in_plain_td3() -> None:
    from sb3_hpg.common.torch_layers import DrQv2Encoder

    model = TD3(
        "CnnPolicy", PointImageEnv(size=16), policy_kwargs=dict(features_extractor_class=DrQv2Encoder), buffer_size=100
    )
    model.learn(10)


def test_bad_input_errors() -> None:
    with pytest.raises(ValueError, match=r"continuous \(Box\) action space"):
        HomomorphicTD3("MlpPolicy", "CartPole-v1")
    with pytest.raises(ValueError, match="Dict observation"):
        HomomorphicTD3("MlpPolicy", DictObsEnv())
    with pytest.raises(ValueError, match="uint8"):
        HomomorphicTD3("CnnPolicy", FloatImageEnv())
    with pytest.raises(ValueError, match="n_steps"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", n_steps=0)
    with pytest.raises(ValueError, match="hpg_update"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", hpg_update="both")
    with pytest.raises(ValueError, match="Inconsistent n_steps"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", n_steps=3, replay_buffer_kwargs=dict(n_steps=2))
    with pytest.raises(ValueError, match="1-step and the n-step"):
        from stable_baselines3.common.buffers import ReplayBuffer

        HomomorphicTD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=ReplayBuffer)
    with pytest.raises(ValueError, match="augment_images"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", augment_images=True)
    with pytest.raises(ValueError, match="batch_size"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", batch_size=1)
    with pytest.raises(ValueError, match="abstract_action_dim"):
        HomomorphicTD3("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(abstract_action_dim=0))
