"""benchmarks/abstract_gradient_probe.py: the split of the abstract side's gradient, on tiny trained models."""

import json
import math
import sys
from pathlib import Path

import pytest
import torch as th

import hpg_envs  # noqa: F401
from sb3_hpg import HomomorphicSAC, HomomorphicTD3

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import abstract_gradient_probe as probe

ENV = "MountainCar3D-v0"
TINY = dict(net_arch=[16], homomorphism_net_arch=[16], abstract_state_dim=4)
SMALL = dict(learning_starts=10, batch_size=16, buffer_size=200, seed=0, device="cpu")


def run_folder(root: Path, arm: str, model) -> Path:
    """An rl-zoo3 / suite run folder holding ``model`` as its final, finished model."""
    folder = root / arm / f"{ENV}_1"
    folder.mkdir(parents=True)
    model.save(folder / f"{ENV}.zip")
    (folder / "suite_done.json").write_text("{}")
    return folder


def tiny(cls: type, **kwargs):
    model = cls("MlpPolicy", ENV, policy_kwargs=dict(TINY), **SMALL, **kwargs)
    model.learn(40)
    return model


def test_lifting_terms_sum_to_the_lifting_loss() -> None:
    model = tiny(HomomorphicSAC, abstract_policy="separate")
    batch = model._sample_encoded_batch(16)
    states = batch.features.detach()
    actor_features = model.policy.actor_features(batch.observations, batch.features)
    abstract_states = model.homomorphism.encode_state(states).detach()
    th.manual_seed(3)
    loss = model._lifting_loss(states, actor_features, abstract_states)
    th.manual_seed(3)
    mean_error, sd_error, samples = model._lifting_loss_terms(states, actor_features, abstract_states)
    assert mean_error.shape == sd_error.shape == (16, model.homomorphism.abstract_action_dim)
    assert samples.shape[0] == model.lifting_samples
    assert th.equal(loss, (mean_error + sd_error).sum(dim=1).mean())


def test_probe_splits_the_gradient_and_leaves_the_run_folders_alone(tmp_path) -> None:
    folders = {
        "separate": run_folder(tmp_path, "separate", tiny(HomomorphicSAC, abstract_policy="separate")),
        "push": run_folder(tmp_path, "push", tiny(HomomorphicSAC, abstract_policy="pushforward")),
        "td3": run_folder(tmp_path, "td3", tiny(HomomorphicTD3)),
        # a negligible temperature: the SAC actor loss is -Q, so the logged cosine is the cosine against -Q
        "cold": run_folder(tmp_path, "cold", tiny(HomomorphicSAC, abstract_policy="pushforward", ent_coef=1e-9)),
    }
    before = {arm: sorted(p.name for p in folder.rglob("*")) for arm, folder in folders.items()}
    out = tmp_path / "probe"
    runs = [f"{arm}={folder.parent}" for arm, folder in folders.items()]
    result = probe.main(
        ["--env", ENV, "--runs", *runs, "--steps", "64", "--batch-size", "16", "--batches", "2", "--out", str(out)]
    )
    assert {arm: sorted(p.name for p in folder.rglob("*")) for arm, folder in folders.items()} == before
    rows = {row["arm"]: row["measures"] for row in result["rows"]}
    assert set(rows) == set(folders)
    for arm, measures in rows.items():
        for key in ("cos_logged", "cos_q", "action_cos", "twin_action_cos"):
            assert -1.0 <= measures[key] <= 1.0, (arm, key)
        assert measures["value_gap"] >= 0
    assert all(math.isfinite(rows["separate"][key]) for key in ("cos_mean_part", "cos_sd_part", "cos_entropy"))
    assert math.isnan(rows["push"]["cos_mean_part"]) and math.isfinite(rows["push"]["entropy_to_q"])
    assert math.isnan(rows["td3"]["cos_entropy"])
    assert rows["td3"]["cos_logged"] == pytest.approx(rows["td3"]["cos_q"])  # the DPG loss is -Q
    assert rows["cold"]["entropy_to_q"] < 1e-4
    assert rows["cold"]["cos_logged"] == pytest.approx(rows["cold"]["cos_q"], abs=1e-3)
    assert json.loads(out.with_suffix(".json").read_text())["env"] == ENV
    assert "| separate | 1 |" in out.with_suffix(".md").read_text()


def test_probe_refuses_an_ablation(tmp_path) -> None:
    folder = run_folder(tmp_path, "ablation", tiny(HomomorphicSAC, abstract_side=False))
    with pytest.raises(SystemExit, match="abstract_side=False"):
        probe.main(["--env", ENV, "--runs", f"ablation={folder.parent}", "--steps", "32", "--out", str(tmp_path / "x")])


def test_collecting_states_trains_nothing_and_acts_with_the_policy(tmp_path) -> None:
    model = tiny(HomomorphicTD3, defaults="states")  # exploration SD 0.1
    trained_steps, updates = model.num_timesteps, model._n_updates
    # a policy that always plays +1 in ax: uniform warm-up actions would show up as negative ax
    with th.no_grad():
        model.policy.actor.mu[-2].bias[0] = 100.0
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    with pytest.warns(UserWarning, match="stored as truncated"):  # the buffer goes on across the new env's reset
        probe.collect_states(model, ENV, steps=64, seed=0)
    assert model.num_timesteps == trained_steps + 64 and model._n_updates == updates
    assert all(th.equal(v, model.policy.state_dict()[k]) for k, v in before.items())
    size = model.replay_buffer.size()
    actions = model.replay_buffer.actions[size - 64 : size]
    assert (actions[..., 0] > 0.5).mean() > 0.9  # the policy's actions (plus its small exploration noise)
