"""
Two speed-ups of the update that must change no result: image batches reach the encoder channels-last on the CPU
(``_in_convolution_layout``), and the critics' Q-networks are frozen while the actor losses are computed
(``_critics_frozen``); plus the o_{t+1} that DrQ does not read and so does not encode, and the reconstruction target's
noise draws, which must not depend on the batch's layout.
"""

import contextlib

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from algo_helpers import filled, grads_nonzero, make_model, zero_grads
from toy_envs import PointImageEnv

from sb3_hpg import DrQ, DrQV2, HomomorphicSAC, HomomorphicTD3
from sb3_hpg.common.decoders import reconstruction_target

ALGOS = [DrQV2, DrQ, HomomorphicTD3, HomomorphicSAC]


def small(algo, pixels: bool, **kwargs):
    """make_model's tiny model; DrQ and DrQV2 without the abstract side's policy arguments."""
    if algo in (HomomorphicTD3, HomomorphicSAC):
        return make_model(algo, pixels=pixels, **kwargs)
    policy_kwargs = dict(net_arch=[32, 32], **(dict(features_extractor_kwargs=dict(features_dim=16)) if pixels else {}))
    env = PointImageEnv(size=16, max_steps=20) if pixels else gym.make("Pendulum-v1")
    return algo(
        "CnnPolicy" if pixels else "MlpPolicy",
        env,
        n_steps=kwargs.pop("n_steps", 3),
        learning_starts=64,
        batch_size=16,
        buffer_size=500,
        policy_kwargs=policy_kwargs,
        seed=0,
        **kwargs,
    )


def q_parameters(model) -> list[th.nn.Parameter]:
    """The parameters frozen during the actor losses: the critics' Q-networks and DHPG's homomorphism (f, g, ...)."""
    critics = [model.critic, *([model.abstract_critic] if getattr(model, "abstract_critic", None) else [])]
    homomorphism = getattr(model, "homomorphism", None)
    extra = [] if homomorphism is None else list(homomorphism.parameters())
    return [p for critic in critics for q in critic.q_networks for p in q.parameters()] + extra


@pytest.mark.parametrize("algo", ALGOS, ids=lambda a: a.__name__)
def test_image_batches_reach_the_encoder_channels_last_with_the_same_features(algo) -> None:
    model = filled(small(algo, pixels=True))
    data = model._sample_batch(16)
    th.manual_seed(1)
    batch = model._encode_batch(data)
    model._in_convolution_layout = lambda images: images  # the NCHW path, same draws
    th.manual_seed(1)
    reference = model._encode_batch(data)
    for images in (batch.observations, batch.next_observations):
        assert images.is_contiguous(memory_format=th.channels_last)
    assert reference.observations.is_contiguous()
    assert th.equal(batch.observations, reference.observations)
    assert th.equal(batch.next_observations, reference.next_observations)
    th.testing.assert_close(batch.features, reference.features, rtol=1e-4, atol=1e-5)
    th.testing.assert_close(batch.next_features, reference.next_features, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("algo", ALGOS, ids=lambda a: a.__name__)
def test_actor_losses_give_the_critics_no_weight_gradient(algo) -> None:
    model = filled(small(algo, pixels=False))
    batch = model._encode_batch(model._sample_batch(16))
    zero_grads(model)
    with model._critics_frozen():
        assert not any(p.requires_grad for p in q_parameters(model))
        losses = model._actor_losses(batch)
    assert all(p.requires_grad for p in q_parameters(model))  # restored
    total = losses["actor_loss"] + sum(losses[key] for key in ("hpg_loss", "lifting_loss") if key in losses)
    total.backward()
    assert all(p.grad is None for p in q_parameters(model))
    assert grads_nonzero(model.actor)


def test_the_target_action_mean_is_computed_once_per_gradient_step() -> None:
    """HomomorphicTD3 (authors' table: the abstract target reads mu'(s') too): one target-actor pass per step, the
    cache dropped before the actor update, and the abstract side's logs computed from the values at hand."""
    model = filled(make_model(HomomorphicTD3, pixels=False, defaults="authors"))
    calls = []
    model.actor_target.mu.register_forward_hook(lambda *_: calls.append(1))
    model.train(gradient_steps=3, batch_size=16)
    assert len(calls) == 3
    assert model._next_mean_actions_cache is None and model._critic_step_q_values is None
    logs = model.logger.name_to_value
    assert "train/value_equivalence_error" in logs and np.isfinite(logs["train/value_equivalence_error"])


def test_the_acting_side_of_the_lifting_loss_builds_no_graph_when_only_pi_bar_learns() -> None:
    model = filled(make_model(HomomorphicSAC, pixels=False, defaults="authors", lifting_samples=4))
    assert model.lift_to == "abstract"
    batch = model._encode_batch(model._sample_batch(16))
    losses = model._actor_losses(batch)
    states = losses["_states"]
    with th.no_grad():
        abstract_states = model.homomorphism.encode_state(states)
    captured = []
    original = model.homomorphism.encode_action_samples

    def spy(states, actions, **kwargs):
        captured.append(original(states, actions, **kwargs))
        return captured[-1]

    model.homomorphism.encode_action_samples = spy
    features = losses["_actor_features"]
    mean_error, std_error, _ = model._lifting_loss_terms(states, features, abstract_states, batch.observations)
    assert len(captured) == 1 and not captured[0].requires_grad  # g over the K acting samples: no graph
    assert mean_error.requires_grad and std_error.requires_grad  # pi_bar's side still learns
    (mean_error.mean() + std_error.mean()).backward()
    assert grads_nonzero(model.abstract_actor)


@pytest.mark.parametrize("algo", [HomomorphicTD3, HomomorphicSAC], ids=lambda a: a.__name__)
def test_freezing_the_critics_changes_no_result(algo) -> None:
    frozen = make_model(algo, pixels=False)
    frozen.learn(100)  # built and trained in turn: each seeds the global generators when built
    plain = make_model(algo, pixels=False)
    plain._critics_frozen = contextlib.nullcontext
    plain.learn(100)
    a, b = frozen.policy.state_dict(), plain.policy.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)


def test_drq_does_not_encode_the_unread_one_step_observation() -> None:
    drq = filled(small(DrQ, pixels=True, n_steps=3))
    assert drq._encode_batch(drq._sample_batch(16)).one_step_next_features is None
    dhpg = filled(make_model(HomomorphicSAC, pixels=True, n_steps=3, model_targets="one_step"))
    assert dhpg._encode_batch(dhpg._sample_batch(16)).one_step_next_features is not None


def test_reconstruction_target_draws_do_not_depend_on_the_layout() -> None:
    observations = th.randint(0, 256, (4, 9, 8, 8), dtype=th.uint8)
    th.manual_seed(0)
    nchw = reconstruction_target(observations, 5)
    th.manual_seed(0)
    nhwc = reconstruction_target(observations.contiguous(memory_format=th.channels_last), 5)
    assert th.equal(nchw, nhwc)
