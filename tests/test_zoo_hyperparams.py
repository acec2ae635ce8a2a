"""
The ``zoo_hyperparams/`` files and the Optuna search spaces: every entry loads through rl-zoo3's own
pre-processing (the sb3-hpg experiment manager) and builds its model on its env (pixel envs at 32x32, fastest
rendering, small buffer) for one step; a sample trains a few gradient steps; the settings shared by all
algorithms are the same for every env id; the paper's values are where they should be.
"""

from __future__ import annotations

import argparse
import functools
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest
import torch as th
import yaml
from stable_baselines3.common.env_util import make_vec_env

import hpg_envs
from sb3_hpg import DrQv2Encoder, HomomorphicSAC, HomomorphicTD3, LinearNormalActionNoise, NStepFrameStackReplayBuffer
from sb3_hpg.suite.tasks import PAPER_DMC_TASKS
from sb3_hpg.zoo import hyperparams_opt
from sb3_hpg.zoo.exp_manager import HPGExperimentManager, ZooConfigError, check_hyperparams
from sb3_hpg.zoo.registration import (
    BASELINE_ALGOS,
    ZOO_ALGOS,
    default_config,
    hyperparams_dir,
    hyperparams_dir_candidates,
    register,
)

register()
from rl_zoo3.utils import ALGOS  # noqa: E402  (after register: hpg_td3 / hpg_sac / drqv2 are in it)

REPO = Path(__file__).resolve().parents[1]
#: SPEC section 4: the authors' configs list 19 tasks (the text says 20), minus finger turn_hard and reacher hard
PAPER_PIXEL_TASKS = PAPER_DMC_TASKS
DMC_PIXEL_IDS = [hpg_envs.dmc_env_id(d, t, pixels=True) for d, t in PAPER_PIXEL_TASKS]
DMC_STATE_IDS = [hpg_envs.dmc_env_id(d, t) for d, t in PAPER_PIXEL_TASKS]
PIXEL_IDS = [*DMC_PIXEL_IDS, *hpg_envs.ROTATE_IDS, "MountainCar3D-pixels-v0"]
STATE_IDS = [*DMC_STATE_IDS, "MountainCar3D-v0"]
PIXELS_ONLY = ("sac_ae",)
EXPECTED_IDS = {algo: set(PIXEL_IDS) | (set() if algo in PIXELS_ONLY else set(STATE_IDS)) for algo in ZOO_ALGOS}
#: the algorithms that take n_steps themselves (the others: on NStepFrameStackReplayBuffer's kwargs)
N_STEPS_ON_ALGORITHM = ("hpg_td3", "hpg_sac", "drqv2", "drq", *BASELINE_ALGOS)
SMALL_PIXELS = {"height": 32, "width": 32}


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny networks: one thread is faster, and it does not spin against other processes on a shared CPU."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@functools.cache
def load_yaml(algo: str) -> dict:
    with open(default_config(algo)) as file:
        return yaml.safe_load(file)


def env_ids(algo: str) -> list[str]:
    return [key for key in load_yaml(algo) if not key.startswith("_")]


def is_pixels(env_id: str) -> bool:
    return "pixels" in env_id or env_id.startswith("Rotate")


def small_env_kwargs(env_id: str) -> dict:
    if not is_pixels(env_id):
        return {}
    return SMALL_PIXELS if env_id.startswith("MountainCar") else {**SMALL_PIXELS, "render_quality": "fastest"}


def manager(algo: str, env_id: str, tmp_path: Path, **overrides) -> HPGExperimentManager:
    return HPGExperimentManager(
        argparse.Namespace(),
        algo,
        env_id,
        str(tmp_path),
        hyperparams=overrides,
        env_kwargs=small_env_kwargs(env_id),
        config=str(default_config(algo)),
        eval_freq=-1,
        verbose=0,
        seed=0,
    )


def build(algo: str, env_id: str, venv, tmp_path: Path, **overrides):
    """rl-zoo3's path from the yaml entry to the model: read (+ checks), pre-process, noise, construct."""
    exp = manager(algo, env_id, tmp_path, **overrides)
    hyperparams, saved = exp.read_hyperparameters()
    hyperparams, *_ = exp._preprocess_hyperparams(hyperparams)
    hyperparams = exp._preprocess_action_noise(hyperparams, saved, venv)
    return ALGOS[algo](env=venv, seed=0, verbose=0, device="cpu", **hyperparams)


def effective_settings(algo: str, entry: dict) -> dict:
    """The settings every algorithm shares, normalised (n-step on the algorithm or on the buffer)."""
    policy_kwargs = eval(entry["policy_kwargs"], {"DrQv2Encoder": DrQv2Encoder})
    buffer_kwargs = eval(entry.get("replay_buffer_kwargs", "{}"))
    n_steps = entry["n_steps"] if algo in N_STEPS_ON_ALGORITHM else buffer_kwargs["n_steps"]
    if algo not in N_STEPS_ON_ALGORITHM:
        assert entry["replay_buffer_class"] == "NStepFrameStackReplayBuffer" and "n_steps" not in entry
        assert buffer_kwargs["gamma"] == entry["gamma"]
    extractor_kwargs = dict(policy_kwargs.get("features_extractor_kwargs", {}))
    extractor_kwargs.pop("augment_pad", None)  # drqv2's augmentation: by algorithm
    keys = ["n_timesteps", "policy", "learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma"]
    keys += ["train_freq", "gradient_steps"]
    return {
        **{key: entry[key] for key in keys},
        "n_steps": n_steps,
        "net_arch": policy_kwargs["net_arch"],
        "features_extractor_class": policy_kwargs.get("features_extractor_class"),
        "features_extractor_kwargs": extractor_kwargs,
        "env_kwargs": entry.get("env_kwargs"),
    }


# ---------------------------------------------------------------------------- the files


def test_files_are_found_and_hold_the_expected_env_ids():
    assert hyperparams_dir() == REPO / "zoo_hyperparams"
    for algo in ZOO_ALGOS:
        assert default_config(algo) == REPO / "zoo_hyperparams" / f"{algo}.yml"
        ids = env_ids(algo)
        assert len(ids) == len(set(ids))
        assert set(ids) == EXPECTED_IDS[algo], algo
        for env_id in ids:
            assert env_id in gym.registry
    assert len(DMC_PIXEL_IDS) == 17
    assert default_config("ppo") is None


def test_lookup_order(tmp_path, monkeypatch):
    (tmp_path / "hpg_sac.yml").write_text("{}\n")
    monkeypatch.setenv("SB3_HPG_HYPERPARAMS", str(tmp_path))
    assert hyperparams_dir_candidates()[0] == tmp_path
    assert default_config("hpg_sac") == tmp_path / "hpg_sac.yml"  # the user's folder first
    assert default_config("hpg_td3") == REPO / "zoo_hyperparams" / "hpg_td3.yml"  # then the repository's


def test_lookup_in_an_installed_wheel_layout(tmp_path, monkeypatch):
    """A non-editable install: <prefix>/lib/pythonX.Y/site-packages/sb3_hpg + <prefix>/share/... data files."""
    import sb3_hpg

    package = tmp_path / "lib" / "python3.11" / "site-packages" / "sb3_hpg"
    package.mkdir(parents=True)
    monkeypatch.setattr(sb3_hpg, "__file__", str(package / "__init__.py"))
    monkeypatch.delenv("SB3_HPG_HYPERPARAMS", raising=False)
    assert default_config("hpg_td3") is None or default_config("hpg_td3").parts[-4:-1] == (
        "share",
        "sb3_hpg",
        "zoo_hyperparams",
    )
    data = tmp_path / "share" / "sb3_hpg" / "zoo_hyperparams"
    data.mkdir(parents=True)
    (data / "hpg_td3.yml").write_text("{}\n")
    assert default_config("hpg_td3") == data / "hpg_td3.yml"
    assert hyperparams_dir() == data


def test_shared_settings_are_identical_across_algorithms():
    files = {algo: load_yaml(algo) for algo in ZOO_ALGOS}
    for env_id in set().union(*EXPECTED_IDS.values()):
        settings = {
            algo: effective_settings(algo, entries[env_id]) for algo, entries in files.items() if env_id in entries
        }
        reference = settings["hpg_td3"]
        for algo, value in settings.items():
            assert value == reference, (env_id, algo)


def test_paper_hyperparameters():
    for algo in ZOO_ALGOS:
        entries = load_yaml(algo)
        for env_id in EXPECTED_IDS[algo]:
            settings = effective_settings(algo, entries[env_id])
            walker = "-walker-" in env_id
            assert settings["learning_rate"] == 1e-4 and settings["buffer_size"] == 1_000_000
            assert settings["learning_starts"] == 2000 and settings["tau"] == 0.01 and settings["gamma"] == 0.99
            assert settings["batch_size"] == (512 if walker else 256)
            assert settings["n_steps"] == (1 if walker else 3)
            assert settings["net_arch"] == [256, 256]
            assert settings["n_timesteps"] == (100_000 if env_id.startswith("MountainCar") else 500_000)
            pixels = is_pixels(env_id)
            assert settings["policy"] == ("CnnPolicy" if pixels else "MlpPolicy")
            assert settings["features_extractor_class"] is (DrQv2Encoder if pixels else None)
            assert settings["features_extractor_kwargs"] == ({"features_dim": 50} if pixels else {})
    for env_id in EXPECTED_IDS["hpg_sac"]:
        entry = load_yaml("hpg_sac")[env_id]
        assert entry["abstract_policy"] == "separate"
        assert entry["lifting_coef"] == 1.0 and entry["lifting_samples"] == 100  # the package defaults
    # the SAC family of this package: one schedule and one temperature setting (the DHPG table, the authors' agent)
    for algo in ("hpg_sac", "drq", *BASELINE_ALGOS):
        for env_id in EXPECTED_IDS[algo]:
            entry = load_yaml(algo)[env_id]
            assert entry["ent_coef"] == "auto_0.01" and entry["ent_coef_learning_rate"] == 0.1, (algo, env_id)
            assert entry["target_entropy"] == "auto"
            assert entry["policy_delay"] == 2 and entry["target_update_interval"] == 2, (algo, env_id)
            assert "augment_images" not in entry  # on by default on pixels
            if algo == "dbc":
                assert (entry["bisimulation_coef"], entry["transition_coef"], entry["reward_coef"]) == (0.5, 1.0, 1.0)
            if algo == "deepmdp":
                assert (entry["transition_coef"], entry["reward_coef"]) == (1.0, 1.0)
            if algo == "sac_ae":
                assert (entry["decoder_latent_coef"], entry["decoder_weight_decay"]) == (1e-6, 1e-7)
            if algo == "drq":  # DrQ's K and M on pixels (not in the table)
                expected = 2 if is_pixels(env_id) else 1
                assert entry["target_augmentations"] == entry["q_augmentations"] == expected
            else:
                assert "target_augmentations" not in entry and "q_augmentations" not in entry
    # SB3's SAC has no setting for the schedule or the temperature learning rate: what it does, said in the file
    for env_id in EXPECTED_IDS["sac"]:
        entry = load_yaml("sac")[env_id]
        assert entry["ent_coef"] == "auto_0.01" and entry["target_entropy"] == "auto"
        assert entry["target_update_interval"] == 1 and "policy_delay" not in entry
    # the TD3 family of this package: one schedule and one exploration setting
    for algo in ("hpg_td3", "drqv2"):
        for env_id in EXPECTED_IDS[algo]:
            entry = load_yaml(algo)[env_id]
            assert entry["policy_delay"] == 2 and entry["target_update_interval"] == 2, (algo, env_id)
            assert entry["target_noise_clip"] == 0.3 and "target_policy_noise" not in entry  # the exploration SD
            assert (entry["exploration_noise_initial"], entry["exploration_noise_final"]) == (1.0, 0.1)
            assert entry["exploration_noise_steps"] == 100_000
    for env_id in EXPECTED_IDS["td3"]:  # SB3's TD3: the actor and targets every policy_delay updates
        entry = load_yaml("td3")[env_id]
        assert entry["policy_delay"] == 2 and entry["target_noise_clip"] == 0.3
        assert entry["noise_type"] == "linear-normal" and entry["noise_std"] == 1.0
        assert (entry["noise_std_final"], entry["noise_std_schedule_steps"]) == (0.1, 100_000)


# ---------------------------------------------------------------------------- every entry builds


def test_every_entry_builds_its_model_and_steps(tmp_path):
    """~220 entries: each through rl-zoo3's pre-processing to a model on its env, one env step (learn(1))."""
    by_env: dict[str, list[str]] = {}
    for algo in ZOO_ALGOS:
        for env_id in env_ids(algo):
            by_env.setdefault(env_id, []).append(algo)
    built = 0
    for env_id, algos in by_env.items():
        venv = make_vec_env(lambda env_id=env_id: gym.make(env_id, **small_env_kwargs(env_id)), n_envs=1, seed=0)
        for algo in algos:
            model = build(algo, env_id, venv, tmp_path, buffer_size=1000)
            model.learn(1)
            assert model.num_timesteps == 1
            check_model(algo, env_id, model)
            built += 1
        venv.close()
    assert built == sum(len(EXPECTED_IDS[algo]) for algo in ZOO_ALGOS)


def check_model(algo: str, env_id: str, model) -> None:
    pixels = is_pixels(env_id)
    assert type(model) is ALGOS[algo]
    assert isinstance(model.replay_buffer, NStepFrameStackReplayBuffer)
    extractor = model.policy.critic.features_extractor
    assert isinstance(extractor, DrQv2Encoder) == pixels
    if pixels:
        assert extractor.augment_pad == 0
        if algo == "drqv2":  # DrQ-v2's layout: the convolutions alone, a trunk of 50 in the actor and the critic
            assert model.policy.separate_trunks and model.policy.critic.trunk[0].out_features == 50
            assert model.policy.actor.trunk[0].out_features == 50
        else:
            assert extractor.features_dim == 50
        if algo not in ("td3", "sac"):
            assert model.augment_images  # this package's algorithms augment each batch themselves
    if algo in ("td3", "drqv2"):
        assert isinstance(model.action_noise, LinearNormalActionNoise)
    if algo.startswith("hpg_"):
        assert model.policy.abstract_state_dim == 50
        assert model.policy.abstract_action_dim == model.action_space.shape[0]


SAMPLE = [
    ("hpg_td3", "DMC-walker-walk-pixels-v0"),
    ("hpg_sac", "Rotate-ellipsoid-hard-v0"),
    ("hpg_td3", "MountainCar3D-v0"),
    ("hpg_sac", "DMC-quadruped-run-v0"),
    ("td3", "DMC-cheetah-run-pixels-v0"),
    ("sac", "MountainCar3D-pixels-v0"),
    ("drqv2", "Rotate-box-medium-v0"),
    ("drqv2", "MountainCar3D-v0"),
    ("drq", "DMC-cartpole-swingup-pixels-v0"),
    ("drq", "MountainCar3D-v0"),
    ("dbc", "DMC-cheetah-run-pixels-v0"),
    ("dbc", "MountainCar3D-v0"),
    ("deepmdp", "Rotate-box-easy-v0"),
    ("deepmdp", "DMC-walker-walk-v0"),
    ("sac_ae", "MountainCar3D-pixels-v0"),
]


@pytest.mark.parametrize(("algo", "env_id"), SAMPLE)
def test_sample_entries_train(algo, env_id, tmp_path):
    venv = make_vec_env(lambda: gym.make(env_id, **small_env_kwargs(env_id)), n_envs=1, seed=0)
    overrides = {"buffer_size": 200, "learning_starts": 8, "batch_size": 4}
    if algo == "hpg_sac":
        overrides["lifting_samples"] = 4
    model = build(algo, env_id, venv, tmp_path, **overrides)
    model.learn(12)
    assert model._n_updates == 4
    values = model.logger.name_to_value
    assert np.isfinite(values["train/critic_loss"])
    if algo.startswith("hpg_"):
        assert np.isfinite(values["train/value_equivalence_error"])
    if algo in BASELINE_ALGOS:
        assert np.isfinite(values["train/representation_loss"])
    expected_n_steps = 1 if "-walker-" in env_id else 3
    assert model.replay_buffer.n_steps == expected_n_steps
    if algo == "hpg_sac":  # the paper's table on states too (HomomorphicSAC's state defaults differ)
        assert model.defaults == "paper"
        for name, value in type(model).default_tables["paper"].items():
            if name in ("tau", "target_policy_noise", "target_noise_clip", "ent_coef", "policy_delay"):
                assert getattr(model, name) == value, name
    venv.close()


# ---------------------------------------------------------------------------- checks


def test_check_hyperparams_messages():
    entry = load_yaml("hpg_td3")["MountainCar3D-v0"]
    check_hyperparams("hpg_td3", entry, "here")
    with pytest.raises(ZooConfigError, match=r"'lifting_coef'"):
        check_hyperparams("hpg_td3", {**entry, "lifting_coef": 1.0}, "here")  # an hpg_sac key
    with pytest.raises(ZooConfigError, match=r"in -params: 'lax_los_coef'.*did you mean 'lax_loss_coef'"):
        check_hyperparams("hpg_td3", {**entry, "lax_los_coef": 1.0}, "here", overrides={"lax_los_coef"})
    with pytest.raises(ZooConfigError, match=r"'tensorboard_log' .* -tb"):
        check_hyperparams("hpg_td3", {**entry, "tensorboard_log": "x"}, "here")
    with pytest.raises(ZooConfigError, match=r"noise_std_final.* only used with noise_type: linear-normal"):
        check_hyperparams("sac", {**load_yaml("sac")["MountainCar3D-v0"], "noise_std_final": 0.1}, "here")
    with pytest.raises(ZooConfigError, match=r"replay_buffer_kwargs key of NStepFrameStackReplayBuffer.*'n_step'"):
        check_hyperparams(
            "td3", {**load_yaml("td3")["MountainCar3D-v0"], "replay_buffer_kwargs": "dict(n_step=3)"}, "x"
        )
    with pytest.raises(ZooConfigError, match=r"does not set 'policy'"):
        check_hyperparams("td3", {"n_timesteps": 10}, "here")
    # both spellings of the classes evaluate
    for spelling in ("DrQv2Encoder", "sb3_hpg.DrQv2Encoder"):
        pixel_entry = {**load_yaml("td3")["MountainCar3D-pixels-v0"]}
        pixel_entry["policy_kwargs"] = f"dict(features_extractor_class={spelling})"
        check_hyperparams("td3", pixel_entry, "here")


# ---------------------------------------------------------------------------- search spaces


@pytest.mark.parametrize("algo", ["hpg_td3", "hpg_sac"])
@pytest.mark.parametrize("n_actions", [1, 2, 6])
def test_search_spaces(algo, n_actions):
    sampler = {"hpg_td3": hyperparams_opt.sample_hpg_td3_params, "hpg_sac": hyperparams_opt.sample_hpg_sac_params}
    converter = {"hpg_td3": hyperparams_opt.convert_hpg_td3_params, "hpg_sac": hyperparams_opt.convert_hpg_sac_params}
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    expected = {"learning_rate", "lax_loss_coef", "transition_loss_coef", "reward_loss_coef", "policy_kwargs"}
    if algo == "hpg_sac":
        expected |= {"abstract_policy", "ent_coef_learning_rate"}
        action_dims = sorted({1, math.ceil(n_actions / 2), n_actions})
    else:
        action_dims = sorted({n_actions, 2 * n_actions, 50})
    abstract_policies = set()
    for _ in range(20):
        trial = study.ask()
        hyperparams = sampler[algo](trial, n_actions, 1, {})
        abstract_policies.add(hyperparams.get("abstract_policy"))
        separate = hyperparams.get("abstract_policy") == "separate"
        assert set(hyperparams) == expected | ({"lifting_coef"} if separate else set())
        assert 1e-5 <= hyperparams["learning_rate"] <= 1e-3
        for key in ("lax_loss_coef", "transition_loss_coef", "reward_loss_coef"):
            assert 1e-2 <= hyperparams[key] <= 10
        assert hyperparams["policy_kwargs"]["abstract_state_dim"] in hyperparams_opt.ABSTRACT_STATE_DIMS
        assert hyperparams["policy_kwargs"]["abstract_action_dim"] in action_dims
        if algo == "hpg_sac":
            assert hyperparams["abstract_policy"] in ("pushforward", "separate")
            assert not separate or 1 <= hyperparams["lifting_coef"] <= 1000
            assert 1e-3 <= hyperparams["ent_coef_learning_rate"] <= 0.3
        assert converter[algo](trial.params) == hyperparams  # what --trial-id re-trains
        study.tell(trial, 0.0)
    assert abstract_policies == ({"pushforward", "separate"} if algo == "hpg_sac" else {None})
    # the sampled values are valid constructor arguments
    algo_class = {"hpg_td3": HomomorphicTD3, "hpg_sac": HomomorphicSAC}[algo]
    check_hyperparams(algo, {"policy": "MlpPolicy", "n_timesteps": 1, **hyperparams}, "sampled")
    assert ALGOS[algo] is algo_class


def test_sampler_keeps_the_yaml_policy_kwargs():
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

    from sb3_hpg.zoo import exp_manager

    trial = optuna.create_study().ask()
    exp_manager._optimize_context.policy_kwargs = {"net_arch": [32], "features_extractor_class": DrQv2Encoder}
    try:
        sampled = HYPERPARAMS_SAMPLER["hpg_td3"](trial, 2, 1, {})
        baseline = HYPERPARAMS_SAMPLER["td3"](optuna.create_study().ask(), 2, 1, {"using_her_replay_buffer": False})
    finally:
        exp_manager._optimize_context.policy_kwargs = None
    assert sampled["policy_kwargs"]["net_arch"] == [32]
    assert sampled["policy_kwargs"]["features_extractor_class"] is DrQv2Encoder
    assert "abstract_state_dim" in sampled["policy_kwargs"]
    # rl-zoo3's own samplers too: their net_arch wins, the encoder stays
    assert baseline["policy_kwargs"]["features_extractor_class"] is DrQv2Encoder
    assert baseline["policy_kwargs"]["net_arch"] != [32]
    # outside an sb3-hpg optimisation nothing is merged
    assert "net_arch" not in HYPERPARAMS_SAMPLER["hpg_td3"](optuna.create_study().ask(), 2, 1, {})["policy_kwargs"]


@pytest.mark.parametrize("key", ["learning_rate", "lifting_samples", "n_steps"])
def test_table_filled_defaults_are_type_checked(key: str) -> None:
    """HomomorphicSAC's ``None`` defaults (filled by its tables) are numbers to the zoo's checks, as before."""
    entry = {"policy": "MlpPolicy", "n_timesteps": 100, key: "ten"}
    with pytest.raises(ZooConfigError, match=rf"{key}='ten' in hpg_sac.yml: expected a number"):
        check_hyperparams("hpg_sac", entry, "hpg_sac.yml")
    check_hyperparams("hpg_sac", {**entry, "defaults": "states", key: 10}, "hpg_sac.yml")
