"""The SAC family's ``defaults="authors"``: DrQ (the authors' agents/sac.py) and HomomorphicSAC (agents/stochastic_hpg.py)."""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from algo_helpers import assert_pin_close, make_model, pin_statistics
from toy_envs import PointImageEnv

from sb3_hpg import DrQ, HomomorphicSAC
from sb3_hpg.drq.algo import DEFAULT_TABLES as DRQ_TABLES
from sb3_hpg.drq.policies import squash_log_std
from sb3_hpg.sac.algo import DEFAULT_TABLES as HSAC_TABLES

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

#: pins of the authors' updates (benchmarks/update_fingerprint.py's cases, 200 env steps, one torch thread): rounded
#: statistics of every parameter group (``tests/data/sac_authors_fingerprints.json``: robust to the CPU's float
#: rounding, sensitive to any algorithmic change). The reference check (benchmarks/check_authors_reference.py) needs
#: the authors' checkout, which CI cannot fetch: a change of these updates must be a decision, re-checked against the
#: reference and re-pinned (``python tests/test_sac_authors.py --record``)
PIN_FILE = Path(__file__).resolve().parent / "data" / "sac_authors_fingerprints.json"
PINNED = ("drq_authors_mlp", "hsac_authors_mlp", "hsac_authors_cnn_aug")
#: env steps of a pinned run: 24 updates after the 64 warm-up steps, as the TD3 and baseline pins (~20). After 136
#: updates the augmented pixel case's trajectory had diverged with the convolutions' float summation order (oneDNN's
#: SSE4.1 against AVX2 kernels, ``ONEDNN_MAX_CPU_ISA``; NCHW against channels-last): its encoder's weight sum moved by
#: 0.8%, beyond the pin's 1e-3. At 24 updates it stays within the pin under every one of these orders.
PIN_STEPS = 64 + 24


def pinned_run(case: str, **kwargs) -> dict[str, list[float]]:
    import update_fingerprint

    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        model = update_fingerprint.CASES[case]()
        for name, value in kwargs.items():  # a flipped option (attributes the update reads at each step)
            setattr(model, name, value)
        model.learn(PIN_STEPS)
        return pin_statistics(model)
    finally:
        th.set_num_threads(threads)


def small_drq(**kwargs):
    kwargs = {"learning_starts": 64, "batch_size": 16, "buffer_size": 500, "seed": 0, **kwargs}
    policy_kwargs = {"net_arch": [32, 32], **kwargs.pop("policy_kwargs", {})}
    return DrQ("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs=policy_kwargs, **kwargs)


def test_drq_tables() -> None:
    default = small_drq()
    assert (default.learning_rate, default.batch_size, default.n_steps, default.critic_loss_scale) == (1e-3, 16, 1, 0.5)
    assert default.temperature_loss == "log_alpha" and default.target_encoder and not default.target_actor
    assert default.actor_target is None and default.policy.log_std_squash == "clamp"
    assert default.ent_coef_optimizer.defaults["betas"] == (0.9, 0.999)
    authors = small_drq(defaults="authors")
    table = DRQ_TABLES["authors"]
    assert authors.learning_rate == table["learning_rate"] and authors.n_steps == 3
    assert authors.critic_loss_scale == 1.0 and authors.temperature_loss == "alpha" and not authors.target_encoder
    assert authors.ent_coef_optimizer.defaults["betas"] == (0.5, 0.999)
    assert authors.ent_coef_optimizer.param_groups[0]["lr"] == pytest.approx(0.1)
    assert float(authors.log_ent_coef.detach().exp()) == pytest.approx(0.01)
    policy = authors.policy
    assert (policy.log_std_squash, policy.log_std_bounds, policy.weight_init) == ("tanh", (-10.0, 2.0), "orthogonal")
    assert policy.net_arch == [32, 32]  # the user's policy_kwargs win over the table's
    assert authors.augment_images is False
    assert authors.delayed_updates_at_first_step and policy.joint_orthogonal_head
    assert not default.delayed_updates_at_first_step and not default.policy.joint_orthogonal_head
    # a given argument wins over the table
    assert small_drq(defaults="authors", critic_loss_scale=0.5, target_actor=True).actor_target is not None
    assert not small_drq(defaults="authors", delayed_updates_at_first_step=False).delayed_updates_at_first_step


def test_delayed_updates_at_first_step_steps_the_temperature_at_the_first_update() -> None:
    """The authors' phase (their first update at step 2000, ``step % 2 == 0``): actor, alpha and target at update 1."""
    for first, stepped in ((True, [1, 3, 5]), (False, [2, 4, 6])):
        model = small_drq(defaults="authors", delayed_updates_at_first_step=first, learning_starts=64)
        model.learn(64)
        seen = []
        for update in range(1, 7):
            before = model.log_ent_coef.detach().clone(), model.policy.critic_target.qf0[0].weight.detach().clone()
            model.train(gradient_steps=1, batch_size=16)
            assert model._n_updates == update
            moved = not th.equal(before[0], model.log_ent_coef.detach())
            assert moved == (not th.equal(before[1], model.policy.critic_target.qf0[0].weight))  # target alike
            if moved:
                seen.append(update)
        assert seen == stepped, (first, seen)


class ThreeActionsEnv(gym.Env):
    """5-d states, 3-d actions (the heads' structure needs |A| > 1); never stepped."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(5, np.float32), {}

    def step(self, action):
        return np.zeros(5, np.float32), 0.0, False, False, {}


@pytest.mark.parametrize("algo", [DrQ, HomomorphicSAC])
def test_joint_orthogonal_head(algo, tmp_path) -> None:
    """The authors' actor head: mean and log-SD rows one orthogonal matrix (theirs ``Linear(256, 2|A|)``)."""

    def build(**policy_kwargs):
        extra = dict(lifting_samples=8) if algo is HomomorphicSAC else {}
        policy_kwargs = dict(net_arch=[32, 32], **policy_kwargs)
        return algo("MlpPolicy", ThreeActionsEnv(), defaults="authors", seed=0, policy_kwargs=policy_kwargs, **extra)

    def heads(actor) -> th.Tensor:
        return th.cat([actor.mu.weight, actor.log_std.weight]).detach().double()

    joint, separate = build(), build(joint_orthogonal_head=False)
    actors = ["actor"] if algo is DrQ else ["actor", "abstract_actor"]
    for name in actors:
        w, v = heads(getattr(joint.policy, name)), heads(getattr(separate.policy, name))
        n = getattr(joint.policy, name).mu.out_features
        assert th.allclose(w @ w.T, th.eye(2 * n, dtype=w.dtype), atol=1e-5)  # every row against every other
        assert th.allclose(v[:n] @ v[:n].T, th.eye(n, dtype=v.dtype), atol=1e-5)  # separate: each head alone
        assert (v[:n] @ v[n:].T).abs().max() > 1e-3
        # the mean layer takes the same draws (equal up to the QR's rounding); log SD is orthogonalised against it
        assert th.allclose(w[:n], v[:n], atol=1e-6)
        assert float(getattr(joint.policy, name).log_std.bias.detach().abs().max()) == 0.0
    # the layers built after the heads take the same draws either way
    for key, value in joint.policy.critic.state_dict().items():
        assert th.equal(value, separate.policy.critic.state_dict()[key]), key
    joint.save(tmp_path / "model")
    loaded = type(joint).load(tmp_path / "model")
    assert loaded.policy.joint_orthogonal_head and loaded.delayed_updates_at_first_step
    with pytest.raises(ValueError, match="joint_orthogonal_head"):
        small_drq(policy_kwargs=dict(joint_orthogonal_head=True))  # weight_init="default"


@pytest.mark.parametrize(
    "kwargs, option",
    [
        (dict(defaults="paper"), "defaults"),
        (dict(critic_loss_scale=0), "critic_loss_scale"),
        (dict(critic_loss_scale="1"), "critic_loss_scale"),
        (dict(temperature_loss="exp"), "temperature_loss"),
        (dict(ent_coef_betas=(0.9,)), "ent_coef_betas"),
        (dict(ent_coef_betas=(1.0, 0.999)), "ent_coef_betas"),
        (dict(target_actor="yes"), "target_actor"),
        (dict(target_encoder=1), "target_encoder"),
        (dict(policy_kwargs=dict(log_std_squash="sigmoid")), "log_std_squash"),
        (dict(policy_kwargs=dict(log_std_bounds=(2, -10))), "log_std_bounds"),
        (dict(policy_kwargs=dict(weight_init="xavier")), "weight_init"),
        (dict(policy_kwargs=dict(joint_orthogonal_head=1)), "joint_orthogonal_head"),
        (dict(delayed_updates_at_first_step="yes"), "delayed_updates_at_first_step"),
    ],
)
def test_drq_bad_options(kwargs, option) -> None:
    with pytest.raises(ValueError, match=option):
        small_drq(**kwargs)


@pytest.mark.parametrize(
    "kwargs, option",
    [
        (dict(lifting_reduction="max"), "lifting_reduction"),
        (dict(abstract_actor_update="before"), "abstract_actor_update"),
        (dict(abstract_actor_update="after", abstract_policy="pushforward"), "abstract_actor_update"),
        (dict(abstract_critic_update="after", single_critic=True), "abstract_critic_update"),
        (dict(temperature_loss="x"), "temperature_loss"),
    ],
)
def test_homomorphic_sac_bad_options(kwargs, option) -> None:
    with pytest.raises(ValueError, match=option):
        make_model(HomomorphicSAC, pixels=False, **kwargs)


def test_log_std_squash_tanh_maps_zero_to_the_midpoint() -> None:
    zero = th.zeros(3)
    assert th.allclose(squash_log_std(zero, "tanh", (-10.0, 2.0)), th.full((3,), -4.0))
    assert th.equal(squash_log_std(th.tensor([-30.0, 0.0, 5.0])), th.tensor([-20.0, 0.0, 2.0]))


def test_target_actor_is_polyak_averaged_saved_and_loaded(tmp_path) -> None:
    model = small_drq(target_actor=True, tau=0.5, target_update_interval=1, policy_delay=1)
    target = model.policy.actor_target
    assert target is not None and target.features_extractor is model.policy.critic_target.features_extractor
    before = target.mu.weight.detach().clone()
    model.learn(100)
    assert not th.equal(before, target.mu.weight) and not th.equal(target.mu.weight, model.actor.mu.weight)
    model.save(tmp_path / "drq")
    loaded = DrQ.load(tmp_path / "drq")
    assert loaded.target_actor and th.equal(loaded.policy.actor_target.mu.weight, target.mu.weight)
    obs = np.zeros(3, np.float32)
    assert np.array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


def test_homomorphic_sac_authors_table(tmp_path) -> None:
    model = make_model(HomomorphicSAC, pixels=False, defaults="authors", lifting_samples=8)
    table = HSAC_TABLES["authors"]
    for name in (
        "lift_to",
        "lifting_coef",
        "lifting_reduction",
        "abstract_actor_update",
        "target_actor",
        "critic_loss_scale",
        "temperature_loss",
        "target_encoder",
        "abstract_critic_update",
        "detach_abstract_critic_inputs",
        "lax_distance",
        "model_targets",
        "lax_transition_weight",
    ):
        assert getattr(model, name) == table[name], name
    assert model.policy.actor_target is not None and model.policy.homomorphism.transition_model.sigma_form == "sigmoid"
    assert (
        type(model.policy.abstract_actor).__name__ == "DrQActor"
        and model.policy.abstract_actor.log_std_squash == "tanh"
    )
    model.learn(120)
    assert {"lifting_loss", "abstract_critic_loss", "abstract_actor_loss"} <= set(model.last_train_logs)
    model.save(tmp_path / "hsac")
    loaded = HomomorphicSAC.load(tmp_path / "hsac")
    assert loaded.abstract_actor_update == "after" and loaded.lifting_reduction == "mean"
    # the paper's algorithm 1 with the table: lift_to="both" (actual samples then from the online actor)
    both = make_model(HomomorphicSAC, pixels=False, defaults="authors", lift_to="both", lifting_samples=8)
    both.learn(100)


@pytest.mark.parametrize("pixels", [False, True])
def test_authors_ablation_is_drq_authors_with_the_target_actor_bit_for_bit(pixels: bool) -> None:
    """HomomorphicSAC(authors, abstract_side=False) is DrQ(authors) plus the two rows where their agents differ."""
    small = dict(net_arch=[32, 32])
    env = (lambda: PointImageEnv(size=16, max_steps=20)) if pixels else (lambda: gym.make("Pendulum-v1"))
    common = dict(learning_starts=64, batch_size=16, buffer_size=500, seed=0, defaults="authors")
    policy = "CnnPolicy" if pixels else "MlpPolicy"
    if pixels:
        small["features_extractor_kwargs"] = dict(features_dim=16)
    ablation = HomomorphicSAC(policy, env(), abstract_side=False, policy_kwargs=dict(small), **common)
    ablation.learn(200)  # built and trained in turn: each seeds the global generators when built
    drq = DrQ(policy, env(), target_actor=True, ent_coef_betas=(0.9, 0.999), policy_kwargs=dict(small), **common)
    drq.learn(200)
    a, b = ablation.policy.state_dict(), drq.policy.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)
    assert th.equal(ablation.log_ent_coef, drq.log_ent_coef)


@pytest.mark.parametrize("case", PINNED)
def test_authors_update_fingerprints(case: str) -> None:
    assert_pin_close(pinned_run(case), json.loads(PIN_FILE.read_text())[case])


@pytest.mark.parametrize(
    "case, flip",
    [
        ("hsac_authors_mlp", dict(lift_to="both")),
        ("hsac_authors_mlp", dict(lifting_coef=10.0)),
        ("hsac_authors_mlp", dict(temperature_loss="log_alpha")),
        ("drq_authors_mlp", dict(temperature_loss="log_alpha")),
        ("hsac_authors_cnn_aug", dict(critic_loss_scale=0.5)),  # the encoder's mix of TD and model losses
        ("hsac_authors_mlp", dict(delayed_updates_at_first_step=False)),  # SB3's phase of the delayed updates
        ("drq_authors_mlp", dict(delayed_updates_at_first_step=False)),
    ],
)
def test_pin_detects_a_flipped_option(case: str, flip: dict) -> None:
    flipped = pinned_run(case, **flip)  # outside pytest.raises: an error of the run is not a detection
    with pytest.raises(AssertionError):
        assert_pin_close(flipped, json.loads(PIN_FILE.read_text())[case])


if __name__ == "__main__" and "--record" in sys.argv:
    PIN_FILE.parent.mkdir(exist_ok=True)
    PIN_FILE.write_text(json.dumps({case: pinned_run(case) for case in PINNED}, indent=1))
    print(f"wrote {PIN_FILE}")
