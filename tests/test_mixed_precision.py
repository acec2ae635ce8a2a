"""mixed_precision="bf16": runs, stays fp32 where it must, saves and loads, and refuses hardware without bf16."""

import numpy as np
import pytest
import torch as th
from algo_helpers import make_model
from toy_envs import PointImageEnv

from sb3_hpg import HomomorphicSAC, HomomorphicTD3
from sb3_hpg.common import precision
from sb3_hpg.common.precision import check_mixed_precision

ALGOS = [HomomorphicTD3, HomomorphicSAC]
BF16_CPU = bool(precision.cpu_flags() & set(precision.CPU_BF16_FLAGS)) and th.backends.mkldnn.is_available()
needs_bf16 = pytest.mark.skipif(not BF16_CPU, reason="this CPU has no AMX-BF16 / AVX512-BF16")


@needs_bf16
@pytest.mark.parametrize("algo_class", ALGOS)
@pytest.mark.parametrize("pixels", [True, False])
def test_bf16_trains_with_fp32_weights_and_optimiser_state(algo_class, pixels: bool) -> None:
    model = make_model(algo_class, pixels=pixels, learning_starts=40, mixed_precision="bf16", diagnostics_interval=1)
    model.learn(80)
    assert model.mixed_precision == "bf16" and model._n_updates > 0
    assert np.isfinite(model.last_train_logs["g_image_width"])  # the diagnostics (outside autocast) ran too
    for name, param in model.policy.named_parameters():
        assert param.dtype == th.float32, name
    optimizers = [model.critic.optimizer, model.actor.optimizer, model.homomorphism.optimizer]
    for optimizer in optimizers:
        for state in optimizer.state.values():
            for key, value in state.items():
                if th.is_tensor(value) and value.is_floating_point():
                    assert value.dtype == th.float32, key
    for key in ["critic_loss", "abstract_critic_loss", "transition_loss", "value_equivalence_error"]:
        assert np.isfinite(model.last_train_logs[key]), key


@needs_bf16
@pytest.mark.parametrize("algo_class", ALGOS)
def test_bf16_losses_are_computed_in_fp32(algo_class) -> None:
    model = make_model(algo_class, pixels=True, learning_starts=40, mixed_precision="bf16")
    model.learn(60)
    batch = model._sample_encoded_batch(16)
    with model._autocast():
        losses = model._critic_losses(batch)
    for value in [losses.critic, losses.abstract_critic, losses.homomorphism, losses.q_values]:
        assert value.dtype == th.float32
    assert losses.homomorphism_parts.abstract_states.dtype == th.float32


@needs_bf16
def test_bf16_step_is_close_to_the_fp32_step() -> None:
    """Same weights and batch: the bf16 losses are within bf16 rounding of the fp32 ones, gradients aligned."""
    model = make_model(HomomorphicTD3, pixels=True, learning_starts=40)
    model.learn(60)
    batch = model._sample_encoded_batch(16)

    def critic_step(mode):
        model.mixed_precision = mode
        model.policy.zero_grad(set_to_none=True)
        # the encoder pass is redone under the mode (the batch's features were computed in fp32)
        with model._autocast():
            features = model.policy.critic_features(batch.observations)
            losses = model._critic_losses(batch._replace(features=features))
        total = losses.critic + losses.homomorphism + losses.abstract_critic
        total.backward()
        grads = th.cat([p.grad.flatten() for p in model.policy.critic.parameters() if p.grad is not None])
        return total.item(), grads

    th.manual_seed(0)
    loss32, grad32 = critic_step(None)
    th.manual_seed(0)
    loss16, grad16 = critic_step("bf16")
    assert abs(loss16 - loss32) <= 0.05 * abs(loss32) + 1e-3
    cosine = th.nn.functional.cosine_similarity(grad16, grad32, dim=0).item()
    assert cosine > 0.95, cosine
    assert not th.equal(grad16, grad32)  # bf16 really ran


@needs_bf16
@pytest.mark.parametrize("algo_class", ALGOS)
def test_bf16_save_load_round_trip(algo_class, tmp_path) -> None:
    model = make_model(algo_class, pixels=True, learning_starts=40, mixed_precision="bf16")
    model.learn(80)
    observations = np.stack([model.env.observation_space.sample() for _ in range(5)])
    actions = model.predict(observations, deterministic=True)[0]
    model.save(tmp_path / "model.zip")
    loaded = algo_class.load(tmp_path / "model.zip", env=PointImageEnv(size=16, max_steps=20))
    assert loaded.mixed_precision == "bf16"
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], actions)
    for (name, p), (_, lp) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items(), strict=True):
        assert th.equal(p, lp) and lp.dtype == p.dtype, name
    loaded.learn(20, reset_num_timesteps=False)
    fp32 = algo_class.load(tmp_path / "model.zip", custom_objects={"mixed_precision": None})
    assert fp32.mixed_precision is None
    np.testing.assert_array_equal(fp32.predict(observations, deterministic=True)[0], actions)


@pytest.mark.parametrize("algo_class", ALGOS)
def test_unknown_mode_is_refused(algo_class) -> None:
    with pytest.raises(ValueError, match="mixed_precision must be one of"):
        make_model(algo_class, pixels=False, mixed_precision="fp8")


def test_hardware_without_bf16_is_refused_naming_what_was_detected(monkeypatch) -> None:
    monkeypatch.setattr(precision, "cpu_flags", lambda: {"sse4_2", "avx2"})
    with pytest.raises(ValueError, match=r"amx_bf16 or avx512_bf16.*detected bf16 flags: none"):
        check_mixed_precision("bf16", th.device("cpu"))
    with pytest.raises(ValueError, match="detected bf16 flags: none"):
        make_model(HomomorphicTD3, pixels=False, mixed_precision="bf16")
    check_mixed_precision(None, th.device("cpu"))  # fp32 needs nothing


def test_fp32_is_the_default_and_unchanged() -> None:
    model = make_model(HomomorphicSAC, pixels=False)
    assert model.mixed_precision is None
    with model._autocast():
        assert not th.is_autocast_enabled("cpu")


@needs_bf16
def test_zoo_trains_in_bf16_from_the_command_line(tmp_path, capsys) -> None:
    from test_zoo_cli import STATE_ENV, assert_trained_run, train_args

    from sb3_hpg.zoo.cli import main

    args = train_args("hpg_td3", STATE_ENV, tmp_path, n=30, extra_params=["mixed_precision:'bf16'"])
    assert main(["train", *args]) == 0
    path = assert_trained_run(tmp_path, "hpg_td3", STATE_ENV)
    model = HomomorphicTD3.load(path / f"{STATE_ENV}.zip")
    assert model.mixed_precision == "bf16"


@needs_bf16
@pytest.mark.parametrize("algo_name", ["DBC", "DeepMDP", "SACAE"])
def test_bf16_baselines_train_with_fp32_weights(algo_name) -> None:
    from test_baselines import make

    import sb3_hpg

    model = make(getattr(sb3_hpg, algo_name), pixels=True, learning_starts=30, mixed_precision="bf16")
    model.learn(60)
    assert model._n_updates > 0 and model.mixed_precision == "bf16"
    assert all(p.dtype == th.float32 for p in model.policy.parameters())
    assert np.isfinite(model.last_train_logs["critic_loss"]) and np.isfinite(
        model.last_train_logs["representation_loss"]
    )
