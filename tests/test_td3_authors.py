"""
The TD3 family's authors' table and drop-in surface: ``HomomorphicTD3(defaults="authors")`` (the authors' released
deterministic DHPG, update for update; the reference check is ``benchmarks/authors_reference_hpg_td3.py``), its
options' validation and saving, a pin of the authors update (rounded statistics of every parameter group after 21
updates of a tiny seeded model, ``tests/data/td3_authors_fingerprints.json``: robust to the CPU, sensitive to any
algorithmic change), SB3 TD3's ``actor_target`` and the uniform warm-up.

Regenerate the pin after a deliberate change: ``python tests/test_td3_authors.py --record``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_hpg import DrQV2, HomomorphicTD3
from sb3_hpg.td3.algo import DEFAULT_TABLES

sys.path.insert(0, str(Path(__file__).resolve().parent))
from algo_helpers import assert_pin_close, pin_statistics
from toy_envs import PointImageEnv

PIN = Path(__file__).resolve().parent / "data" / "td3_authors_fingerprints.json"
UPDATES = 21  # odd: the authors' phase (actor and targets at updates 1, 3, ...) makes one more actor step
LEARNING_STARTS = 40


def tiny(pixels: bool, **kwargs) -> HomomorphicTD3:
    env = PointImageEnv(size=16, max_steps=20) if pixels else gym.make("Pendulum-v1")
    policy_kwargs = dict(net_arch=[32, 32], homomorphism_net_arch=[32, 32], abstract_state_dim=8, abstract_action_dim=4)
    policy_kwargs.update(kwargs.pop("policy_kwargs", {}))
    if pixels:
        policy_kwargs["features_extractor_kwargs"] = dict(features_dim=16)
    return HomomorphicTD3(
        "CnnPolicy" if pixels else "MlpPolicy",
        env,
        defaults=kwargs.pop("defaults", "authors"),
        learning_starts=LEARNING_STARTS,
        batch_size=16,
        buffer_size=200,
        policy_kwargs=policy_kwargs,
        seed=0,
        device="cpu",
        **kwargs,
    )


CASES = {
    "hpg_td3_states": dict(pixels=False),
    "hpg_td3_pixels": dict(pixels=True),
    "hpg_td3_pixels_aug": dict(pixels=True, augment_images=True),
    "hpg_td3_ablation_states": dict(pixels=False, abstract_side=False),
}


def fingerprint(case: str, **kwargs) -> dict[str, list[float]]:
    th.set_num_threads(1)
    model = tiny(**{**CASES[case], **kwargs})
    model.learn(LEARNING_STARTS + UPDATES)
    assert model._n_updates == UPDATES
    return pin_statistics(model)


@pytest.mark.parametrize("case", sorted(CASES))
def test_authors_update_pinned(case: str) -> None:
    pinned = json.loads(PIN.read_text())[case]
    assert_pin_close(fingerprint(case), pinned)


def test_action_space_target_noise_needs_the_joint_abstract_critic_step() -> None:
    with pytest.raises(ValueError, match="abstract_critic_update='joint'"):
        tiny(pixels=False, abstract_target_noise="action", abstract_critic_update="after")


@pytest.mark.parametrize(
    "flip",
    [  # (target_actor is below the pin's resolution in 20 updates at tau 0.01: tested directly below)
        dict(actor_loss_noise=True),
        dict(abstract_critic_update="joint"),
        dict(lax_distance="paper"),
        dict(model_targets="one_step"),
        dict(delayed_updates_at_first_step=False),
        dict(policy_kwargs=dict(transition_sigma="log_tanh")),
    ],
    ids=lambda flip: next(iter(flip)) if "policy_kwargs" not in flip else "transition_sigma",
)
def test_pin_detects_a_flipped_option(flip: dict) -> None:
    pinned = json.loads(PIN.read_text())["hpg_td3_states"]
    flipped = fingerprint("hpg_td3_states", **flip)  # outside pytest.raises: an error of the run is not a detection
    with pytest.raises(AssertionError):
        assert_pin_close(flipped, pinned)


def test_pin_detects_action_space_target_noise() -> None:
    """``abstract_target_noise="action"`` needs the joint abstract-critic step: against the authors' table with it."""
    abstract_noise = fingerprint("hpg_td3_states", abstract_critic_update="joint")
    action_noise = fingerprint("hpg_td3_states", abstract_critic_update="joint", abstract_target_noise="action")
    with pytest.raises(AssertionError):
        assert_pin_close(action_noise, abstract_noise)


def test_authors_table_is_the_released_agent() -> None:
    model = tiny(pixels=True)
    table = DEFAULT_TABLES["authors"]
    for name, value in table.items():
        if name in ("policy_kwargs", "buffer_size", "learning_starts", "batch_size"):  # tiny() sets these
            continue
        if name.startswith("exploration_noise_"):  # held by the action noise
            noise = model.action_noise
            held = {"initial": noise._initial_sigma[0], "final": noise._final_sigma[0], "steps": noise._schedule_steps}
            assert held[name.rpartition("_")[2]] == value, name
        else:
            assert getattr(model, name) == value, name
    policy = model.policy
    assert len(policy.critic.q_networks) == 1 and len(model.abstract_critic.q_networks) == 1  # their single critics
    assert policy.transition_sigma == "sigmoid" and policy.weight_init == "orthogonal"
    assert not model.augment_images and not model.target_encoder  # hpg.yaml: use_aug false; no target encoder
    # the paper's and the states tables keep their meaning
    assert HomomorphicTD3("CnnPolicy", PointImageEnv(size=16), buffer_size=50).abstract_critic_update == "joint"
    states = HomomorphicTD3("MlpPolicy", "Pendulum-v1", buffer_size=50)
    assert (states.target_actor, states.actor_loss_noise, states.lax_distance) == (False, True, "paper")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(abstract_target_noise="gaussian"), "abstract_target_noise must be one of"),
        (dict(abstract_critic_update="before"), "abstract_critic_update must be one of"),
        (dict(lax_distance="l2"), "lax_distance must be one of"),
        (dict(model_targets="two_step"), "model_targets must be one of"),
        (dict(lax_transition_weight="gamma"), "lax_transition_weight must be"),
        (dict(target_actor="yes"), "target_actor must be True or False"),
        (dict(uniform_warmup=1), "uniform_warmup must be True or False"),
        (dict(policy_kwargs=dict(transition_sigma="softplus")), "transition_sigma must be one of"),
        (dict(policy_kwargs=dict(weight_init="xavier")), "weight_init must be one of"),
        (dict(defaults="author"), "defaults must be one of"),
    ],
)
def test_options_validated(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        tiny(pixels=False, **kwargs)


def test_authors_save_load(tmp_path: Path) -> None:
    model = tiny(pixels=False)
    model.learn(LEARNING_STARTS + 6)
    model.save(tmp_path / "authors.zip")
    loaded = HomomorphicTD3.load(tmp_path / "authors.zip")
    for name in ("target_actor", "actor_loss_noise", "abstract_target_noise", "abstract_critic_update",
                 "lax_distance", "model_targets", "lax_transition_weight", "delayed_updates_at_first_step"):  # fmt: skip
        assert getattr(loaded, name) == getattr(model, name), name
    assert loaded.policy.transition_sigma == "sigmoid"
    saved, restored = model.policy.state_dict(), loaded.policy.state_dict()
    assert any(name.startswith("actor_target.") for name in saved)
    assert all(th.equal(saved[name], restored[name]) for name in saved)


# ---------------------------------------------------------------------------- SB3 TD3's actor_target


@pytest.mark.parametrize("algo_class", [DrQV2, HomomorphicTD3])
def test_actor_target_is_polyak_averaged_on_the_target_schedule(algo_class) -> None:
    model = algo_class("MlpPolicy", "Pendulum-v1", learning_starts=20, buffer_size=200, batch_size=16, seed=0,
                       target_update_interval=2, policy_kwargs=dict(net_arch=[16, 16]))  # fmt: skip
    policy = model.policy
    assert policy.actor_target is not None and not policy.actor_target.training
    for online, target in zip(policy.actor.parameters(), policy.actor_target.parameters(), strict=True):
        assert th.equal(online, target)
    model.learn(21)  # one gradient step: no target update yet (every 2)
    before = [p.detach().clone() for p in policy.actor_target.parameters()]
    model.learn(1, reset_num_timesteps=False)  # the second: Polyak with tau
    after = list(policy.actor_target.parameters())
    online = list(policy.actor.parameters())
    tau = model.tau
    for b, a, o in zip(before, after, online, strict=True):
        th.testing.assert_close(a, (1 - tau) * b + tau * o.detach())
    policy.set_training_mode(True)
    assert not policy.actor_target.training  # targets stay in eval mode, as SB3's


def test_actor_target_is_used_only_with_target_actor() -> None:
    def first_step_critic(**kwargs) -> th.Tensor:
        model = DrQV2("MlpPolicy", "Pendulum-v1", learning_starts=20, buffer_size=200, batch_size=16, seed=0,
                      policy_kwargs=dict(net_arch=[16, 16]), **kwargs)  # fmt: skip
        model.learn(20)
        with th.no_grad():  # make the target actor differ from the actor
            for p in model.policy.actor_target.parameters():
                p.add_(0.5)
        th.manual_seed(0)
        model.train(1, 16)
        return th.cat([p.detach().flatten() for p in model.policy.critic.parameters()])

    assert not th.equal(first_step_critic(), first_step_critic(target_actor=True))


def test_unused_target_actor_leaves_the_drqv2_update_as_it_was() -> None:
    # the target actor's weights never enter the DrQ-v2 update: perturbing them changes nothing else
    def run(perturb: bool) -> dict[str, th.Tensor]:
        model = DrQV2("MlpPolicy", "Pendulum-v1", learning_starts=20, buffer_size=200, batch_size=16, seed=0,
                      policy_kwargs=dict(net_arch=[16, 16]))  # fmt: skip
        if perturb:
            with th.no_grad():
                for p in model.policy.actor_target.parameters():
                    p.mul_(-3.0)
        model.learn(40)
        return {k: v for k, v in model.policy.state_dict().items() if not k.startswith("actor_target")}

    a, b = run(False), run(True)
    assert all(th.equal(a[k], b[k]) for k in a)


# ---------------------------------------------------------------------------- warm-up actions


def warmup_actions(algo_class, **kwargs) -> np.ndarray:
    model = algo_class("MlpPolicy", "Pendulum-v1", learning_starts=400, buffer_size=500, seed=0, **kwargs)
    model.learn(400)
    return model.replay_buffer.actions[:400].reshape(-1)


@pytest.mark.parametrize("algo_class, kwargs", [(DrQV2, {}), (HomomorphicTD3, dict(defaults="paper"))])
def test_warmup_is_uniform_where_the_table_follows_drqv2(algo_class, kwargs) -> None:
    actions = warmup_actions(algo_class, **kwargs)
    # uniform on [-1, 1]: no mass at the bounds (SB3 adds noise of SD ~1 and clips: ~45% at +-1)
    assert np.mean(np.abs(actions) > 0.999) < 0.01
    assert abs(np.mean(np.abs(actions)) - 0.5) < 0.05


def test_warmup_keeps_sb3s_noise_on_the_states_table() -> None:
    model_actions = warmup_actions(HomomorphicTD3, exploration_noise_initial=1.0)
    assert np.mean(np.abs(model_actions) > 0.999) > 0.3  # SB3 TD3's drop-in behaviour, noise added and clipped
    drqv2 = warmup_actions(DrQV2, uniform_warmup=False)
    assert np.mean(np.abs(drqv2) > 0.999) > 0.3


def test_uniform_warmup_still_advances_the_noise_schedule() -> None:
    model = DrQV2("MlpPolicy", "Pendulum-v1", learning_starts=100, buffer_size=200, exploration_noise_steps=200)
    model.learn(100)
    assert model.action_noise.n_calls == 100  # the warm-up steps count, as DrQ-v2's schedule(step)


if __name__ == "__main__" and "--record" in sys.argv:
    PIN.parent.mkdir(exist_ok=True)
    PIN.write_text(json.dumps({case: fingerprint(case) for case in CASES}, indent=1))
    print(f"wrote {PIN}")


@pytest.mark.parametrize("unclipped", [False, True])
def test_store_unclipped_actions_keeps_the_drawn_action_in_the_replay_only(unclipped: bool) -> None:
    """The env always receives the clipped action; the replay keeps mu(s) + noise as drawn only with the option."""
    env = gym.make("Pendulum-v1")  # action box [-2, 2]: the env's actions are unscaled, the replay's scaled
    seen: list[np.ndarray] = []
    step = env.unwrapped.step
    env.unwrapped.step = lambda action: (seen.append(np.asarray(action)), step(action))[1]
    model = HomomorphicTD3(
        "MlpPolicy",
        env,
        defaults="authors",
        store_unclipped_actions=unclipped,
        learning_starts=20,
        exploration_noise_initial=1.0,
        exploration_noise_final=1.0,
        batch_size=8,
        buffer_size=200,
        policy_kwargs=dict(net_arch=[16], homomorphism_net_arch=[16]),
        seed=0,
    )
    model.learn(120)
    stored = model.replay_buffer.actions[: model.replay_buffer.size()].reshape(-1)
    assert np.abs(np.concatenate(seen)).max() <= 2.0  # the env's actions inside its box either way
    assert np.abs(stored[:20]).max() <= 1.0  # uniform warm-up actions
    after = np.abs(stored[20:])
    if unclipped:
        assert after.max() > 1.0 and (after > 1.0).mean() > 0.1  # SD 1 noise: many components outside
    else:
        assert after.max() <= 1.0
