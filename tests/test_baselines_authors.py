"""
DBC, DeepMDP and SAC-AE with ``defaults="authors"`` (the authors' released agents, update for update; the reference
check is ``benchmarks/authors_reference_{dbc,deepmdp,sac_ae}.py``): the tables, the options' validation and saving,
and a pin of each authors update (rounded statistics of every parameter group after 20 updates of a tiny seeded
model, ``tests/data/baselines_authors_fingerprints.json``; robust to the CPU, sensitive to any algorithmic change).

Regenerate the pin after a deliberate change: ``python tests/test_baselines_authors.py --record``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch as th

from sb3_hpg import DBC, SACAE, DeepMDP

sys.path.insert(0, str(Path(__file__).resolve().parent))
from algo_helpers import assert_pin_close, pin_statistics
from toy_envs import PointImageEnv

PIN = Path(__file__).resolve().parent / "data" / "baselines_authors_fingerprints.json"
UPDATES = 20


def tiny(algo_class, pixels: bool, **kwargs):
    env = PointImageEnv(size=16, max_steps=20) if pixels else gym.make("Pendulum-v1")
    policy_kwargs = dict(net_arch=[32, 32], representation_net_arch=[32], **kwargs.pop("policy_kwargs", {}))
    if pixels:
        policy_kwargs["features_extractor_kwargs"] = dict(features_dim=16)
    return algo_class(
        "CnnPolicy" if pixels else "MlpPolicy",
        env,
        defaults=kwargs.pop("defaults", "authors"),
        learning_starts=40,
        batch_size=16,
        buffer_size=200,
        policy_kwargs=policy_kwargs,
        seed=0,
        device="cpu",
        **kwargs,
    )


CASES = {
    "dbc_pixels": (DBC, True),
    "dbc_states": (DBC, False),
    "deepmdp_pixels": (DeepMDP, True),
    "deepmdp_states": (DeepMDP, False),
    "sac_ae_pixels": (SACAE, True),
}


def fingerprint(case: str, **kwargs) -> dict[str, list[float]]:
    th.set_num_threads(1)
    algo_class, pixels = CASES[case]
    model = tiny(algo_class, pixels, **kwargs)
    model.learn(40 + UPDATES)
    assert model._n_updates == UPDATES
    return pin_statistics(model)


@pytest.mark.parametrize("case", list(CASES))
def test_authors_update_pinned(case):
    pinned = json.loads(PIN.read_text())[case]
    assert_pin_close(fingerprint(case), pinned)


@pytest.mark.parametrize(
    "case, flip",
    [
        ("dbc_pixels", dict(bisimulation_form="l1")),
        ("dbc_states", dict(model_targets="one_step")),
        ("deepmdp_pixels", dict(reconstruction_step="joint")),
        ("sac_ae_pixels", dict(critic_trains_encoder=True)),
    ],
)
def test_pin_detects_a_flipped_option(case, flip):
    pinned = json.loads(PIN.read_text())[case]
    flipped = fingerprint(case, **flip)  # outside pytest.raises: an error of the run is not a detection
    with pytest.raises(AssertionError):
        assert_pin_close(flipped, pinned)


def test_authors_tables():
    model = tiny(DBC, True)
    assert (model.bisimulation_form, model.bisimulation_transition_weight) == ("elementwise_smooth_l1", "discount")
    assert (model.model_targets, model.model_weight_decay, model.critic_loss_scale) == ("n_step", 1e-7, 1.0)
    assert (model.temperature_loss, model.ent_coef_betas, model.target_encoder) == ("alpha", (0.5, 0.999), False)
    assert model.target_actor is False  # their SAC family bootstraps from the online actor (dbc.py:179)
    assert model.policy.transition_sigma == "sigmoid" and model.policy.log_std_squash == "tanh"
    assert model.representation.optimizer.defaults["weight_decay"] == 1e-7
    deepmdp = tiny(DeepMDP, True)
    assert (deepmdp.reconstruction_coef, deepmdp.reconstruction_step, deepmdp.decoder_weight_decay) == (
        1.0,
        "separate",
        1e-7,
    )
    assert deepmdp.representation.decoder.optimizer.defaults["lr"] == deepmdp.lr_schedule(1)
    assert deepmdp.policy.representation.reward_input == "next_latent"
    states = tiny(DeepMDP, False)
    assert states.reconstruction_coef == 0.0  # their DeepMDP is pixel-only: no decoder on states
    sac_ae = tiny(SACAE, True)
    assert (sac_ae.reconstruction_step, sac_ae.critic_trains_encoder) == ("separate", False)
    assert sac_ae._critic_side_optimizers() == []
    # the package's defaults are unchanged
    paper = tiny(DBC, True, defaults="paper")
    assert (paper.bisimulation_form, paper.model_targets, paper.critic_loss_scale) == ("l1", "one_step", 0.5)
    # a given argument wins over the table
    assert tiny(DBC, True, bisimulation_form="l1").bisimulation_form == "l1"


def test_sac_ae_authors_critic_loss_does_not_reach_the_encoder():
    model = tiny(SACAE, True)
    model.learn(40)  # collect only
    batch = model._encode_batch(model.replay_buffer.sample(16))
    loss, _, _ = model._critic_loss(batch)
    loss.backward()
    assert all(p.grad is None for p in model.policy.critic.features_extractor.parameters())
    assert any(p.grad is not None for q in model.policy.critic.q_networks for p in q.parameters())


@pytest.mark.parametrize(
    "algo_class, pixels, kwargs, match",
    [
        (DBC, True, dict(bisimulation_form="l2"), "bisimulation_form"),
        (DBC, True, dict(bisimulation_transition_weight="gamma"), "bisimulation_transition_weight"),
        (DBC, False, dict(model_targets="two_step"), "model_targets"),
        (DBC, False, dict(model_weight_decay=-1.0), "model_weight_decay"),
        (DBC, False, dict(policy_kwargs=dict(transition_sigma="exp")), "transition_sigma"),
        (DeepMDP, False, dict(policy_kwargs=dict(reward_input="action")), "reward_input"),
        (DeepMDP, True, dict(reconstruction_step="later"), "reconstruction_step"),
        (DeepMDP, True, dict(decoder_weight_decay=-1.0), "decoder_weight_decay"),
        (SACAE, True, dict(reconstruction_step="later"), "reconstruction_step"),
        (SACAE, True, dict(critic_trains_encoder="no"), "critic_trains_encoder"),
        (DBC, True, dict(defaults="dbc"), "defaults"),
    ],
)
def test_options_validated(algo_class, pixels, kwargs, match):
    with pytest.raises(ValueError, match=match):
        tiny(algo_class, pixels, **kwargs)


@pytest.mark.parametrize("case", ["dbc_pixels", "deepmdp_pixels", "sac_ae_pixels"])
def test_authors_save_load(case, tmp_path):
    algo_class, pixels = CASES[case]
    model = tiny(algo_class, pixels)
    model.learn(42)
    model.save(tmp_path / "model.zip")
    loaded = algo_class.load(tmp_path / "model.zip", env=model.env)
    for name in ("model_targets", "bisimulation_form", "reconstruction_step", "critic_trains_encoder", "defaults"):
        assert getattr(loaded, name, None) == getattr(model, name, None)
    assert loaded.policy.state_dict().keys() == model.policy.state_dict().keys()
    for key, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[key]), key
    if case == "deepmdp_pixels":
        saved = model.representation.decoder.optimizer.state_dict()["state"]
        restored = loaded.representation.decoder.optimizer.state_dict()["state"]
        assert saved.keys() == restored.keys() and len(saved) > 0
    loaded.learn(2)


if __name__ == "__main__" and "--record" in sys.argv:
    PIN.parent.mkdir(parents=True, exist_ok=True)
    PIN.write_text(json.dumps({case: fingerprint(case) for case in CASES}, indent=1))
    print(f"wrote {PIN}")
