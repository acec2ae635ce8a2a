"""
``benchmarks/learning_curves.py``: every named configuration becomes a suite grid (``LABEL=ALGO`` with
``--algo-params``) that the suite accepts (the hyper-parameter checks run, no training), and the token options land
in the right keys.
"""

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import learning_curves as lc

from sb3_hpg.sac.algo import DEFAULT_TABLES as SAC_TABLES
from sb3_hpg.suite.runner import _check_configs, build_grid, parse_algo_params, parse_algos, parse_args
from sb3_hpg.td3.algo import DEFAULT_TABLES as TD3_TABLES

NAMES = [
    "hpg_sac_sep_w1",
    "hpg_sac_push_grad_spread",
    "hpg_sac_sep_w10_det_collapse",
    "hpg_sac_abstract_hpgonly_ownalpha_alphalr01",
    "hpg_td3_det_spread",
    "hpg_td3",
    "hpg_sac_sep_w1_grad_ablation",
    "hpg_td3_grad_ablation",
    "hpg_sac_sep_w1_grad_ablation_sb3sched",
    "td3",
    "sac",
]


def suite_grid(argv: list[str]):
    args, train_args = parse_args(argv[argv.index("suite") + 1 :])
    labels = [label for label, _ in parse_algos(args.algos)]
    grid = build_grid(args.algos, args.envs, args.seeds, parse_algo_params(args.algo_params, labels))
    _check_configs(grid, train_args)  # raises on a key an algorithm does not take
    return grid, train_args


@pytest.mark.parametrize("env_id", ["MountainCar3D-v0", "DMC-cartpole-swingup-v0"])
def test_every_configuration_is_a_valid_suite_grid(env_id, tmp_path):
    argv = ["--env", env_id, "--algos", *NAMES, "--seeds", "0", "1", "--steps", "20000", "--hidden", "64", "64"]
    args = argparse.Namespace(
        env=env_id, algos=NAMES, seeds=[0, 1], steps=20000, eval_freq=2500, eval_episodes=5, workers=2,
        hidden=[64, 64], train_freq=2, save_freq=5000, sac_noise="ou:0.75", true_homomorphism=None, table="shared",
    )  # fmt: skip
    command = lc.suite_command(args, tmp_path)
    grid, train_args = suite_grid(command)
    assert len(grid) == 2 * len(NAMES) and {spec.folder_name for spec in grid} == set(NAMES)
    by_label = {spec.folder_name: spec for spec in grid}
    assert by_label["td3"].algo == "td3" and by_label["hpg_td3_det_spread"].algo == "hpg_td3"
    params = {label: dict(item.partition(":")[::2] for item in spec.params) for label, spec in by_label.items()}
    assert params["hpg_sac_sep_w1"]["abstract_policy"] == "'separate'"
    assert params["hpg_sac_sep_w1"]["lifting_coef"] == "1.0"
    assert params["hpg_sac_push_grad_spread"]["detach_abstract_critic_inputs"] == "False"
    assert params["hpg_sac_push_grad_spread"]["action_spread_coef"] == "1.0"
    assert "abstract_action_dim=1" in params["hpg_sac_sep_w10_det_collapse"]["policy_kwargs"]
    assert params["hpg_sac_abstract_hpgonly_ownalpha_alphalr01"]["ent_coef_learning_rate"] == "0.1"
    # the exact ablation: the named configuration with only the abstract side off
    for name in ("hpg_sac_sep_w1_grad", "hpg_td3_grad"):
        configuration, ablation = lc.algo_spec(name, 20000), lc.algo_spec(f"{name}_ablation", 20000)
        assert ablation[0] == configuration[0] and ablation[2] == configuration[2]
        assert ablation[1] == {**configuration[1], "abstract_side": False}
    assert params["hpg_td3_grad_ablation"]["abstract_side"] == "False" and "abstract_side" not in params["hpg_td3"]
    # SB3 SAC's schedule: actor, temperature and targets at every gradient step (the paper's: every 2nd)
    schedule = params["hpg_sac_sep_w1_grad_ablation_sb3sched"]
    assert schedule["policy_delay"] == "1" and schedule["target_update_interval"] == "1"
    assert params["hpg_sac_sep_w1_grad_ablation"]["policy_delay"] == "2"
    assert params["hpg_sac_sep_w1_grad_ablation"]["target_update_interval"] == "2"
    assert params["hpg_td3"]["exploration_noise_steps"] == "10000"
    assert params["td3"]["noise_std_schedule_steps"] == "10000" and "noise_type" not in params["hpg_td3"]
    assert params["sac"]["noise_type"] == "'ornstein-uhlenbeck'" and params["sac"]["noise_std"] == "0.75"
    assert all("net_arch=[64, 64]" in p["policy_kwargs"] for p in params.values())
    # the shared settings reach every run
    assert train_args[train_args.index("-params") :][1:] == lc.zoo_items(
        dict(lc.SHARED, train_freq=2, buffer_size=20000)
    )
    assert lc.main([*argv, "--dry-run"]) == 0


STATE_NAMES = ["hpg_sac_sep_w1_grad", "hpg_sac_sep_w1_grad_ablation", "hpg_sac_push_grad", "sac", "hpg_td3_grad",
               "hpg_td3_grad_ablation", "td3"]  # fmt: skip


def test_state_table_is_each_familys_state_defaults(tmp_path):
    """``--table states``: the package's ``defaults="states"`` with every key the zoo file sets to the paper's table
    overridden, SB3's settings for SAC / TD3, and the tokens on top; a valid suite grid."""
    args = argparse.Namespace(
        env="DMC-cartpole-swingup-v0", algos=STATE_NAMES, seeds=[0], steps=20000, eval_freq=2000, eval_episodes=10,
        workers=2, hidden=None, train_freq=2, save_freq=5000, sac_noise=None, true_homomorphism=None, table="states",
    )  # fmt: skip
    grid, train_args = suite_grid(lc.suite_command(args, tmp_path))
    params = {spec.folder_name: dict(item.partition(":")[::2] for item in spec.params) for spec in grid}
    assert train_args[train_args.index("-params") :][1:] == lc.zoo_items(
        dict(lc.STATES_SHARED, train_freq=2, buffer_size=20000)
    )
    default, ablation, push = (params[name] for name in STATE_NAMES[:3])
    assert default["defaults"] == "'states'" and default["lifting_samples"] == "10"
    assert default["policy_delay"] == "1" and default["target_update_interval"] == "1"
    assert default["ent_coef"] == "'auto'" and default["ent_coef_learning_rate"] == "None"
    assert ablation == {**default, "abstract_side": "False"}
    assert push["abstract_policy"] == "'pushforward'" and default["abstract_policy"] == "'separate'"
    assert params["sac"]["replay_buffer_kwargs"] == repr("dict(n_steps=1, gamma=0.99)")
    assert params["td3"]["noise_std"] == params["td3"]["noise_std_final"] == "0.1"  # constant N(0, 0.1)
    hpg_td3 = params["hpg_td3_grad"]
    assert hpg_td3["defaults"] == "'states'" and hpg_td3["learning_rate"] == "0.001"
    assert hpg_td3["exploration_noise_initial"] == hpg_td3["exploration_noise_final"] == "0.1"
    assert params["hpg_td3_grad_ablation"] == {**hpg_td3, "abstract_side": "False"}
    # the package's networks where --hidden is not given (f and g: one hidden layer of 256)
    assert all("homomorphism_net_arch" not in p["policy_kwargs"] for p in params.values())
    # the values shared by both families are the classes' state tables too
    for tables in (SAC_TABLES, TD3_TABLES):
        assert {key: tables["states"][key] for key in ("tau", "n_steps")} == {
            key: lc.STATES_SHARED[key] for key in ("tau", "n_steps")
        }
    with pytest.raises(ValueError, match="table"):
        lc.algo_spec("sac", 1000, table="paper")


def test_initial_temperature_token_on_either_table():
    """``alpha<value>``: the learned temperature's initial value, kept on the state table even where it equals the
    shared table's value (a token is what the name sets, not what differs from a base)."""
    for table in ("shared", "states"):
        params = lc.algo_spec("hpg_sac_sep_w1_grad_ablation_alpha0.5", 20000, table=table)[1]
        plain = lc.algo_spec("hpg_sac_sep_w1_grad_ablation", 20000, table=table)[1]
        assert params == {**plain, "ent_coef": "auto_0.5"}
    assert lc.algo_spec("hpg_sac_sep_alpha0.01", 20000, table="states")[1]["ent_coef"] == "auto_0.01"
    assert lc.algo_spec("hpg_sac_sep", 20000, table="states")[1]["ent_coef"] == "auto"


def test_unknown_names_are_refused():
    for name in ("hpg_sac_sep_w1_bogus", "td3_det", "ppo", "hpg_sac_alphax", "hpg_td3_alpha0.5"):
        with pytest.raises(ValueError, match="unknown"):
            lc.algo_spec(name, 1000)
    with pytest.raises(ValueError, match="--true-homomorphism"):
        lc.algo_spec("hpg_sac_true", 1000)


def test_td3_noise_replaces_the_td3_familys_exploration_on_the_authors_table(tmp_path):
    """--td3-noise ou:0.5: the TD3 family explores with OU noise (its linear-schedule keys dropped), SAC untouched."""
    args = argparse.Namespace(
        env="MountainCar3D-v0", algos=["hpg_td3", "hpg_td3_ablation", "hpg_td3_unclipped", "hpg_sac"],
        seeds=[0], steps=2000, eval_freq=1000, eval_episodes=2, workers=1, hidden=None, train_freq=1, save_freq=1000,
        sac_noise=None, td3_noise="ou:0.5", true_homomorphism=None, table="authors",
    )  # fmt: skip
    grid, _ = suite_grid(lc.suite_command(args, tmp_path))
    params = {spec.folder_name: dict(item.partition(":")[::2] for item in spec.params) for spec in grid}
    for label in ("hpg_td3", "hpg_td3_ablation", "hpg_td3_unclipped"):
        assert params[label]["noise_type"] == "'ornstein-uhlenbeck'" and params[label]["noise_std"] == "0.5"
        assert not {"noise_std_final", "noise_std_schedule_steps"} & set(params[label])
    assert "noise_type" not in params["hpg_sac"]
    assert params["hpg_td3_unclipped"]["store_unclipped_actions"] == "True"
    assert "store_unclipped_actions" not in params["hpg_td3"]
    with pytest.raises(SystemExit, match="applies to hpg_td3 arms"):
        lc.suite_command(argparse.Namespace(**{**vars(args), "algos": ["td3"]}), tmp_path)
