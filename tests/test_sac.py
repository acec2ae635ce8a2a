"""Behaviour of HomomorphicSAC: gradient routing, lifting reaching the acting policy, save/load, errors."""

import copy

import algo_helpers
import gymnasium as gym
import numpy as np
import pytest
import torch as th
from algo_helpers import DictObsEnv, FloatImageEnv, changed, filled, grads_nonzero, params, zero_grads
from toy_envs import PointImageEnv

import sb3_hpg.sac.algo
from sb3_hpg import HomomorphicSAC


def make_model(pixels: bool = True, **kwargs) -> HomomorphicSAC:
    """A small model; the separate pi_bar with the lifting loss unless told otherwise (most tests are about it)."""
    kwargs.setdefault("abstract_policy", "separate")
    if kwargs["abstract_policy"] == "separate":
        kwargs.setdefault("lifting_samples", 16)
    return algo_helpers.make_model(HomomorphicSAC, pixels, **kwargs)


def actor_head(policy) -> th.nn.Module:
    """The acting policy without the (critic-trained) shared encoder."""
    return th.nn.ModuleList([policy.actor.latent_pi, policy.actor.mu, policy.actor.log_std])


@pytest.fixture(scope="module")
def pixel_model() -> HomomorphicSAC:
    return filled(make_model(pixels=True))


def test_layout(pixel_model: HomomorphicSAC) -> None:
    policy = pixel_model.policy
    assert policy.actor.features_extractor is policy.critic.features_extractor
    assert policy.critic_target.features_extractor is not policy.critic.features_extractor
    assert policy.abstract_actor.action_space.shape == (2,)
    assert policy.abstract_actor.observation_space.shape == (8,)
    actor_optimised = {p for group in policy.actor.optimizer.param_groups for p in group["params"]}
    assert not actor_optimised & set(policy.critic.features_extractor.parameters())
    covered = set(pixel_model._target_parameters)
    for module in [policy.critic_target, policy.abstract_critic_target, policy.abstract_actor_target]:
        assert set(module.parameters()) <= covered


@pytest.mark.parametrize("detach", [False, True])
def test_critic_side_gradient_routing(pixel_model: HomomorphicSAC, detach: bool) -> None:
    model = copy.deepcopy(pixel_model)
    model.detach_abstract_critic_inputs = detach
    policy = model.policy
    hom = policy.homomorphism
    zero_grads(model)
    losses = model._critic_losses(model._sample_encoded_batch(16))
    losses.abstract_critic.backward()
    assert grads_nonzero(policy.abstract_critic)
    # the paper's form trains f, g and E by the abstract TD loss; the authors' detached form does not
    for module in [hom.state_encoder, hom.action_encoder, policy.critic.features_extractor]:
        assert grads_nonzero(module) is not detach
    for module in [
        hom.transition_model,
        hom.reward_model,
        th.nn.ModuleList(policy.critic.q_networks),
        actor_head(policy),
    ]:
        assert not grads_nonzero(module)
    assert not grads_nonzero(policy.abstract_actor)
    zero_grads(model)
    losses = model._critic_losses(model._sample_encoded_batch(16))
    losses.homomorphism.backward()
    for module in [
        hom.state_encoder,
        hom.action_encoder,
        hom.transition_model,
        hom.reward_model,
        policy.critic.features_extractor,
    ]:
        assert grads_nonzero(module)
    for module in [policy.abstract_critic, actor_head(policy), policy.abstract_actor]:
        assert not grads_nonzero(module)


def lifting_grads(model: HomomorphicSAC) -> tuple[bool, bool]:
    zero_grads(model)
    batch = model._sample_encoded_batch(16)
    states = batch.features.detach()
    abstract_states = model.homomorphism.encode_state(states).detach()
    model._lifting_loss(
        states, model.policy.actor_features(batch.observations, batch.features), abstract_states
    ).backward()
    # g is not trained by the lifting loss, and its weight gradients are not even computed
    assert all(p.grad is None for p in model.homomorphism.action_encoder.parameters())
    return grads_nonzero(actor_head(model.policy)), grads_nonzero(model.policy.abstract_actor)


def test_lifting_loss_reaches_both_policies_by_default(pixel_model: HomomorphicSAC) -> None:
    assert pixel_model.lift_to == "both"
    assert lifting_grads(pixel_model) == (True, True)
    one_sided = copy.deepcopy(pixel_model)
    one_sided.lift_to = "abstract"
    assert lifting_grads(one_sided) == (False, True)


@pytest.mark.parametrize("lift_to", ["both", "abstract"])
def test_actor_update_moves_the_acting_policy_through_lifting_only_when_asked(
    pixel_model: HomomorphicSAC, lift_to: str
) -> None:
    """With the SAC actor loss switched off, only the lifting loss can move the acting policy."""
    model = copy.deepcopy(pixel_model)
    model.lift_to = lift_to
    model.hpg_update = "hpg_only"
    policy = model.policy
    frozen = [
        policy.critic,
        policy.critic_target,
        policy.homomorphism,
        policy.abstract_critic,
        policy.abstract_actor_target,
    ]
    before = [params(m) for m in frozen]
    actor_before, abstract_before = params(policy.actor), params(policy.abstract_actor)
    model._update_actors(model._sample_encoded_batch(16), model._new_logs())
    assert changed(actor_before, policy.actor) == (lift_to == "both")
    assert changed(abstract_before, policy.abstract_actor)
    for b, module in zip(before, frozen, strict=True):
        assert not changed(b, module)


def test_lifted_and_abstract_moments_converge_on_a_fixed_batch(pixel_model: HomomorphicSAC) -> None:
    model = copy.deepcopy(pixel_model)
    model.lifting_samples = 256
    th.manual_seed(0)
    batch = model._sample_encoded_batch(16)
    states = batch.features.detach()
    abstract_states = model.homomorphism.encode_state(states).detach()
    actor_features = states
    optimizer = th.optim.Adam([*model.actor.parameters(), *model.abstract_actor.parameters()], lr=3e-3)

    def moments() -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        with th.no_grad():
            from sb3_hpg.sac.policies import actor_distribution_from_features, sample_squashed

            mean, log_std = actor_distribution_from_features(model.actor, actor_features)
            lifted = model.homomorphism.encode_action(
                states.expand(4096, *states.shape), sample_squashed(mean, log_std, 4096)
            )
            a_mean, a_log_std = actor_distribution_from_features(model.abstract_actor, abstract_states)
            abstract = sample_squashed(a_mean, a_log_std, 4096)
        return lifted.mean(0), lifted.std(0), abstract.mean(0), abstract.std(0)

    lm, ls, am, as_ = moments()
    initial = ((lm - am).pow(2) + (ls - as_).pow(2)).sum(1).mean().item()
    for _ in range(300):
        optimizer.zero_grad()
        model._lifting_loss(states, actor_features, abstract_states).backward()
        optimizer.step()
    lm, ls, am, as_ = moments()
    final = ((lm - am).pow(2) + (ls - as_).pow(2)).sum(1).mean().item()
    assert final < 0.1 * initial and final < 1e-2, (initial, final)


@pytest.mark.parametrize("pixels", [True, False])
def test_trains_and_logs(pixels: bool) -> None:
    model = make_model(pixels=pixels, learning_starts=50, abstract_ent_coef="auto")
    model.learn(300)
    logged = model.logger.name_to_value
    for key in [
        "train/critic_loss",
        "train/abstract_critic_loss",
        "train/actor_loss",
        "train/abstract_actor_loss",
        "train/lifting_loss",
        "train/lax_bisimulation_loss",
        "train/transition_loss",
        "train/reward_loss",
        "train/value_equivalence_error",
        "train/entropy",
        "train/abstract_entropy",
        "train/ent_coef",
        "train/abstract_ent_coef",
        "train/ent_coef_loss",
        "train/abstract_ent_coef_loss",
    ]:
        assert key in logged and np.isfinite(logged[key]), key


def test_action_collapse_smaller_abstract_action() -> None:
    """|A| = 2 -> |A_bar| = 1: g, pi_bar and Q_bar work in the collapsed abstract action space."""
    model = make_model(pixels=True, policy_kwargs=dict(abstract_action_dim=1), learning_starts=30)
    assert model.policy.homomorphism.abstract_action_dim == 1
    model.learn(80)
    assert np.isfinite(model.logger.name_to_value["train/lifting_loss"])


def test_targets_move_only_by_polyak() -> None:
    tau = 0.3
    model = filled(make_model(pixels=True, tau=tau, target_update_interval=2))
    target_before = [t.detach().clone() for t in model._target_parameters]
    model.train(gradient_steps=1, batch_size=16)
    assert all(th.equal(b, t) for b, t in zip(target_before, model._target_parameters, strict=True))
    model.train(gradient_steps=1, batch_size=16)
    for b, o, t in zip(target_before, model._online_parameters, model._target_parameters, strict=True):
        assert th.allclose(t, (1 - tau) * b + tau * o.detach(), atol=1e-6)


def test_zero_learning_rate_freezes_every_network() -> None:
    model = filled(make_model(pixels=True, tau=0.0, learning_rate=0.0, policy_delay=1, ent_coef_learning_rate=0.0))
    before = {name: p.detach().clone() for name, p in model.policy.named_parameters()}
    log_alpha = model.log_ent_coef.detach().clone()
    model.train(gradient_steps=3, batch_size=16)
    for name, p in model.policy.named_parameters():
        assert th.equal(before[name], p), name
    assert th.equal(log_alpha, model.log_ent_coef.detach())


def test_save_load_round_trip(tmp_path) -> None:
    model = make_model(pixels=True, learning_starts=40, abstract_ent_coef="auto_0.1")
    model.learn(120)
    observations = np.stack([model.env.observation_space.sample() for _ in range(5)])
    actions = model.predict(observations, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    loaded = HomomorphicSAC.load(tmp_path / "model.zip", env=PointImageEnv(size=16, max_steps=20))
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], actions)
    for (name, p), (_, lp) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items(), strict=True):
        assert th.equal(p, lp), name
    for attr in [
        "actor.optimizer",
        "critic.optimizer",
        "abstract_actor.optimizer",
        "homomorphism.optimizer",
        "abstract_critic.optimizer",
        "ent_coef_optimizer",
        "abstract_ent_coef_optimizer",
    ]:
        obj, loaded_obj = model, loaded
        for part in attr.split("."):
            obj, loaded_obj = getattr(obj, part), getattr(loaded_obj, part)
        assert str(obj.state_dict()) == str(loaded_obj.state_dict()), attr
    assert th.equal(model.log_ent_coef, loaded.log_ent_coef)
    assert th.equal(model.log_abstract_ent_coef, loaded.log_abstract_ent_coef)
    assert loaded.abstract_actor is loaded.policy.abstract_actor
    assert loaded.lift_to == "both" and loaded.lifting_samples == 16
    loaded.learn(40, reset_num_timesteps=False)
    no_env = HomomorphicSAC.load(tmp_path / "model.zip")  # inference without an env
    np.testing.assert_array_equal(no_env.predict(observations, deterministic=True)[0], actions)


def test_cnn_policy_defaults_just_work() -> None:
    model = HomomorphicSAC(
        "CnnPolicy", PointImageEnv(size=84, max_steps=10), buffer_size=100, learning_starts=20, batch_size=8
    )
    model.learn(24)
    assert model.policy.critic.features_extractor.features_dim == 50
    assert model._n_updates > 0


TABLE_ATTRIBUTES = ("learning_rate", "n_steps", "ent_coef", "ent_coef_learning_rate", "lifting_samples", "tau")
TABLE_ATTRIBUTES += ("target_update_interval", "policy_delay", "lift_to", "lifting_coef")


def table_of(model: HomomorphicSAC) -> dict:
    return {name: getattr(model, name) for name in TABLE_ATTRIBUTES}


def test_defaults_follow_the_observations_and_given_arguments_win(tmp_path) -> None:
    tables = sb3_hpg.sac.algo.DEFAULT_TABLES
    states = HomomorphicSAC("MlpPolicy", "Pendulum-v1", buffer_size=100)
    assert table_of(states) == tables["states"] and states.replay_buffer.n_steps == 1
    assert states.ent_coef_optimizer.param_groups[0]["lr"] == 3e-4  # None: the learning rate (SB3's SAC)
    pixels = HomomorphicSAC("CnnPolicy", PointImageEnv(size=16), buffer_size=100)
    assert table_of(pixels) == tables["paper"] and pixels.replay_buffer.n_steps == 3
    paper = HomomorphicSAC("MlpPolicy", "Pendulum-v1", buffer_size=100, defaults="paper")
    assert table_of(paper) == tables["paper"] and paper.ent_coef_optimizer.param_groups[0]["lr"] == 0.1
    mixed = HomomorphicSAC("MlpPolicy", "Pendulum-v1", buffer_size=100, learning_rate=1e-3, tau=0.02, n_steps=2)
    assert (mixed.learning_rate, mixed.tau, mixed.n_steps, mixed.lifting_samples) == (1e-3, 0.02, 2, 10)
    assert mixed.ent_coef_optimizer.param_groups[0]["lr"] == 1e-3
    states.save(tmp_path / "states.zip")
    assert table_of(HomomorphicSAC.load(tmp_path / "states.zip")) == tables["states"]
    paper.save(tmp_path / "paper.zip")  # load() with a state env: the saved values, not the env's table
    loaded = HomomorphicSAC.load(tmp_path / "paper.zip", env=gym.make("Pendulum-v1"))
    assert table_of(loaded) == tables["paper"] and loaded.defaults == "paper" and loaded.replay_buffer.n_steps == 3
    with pytest.raises(ValueError, match="defaults must be one of"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", defaults="pixels")


def test_bad_input_errors() -> None:
    with pytest.raises(ValueError, match="continuous"):
        HomomorphicSAC("MlpPolicy", "CartPole-v1")
    with pytest.raises(ValueError, match="Dict observation"):
        HomomorphicSAC("MlpPolicy", DictObsEnv())
    with pytest.raises(ValueError, match="uint8"):
        HomomorphicSAC("CnnPolicy", FloatImageEnv())
    with pytest.raises(ValueError, match="lift_to"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", lift_to="actual", abstract_policy="separate")
    with pytest.raises(ValueError, match="Inconsistent"):
        HomomorphicSAC(
            "MlpPolicy", "Pendulum-v1", lift_to="abstract", hpg_update="hpg_only", abstract_policy="separate"
        )
    with pytest.raises(ValueError, match="lifting_samples"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", lifting_samples=1, abstract_policy="separate")
    with pytest.raises(ValueError, match="abstract_ent_coef"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", abstract_ent_coef="auto_x", abstract_policy="separate")
    with pytest.raises(ValueError, match="gSDE"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", use_sde=True)
    with pytest.raises(ValueError, match="n_steps"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", n_steps=0)


def test_true_homomorphism_projections() -> None:
    """'DHPG + true (f, g)': fixed coordinate projections, only tau_bar and R_bar learned."""
    model = make_model(
        pixels=False, policy_kwargs=dict(true_homomorphism=dict(state_indices=[0, 2], action_indices=[0]))
    )
    hom = model.policy.homomorphism
    assert (hom.abstract_state_dim, hom.abstract_action_dim) == (2, 1)
    assert sum(p.numel() for p in hom.state_encoder.parameters()) == 0
    assert sum(p.numel() for p in hom.action_encoder.parameters()) == 0
    states, actions = th.randn(5, 3), th.rand(5, 1) * 2 - 1
    assert th.equal(hom.encode_state(states), states[:, [0, 2]])
    assert th.equal(hom.encode_action(states, actions), actions)
    model.learn(120)
    assert np.isfinite(model.logger.name_to_value["train/value_equivalence_error"])
    with pytest.raises(ValueError, match="out of range"):
        make_model(pixels=False, policy_kwargs=dict(true_homomorphism=dict(state_indices=[0, 7], action_indices=[0])))


# ---------------------------------------------------------------------- abstract_policy="pushforward"


@pytest.fixture(scope="module")
def pushforward_model() -> HomomorphicSAC:
    return filled(make_model(pixels=True, abstract_policy="pushforward"))


def test_pushforward_layout(pushforward_model: HomomorphicSAC) -> None:
    policy = pushforward_model.policy
    assert policy.abstract_policy == "pushforward"
    assert policy.abstract_actor is None and pushforward_model.abstract_actor is None
    covered = set(pushforward_model._target_parameters)
    for module in [policy.critic_target, policy.abstract_critic_target]:
        assert set(module.parameters()) <= covered
    assert pushforward_model._actor_optimizers() == [policy.actor.optimizer]


def test_pushforward_abstract_target_is_the_actual_target_mapped_through_h(pushforward_model: HomomorphicSAC) -> None:
    """Q_bar's soft target: a_bar' = g(s', a'), a' ~ pi_up(. | s'), with the acting policy's entropy bonus."""
    from sb3_hpg.sac.policies import actor_distribution_from_features

    model = pushforward_model
    batch = model._sample_encoded_batch(16)
    th.manual_seed(3)
    loss = model._critic_losses(batch).abstract_critic
    th.manual_seed(3)
    with th.no_grad():
        hom = model.homomorphism
        mean, log_std = actor_distribution_from_features(model.actor, batch.next_features)
        next_actions, next_log_prob = model.actor.action_dist.log_prob_from_params(mean, log_std)
        next_abstract_states = hom.encode_state(batch.next_features)
        next_q = th.cat(
            model.abstract_critic_target(next_abstract_states, hom.encode_action(batch.next_features, next_actions)),
            dim=1,
        ).min(dim=1, keepdim=True)[0]
        next_q = next_q - model._ent_coef() * next_log_prob.reshape(-1, 1)
        target = batch.rewards + (1 - batch.dones) * batch.discounts * next_q
        current = model.abstract_critic(
            hom.encode_state(batch.features), hom.encode_action(batch.features, batch.actions)
        )
        expected = 0.5 * sum(th.nn.functional.mse_loss(q, target) for q in current)
    assert th.allclose(loss.detach(), expected, rtol=1e-5), (loss, expected)


@pytest.mark.parametrize("hpg_update", ["sum", "hpg_only"])
def test_pushforward_hpg_reaches_the_acting_policy_only(pushforward_model: HomomorphicSAC, hpg_update: str) -> None:
    model = copy.deepcopy(pushforward_model)
    model.hpg_update = hpg_update
    policy = model.policy
    zero_grads(model)
    losses = model._actor_losses(model._sample_encoded_batch(16))
    assert "lifting_loss" not in losses and "abstract_actor_loss" not in losses
    losses["hpg_loss"].backward()
    assert grads_nonzero(actor_head(policy))
    frozen = [policy.critic, policy.critic_target, policy.homomorphism, policy.abstract_critic]
    before = [params(m) for m in frozen]
    actor_before = params(actor_head(policy))
    logs = model._new_logs()
    model._update_actors(model._sample_encoded_batch(16), logs)
    assert changed(actor_before, actor_head(policy))
    for b, module in zip(before, frozen, strict=True):
        assert not changed(b, module)
    assert np.isfinite(logs["hpg_loss"][0]) and "abstract_ent_coef" not in logs
    # hpg_only keeps the entropy term but not -Q: the loss stepped differs from "sum" by exactly -Q's mean
    batch = model._sample_encoded_batch(16)
    th.manual_seed(0)
    losses = model._actor_losses(batch)
    expected = (losses["actor_loss"] if hpg_update == "sum" else losses["_entropy_term"]) + losses["hpg_loss"]
    assert th.allclose(model._policy_loss(losses), expected)


def test_pushforward_trains_logs_and_round_trips(tmp_path) -> None:
    policy_kwargs = dict(algo_helpers.SMALL_MLP)
    model = make_model(pixels=False, abstract_policy="pushforward", learning_starts=40, diagnostics_interval=2)
    model.learn(120)
    logged = model.logger.name_to_value
    for key in ["train/hpg_loss", "train/actor_loss", "train/abstract_critic_loss", "train/value_equivalence_error"]:
        assert key in logged and np.isfinite(logged[key]), key
    assert "train/lifting_loss" not in logged and "abstract_policy_outside_image" not in model.last_train_logs
    observations = np.stack([model.observation_space.sample() for _ in range(5)])
    actions = model.predict(observations, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    # load with the very policy_kwargs the model was built with (SB3's test_save_load_large_model)
    loaded = HomomorphicSAC.load(tmp_path / "model.zip", env=model.get_env(), policy_kwargs=policy_kwargs)
    assert loaded.abstract_policy == "pushforward" and loaded.policy.abstract_actor is None
    assert loaded.policy_kwargs == policy_kwargs
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], actions)
    loaded.learn(40, reset_num_timesteps=False)


def test_pushforward_inconsistent_hyper_parameters() -> None:
    with pytest.raises(ValueError, match="abstract_policy must be"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", abstract_policy="lifted")
    with pytest.raises(ValueError, match="no lifting loss"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", abstract_policy="pushforward", lift_to="abstract")
    with pytest.raises(ValueError, match="abstract_ent_coef must stay 'shared'"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", abstract_policy="pushforward", abstract_ent_coef="auto")
    with pytest.raises(ValueError, match="Inconsistent abstract_policy"):
        HomomorphicSAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(abstract_policy="pushforward"))
