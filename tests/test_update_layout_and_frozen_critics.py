"""
Two speed-ups of the update that must change no result: image batches reach the encoder channels-last on the CPU
(``_in_convolution_layout``), and the critics' Q-networks are frozen while the actor losses are computed
(``_critics_frozen``); plus the o_{t+1} that DrQ does not read and so does not encode, and the reconstruction target's
noise draws, which must not depend on the batch's layout.
"""

import contextlib

import gymnasium as gym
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
    critics = [model.critic, *([model.abstract_critic] if getattr(model, "abstract_critic", None) else [])]
    return [p for critic in critics for q in critic.q_networks for p in q.parameters()]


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
    losses["actor_loss"].backward()
    assert all(p.grad is None for p in q_parameters(model))
    assert grads_nonzero(model.actor)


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
