"""
rl-zoo3 integration: the ``sb3-hpg`` command line (train / optimize / enjoy / record-video / plot), see
:mod:`sb3_hpg.zoo.cli`. :func:`register` adds ``hpg_td3``, ``hpg_sac`` and ``drqv2`` to rl-zoo3 for use from
Python. Nothing else in sb3_hpg imports this package (it imports rl-zoo3 and Optuna).
"""

from sb3_hpg.zoo.registration import default_config, hyperparams_dir, register

__all__ = ["default_config", "hyperparams_dir", "register"]
