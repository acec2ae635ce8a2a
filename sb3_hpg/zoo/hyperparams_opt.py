"""
Optuna search spaces of ``hpg_td3`` and ``hpg_sac`` for rl-zoo3's ``--optimize`` (``sb3-hpg optimize``).

Each sampler has rl-zoo3's signature ``(trial, n_actions, n_envs, additional_args) -> hyperparams`` and each
converter turns a trial's ``params`` back into hyper-parameters (rl-zoo3 uses it to re-train a stored trial,
``--storage ... --study-name ... --trial-id N``). The sampled values replace the yaml's; the sampled
``policy_kwargs`` keys are merged into the yaml's ``policy_kwargs`` (encoder, ``net_arch``, ... are kept, see
:class:`~sb3_hpg.zoo.exp_manager.HPGExperimentManager`). Everything not listed stays as in the yaml file
(the paper's settings).

Search space (both algorithms):

============================  =====================================================================
``learning_rate``             log-uniform [1e-5, 1e-3] (every network optimiser; paper: 1e-4)
``lax_loss_coef``             log-uniform [1e-2, 10] (lax bisimulation loss weight; default 1)
``transition_loss_coef``      log-uniform [1e-2, 10] (abstract transition loss weight; default 1)
``reward_loss_coef``          log-uniform [1e-2, 10] (abstract reward loss weight; default 1)
``abstract_state_dim``        {8, 16, 32, 50, 64} (policy_kwargs; paper: 50)
``abstract_action_dim``       TD3: {|A|, 2|A|, 50} (the deterministic HPG theorem wants |Ā| = |A|, the
                              authors' deterministic agent uses 50); SAC: {1, ceil(|A|/2), |A|} (the
                              stochastic theorem allows action collapse) — policy_kwargs
============================  =====================================================================

``hpg_sac`` adds ``abstract_policy`` ({``"pushforward"``, ``"separate"``}), with ``"separate"`` the
``lifting_coef`` (log-uniform [1, 1000], the policy-lifting weight; authors: 100), and
``ent_coef_learning_rate`` (log-uniform [1e-3, 0.3], the temperature learning rate; authors: 0.1).
"""

from __future__ import annotations

import math
from typing import Any

import optuna

ABSTRACT_STATE_DIMS = (8, 16, 32, 50, 64)
_LOSS_COEFS = ("lax_loss_coef", "transition_loss_coef", "reward_loss_coef")


def _choices(values: list[int]) -> list[int]:
    return sorted({int(v) for v in values if v >= 1})


def td3_abstract_action_dims(n_actions: int) -> list[int]:
    """Candidate abstract action dimensions of ``hpg_td3``: |A|, 2|A| and 50 (the authors' default)."""
    return _choices([n_actions, 2 * n_actions, 50])


def sac_abstract_action_dims(n_actions: int) -> list[int]:
    """Candidate abstract action dimensions of ``hpg_sac``: 1, ceil(|A|/2) and |A| (action collapse allowed)."""
    return _choices([1, math.ceil(n_actions / 2), n_actions])


def _sample_common(trial: optuna.Trial, abstract_action_dims: list[int]) -> dict[str, Any]:
    params: dict[str, Any] = {"learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True)}
    for name in _LOSS_COEFS:
        params[name] = trial.suggest_float(name, 1e-2, 10.0, log=True)
    params["abstract_state_dim"] = trial.suggest_categorical("abstract_state_dim", list(ABSTRACT_STATE_DIMS))
    params["abstract_action_dim"] = trial.suggest_categorical("abstract_action_dim", abstract_action_dims)
    return params


def convert_hpg_td3_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """A trial's ``params`` -> hyper-parameters of ``HomomorphicTD3`` (abstract dimensions in ``policy_kwargs``)."""
    hyperparams = dict(sampled_params)
    policy_kwargs = {}
    for name in ("abstract_state_dim", "abstract_action_dim"):
        if name in hyperparams:
            policy_kwargs[name] = int(hyperparams.pop(name))
    if policy_kwargs:
        hyperparams["policy_kwargs"] = policy_kwargs
    return hyperparams


def convert_hpg_sac_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """A trial's ``params`` -> hyper-parameters of ``HomomorphicSAC``."""
    return convert_hpg_td3_params(sampled_params)


def sample_hpg_td3_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Sampler of ``hpg_td3``: learning rate, homomorphism loss weights, abstract dimensions."""
    return convert_hpg_td3_params(_sample_common(trial, td3_abstract_action_dims(n_actions)))


def sample_hpg_sac_params(
    trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """Sampler of ``hpg_sac``: the ``hpg_td3`` space + abstract policy (+ lifting weight) + temperature lr."""
    params = _sample_common(trial, sac_abstract_action_dims(n_actions))
    params["abstract_policy"] = trial.suggest_categorical("abstract_policy", ["pushforward", "separate"])
    if params["abstract_policy"] == "separate":  # the lifting loss exists only with a separate pi_bar
        params["lifting_coef"] = trial.suggest_float("lifting_coef", 1.0, 1000.0, log=True)
    params["ent_coef_learning_rate"] = trial.suggest_float("ent_coef_learning_rate", 1e-3, 0.3, log=True)
    return convert_hpg_sac_params(params)
