"""
rl-zoo3's ``ExperimentManager`` with what sb3_hpg needs (installed into ``rl_zoo3.train`` by
:func:`sb3_hpg.zoo.registration.register`; this module does not import that one):

- ``noise_type: linear-normal`` builds a :class:`~sb3_hpg.LinearNormalActionNoise` (Gaussian exploration noise
  whose SD decays linearly, DrQ-v2 / DHPG) from ``noise_std`` (initial SD), ``noise_std_final`` and
  ``noise_std_schedule_steps`` — rl-zoo3 itself only knows constant ``normal`` / ``ornstein-uhlenbeck`` noise;
- before any env or model is made, the hyper-parameters (yaml entry + ``-params``) and the env kwargs are
  checked against the algorithm, policy, replay buffer and env constructors: an unknown env id in the yaml
  file, an unknown key, a key that belongs on the command line or a string that does not evaluate raise
  :class:`ZooConfigError` with the valid choices, instead of a ``TypeError`` deep inside SB3;
- during ``--optimize``, the ``policy_kwargs`` a sampler returns are merged into the yaml's ``policy_kwargs``
  (rl-zoo3 replaces them, which would drop e.g. the pixel encoder of the yaml file); the same when a stored
  trial is re-trained (``--storage ... --study-name ... --trial-id N``).
"""

from __future__ import annotations

import copy
import difflib
import inspect
import threading
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np
import optuna
import rl_zoo3.exp_manager
import yaml
from gymnasium import spaces
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import ALGOS, get_class_by_name
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_hpg.common.buffers import NStepFrameStackReplayBuffer
from sb3_hpg.common.noise import LinearNormalActionNoise


class ZooConfigError(ValueError):
    """A hyper-parameter file, entry or key that rl-zoo3 / SB3 cannot use; the message says why and what is valid."""


#: Keys that rl-zoo3 consumes itself (never passed to the algorithm)
ZOO_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "env_kwargs",
        "env_wrapper",
        "vec_env_wrapper",
        "frame_stack",
        "normalize",
        "callback",
        "monitor_kwargs",
        "noise_type",
        "noise_std",
    }
)
#: Keys of the ``linear-normal`` exploration noise (sb3_hpg)
LINEAR_NOISE_KEYS = frozenset({"noise_std_final", "noise_std_schedule_steps"})
NOISE_TYPES = ("normal", "ornstein-uhlenbeck", "linear-normal")
#: Constructor arguments that rl-zoo3 sets from its command line: a yaml key would clash with them
RESERVED_KEYS = {
    "env": "--env",
    "seed": "--seed",
    "verbose": "--verbose",
    "device": "--device",
    "tensorboard_log": "-tb / --tensorboard-log",
}
#: ``gymnasium.make`` keyword arguments (rl-zoo3 makes envs with ``spec.make(**env_kwargs)``)
GYM_MAKE_KEYS = frozenset(
    {"max_episode_steps", "autoreset", "apply_api_compatibility", "disable_env_checker", "render_mode"}
)
_POLICY_BUILT_IN = frozenset({"self", "observation_space", "action_space", "lr_schedule"})
_BUFFER_BUILT_IN = frozenset({"self", "buffer_size", "observation_space", "action_space", "device", "n_envs"})


def _suggest(name: str, valid: Iterable[str]) -> str:
    matches = difflib.get_close_matches(name, list(valid), n=3)
    return f" (did you mean {', '.join(repr(m) for m in matches)}?)" if matches else ""


def _parameters(callable_: Callable[..., Any]) -> tuple[set[str], bool]:
    """Named parameters of a callable and whether it takes ``**kwargs``."""
    try:
        signature = inspect.signature(callable_)
    except (TypeError, ValueError):
        return set(), True
    names = {
        name
        for name, param in signature.parameters.items()
        if param.kind in (param.POSITIONAL_OR_KEYWORD, param.KEYWORD_ONLY)
    }
    var_keyword = any(param.kind is param.VAR_KEYWORD for param in signature.parameters.values())
    return names, var_keyword


def _init_parameters(cls: type) -> set[str]:
    """
    The keyword arguments ``cls(...)`` accepts: the named parameters of its ``__init__`` and, while an ``__init__``
    forwards ``**kwargs`` to its base (DBC -> RepresentationSAC -> DrQ), those of the next ``__init__`` in the MRO,
    and the names the class declares in ``extra_keyword_arguments`` (the DHPG algorithms' abstract-side options).
    """
    names: set[str] = set(getattr(cls, "extra_keyword_arguments", ()))
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        params, var_keyword = _parameters(vars(klass)["__init__"])
        names |= params
        if not var_keyword:
            break
    return names


def _forwards_to_object(cls: type) -> bool:
    """Whether every ``__init__`` along the MRO takes ``**kwargs`` (then any keyword may be valid)."""
    for klass in cls.__mro__:
        if "__init__" in vars(klass) and klass is not object and not _parameters(vars(klass)["__init__"])[1]:
            return False
    return True


def _init_defaults(cls: type) -> dict[str, Any]:
    """
    The default values of the keyword arguments of ``cls(...)`` (along the MRO, as :func:`_init_parameters`). A
    ``None`` default that a table of the class fills (``default_tables``: HomomorphicSAC's ``defaults=``) is
    the first table's value, so that its type is checked too.
    """
    defaults: dict[str, Any] = {}
    for table in getattr(cls, "default_tables", {}).values():
        for name, value in table.items():
            if value is not None:
                defaults.setdefault(name, value)
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        try:
            signature = inspect.signature(vars(klass)["__init__"])
        except (TypeError, ValueError):
            break
        for name, param in signature.parameters.items():
            if param.default is not param.empty:
                defaults.setdefault(name, param.default)
        if not any(param.kind is param.VAR_KEYWORD for param in signature.parameters.values()):
            break
    return defaults


def _check_numbers(algo_class: type, hyperparams: dict[str, Any], where: str, overrides: Iterable[str]) -> None:
    """
    A key whose default is a number must not be a string (other than an rl-zoo3 schedule ``lin_<value>``): e.g.
    ``learning_rate: 'fast'`` or a yaml ``1e-4`` (a string in yaml 1.1) would fail only once the model is built.
    """
    for key, default in _init_defaults(algo_class).items():
        value = hyperparams.get(key)
        if isinstance(default, bool) or not isinstance(default, int | float) or not isinstance(value, str):
            continue
        if value.startswith("lin_"):
            continue
        try:
            float(value)
            hint = f" (write {value} without quotes, or !!float {value} in yaml)"
        except ValueError:
            hint = ""
        raise ZooConfigError(
            f"{key}={value!r} in {_where(key, where, overrides)}: expected a number (the default is {default!r}), "
            f"got a string{hint}"
        )


def _check_keys(keys: Iterable[str], valid: set[str], what: str, where: str) -> None:
    unknown = sorted(set(keys) - valid)
    if unknown:
        details = "; ".join(f"{key!r}{_suggest(key, valid)}" for key in unknown)
        raise ZooConfigError(f"Unknown {what} in {where}: {details}. Valid: {', '.join(sorted(valid))}")


def _where(key: str, where: str, overrides: Iterable[str]) -> str:
    return "-params" if key in overrides else where


def eval_in_zoo_namespace(value: str, key: str, where: str) -> Any:
    """Evaluate a yaml string as rl-zoo3 does (``eval`` in ``rl_zoo3.exp_manager``'s globals)."""
    try:
        return eval(value, vars(rl_zoo3.exp_manager))
    except Exception as error:
        from sb3_hpg.zoo.algos import EVAL_NAMESPACE

        raise ZooConfigError(
            f"{key}={value!r} in {where} could not be evaluated ({type(error).__name__}: {error}). rl-zoo3 "
            f"evaluates this string as Python; besides rl-zoo3's own names (nn, th, np, ...), sb3-hpg defines: "
            f"{', '.join(sorted(EVAL_NAMESPACE))}."
        ) from error


def resolve_policy_class(algo_class: type, policy: Any, where: str) -> type | None:
    """The policy class a yaml ``policy`` value selects (alias or dotted path), as rl-zoo3 / SB3 resolve it."""
    if isinstance(policy, type):
        return policy
    if not isinstance(policy, str):
        raise ZooConfigError(f"policy must be a string in {where}, got {policy!r}")
    if "." in policy:
        try:
            return get_class_by_name(policy)
        except (ImportError, AttributeError) as error:
            raise ZooConfigError(f"policy {policy!r} in {where} could not be imported: {error}") from error
    aliases = getattr(algo_class, "policy_aliases", {})
    if policy not in aliases:
        raise ZooConfigError(
            f"Unknown policy {policy!r} for {algo_class.__name__} in {where}{_suggest(policy, aliases)}; "
            f"valid: {', '.join(sorted(aliases))} (or a dotted path to a policy class)"
        )
    return aliases[policy]


def check_hyperparams(algo: str, hyperparams: dict[str, Any], where: str, overrides: Iterable[str] = ()) -> None:
    """
    Check one yaml entry (after ``-params``) against the constructors it will be passed to.

    :param algo: rl-zoo3 algorithm name (a key of ``ALGOS``)
    :param hyperparams: the entry, as read by ``read_hyperparameters``
    :param where: where the entry comes from, for the messages
    :param overrides: the keys set on the command line (``-params``), named as such in the messages
    :raises ZooConfigError: unknown or misplaced key, unknown policy, string that does not evaluate
    """
    overrides = set(overrides)
    if not isinstance(hyperparams, dict):
        raise ZooConfigError(f"The entry in {where} must be a mapping of hyper-parameters, got {hyperparams!r}")
    algo_class = ALGOS[algo]
    for key, flag in RESERVED_KEYS.items():
        if key in hyperparams:
            raise ZooConfigError(
                f"{key!r} in {_where(key, where, overrides)} is set by rl-zoo3's own command-line flag {flag}; "
                "remove it there"
            )
    algo_keys = _init_parameters(algo_class)
    algo_keys -= {"self", "_init_setup_model", *RESERVED_KEYS}
    valid = algo_keys | ZOO_KEYS | LINEAR_NOISE_KEYS
    for origin in sorted({_where(key, where, overrides) for key in hyperparams}):
        keys = [key for key in hyperparams if _where(key, where, overrides) == origin]
        _check_keys(keys, valid, f"{algo} hyper-parameter", origin)
    _check_numbers(algo_class, hyperparams, where, overrides)
    if "policy" not in hyperparams:
        raise ZooConfigError(f"{where} does not set 'policy' (e.g. policy: MlpPolicy or CnnPolicy)")
    if "n_timesteps" not in hyperparams:
        raise ZooConfigError(f"{where} does not set 'n_timesteps' (rl-zoo3 needs it; -n overrides it)")

    noise_type = hyperparams.get("noise_type")
    if noise_type is not None:
        if str(noise_type).strip() not in NOISE_TYPES:
            raise ZooConfigError(f"Unknown noise_type {noise_type!r} in {where}; valid: {', '.join(NOISE_TYPES)}")
        if "noise_std" not in hyperparams:
            raise ZooConfigError(f"noise_type {noise_type!r} in {where} needs noise_std")
    if noise_type is None or str(noise_type).strip() != "linear-normal":
        for key in LINEAR_NOISE_KEYS & set(hyperparams):
            raise ZooConfigError(f"{key!r} in {where} is only used with noise_type: linear-normal")

    policy_class = resolve_policy_class(algo_class, hyperparams["policy"], _where("policy", where, overrides))
    policy_kwargs = hyperparams.get("policy_kwargs")
    origin = _where("policy_kwargs", where, overrides)
    if isinstance(policy_kwargs, str):
        policy_kwargs = eval_in_zoo_namespace(policy_kwargs, "policy_kwargs", origin)
    if policy_kwargs is not None:
        if not isinstance(policy_kwargs, dict):
            raise ZooConfigError(f"policy_kwargs in {origin} must be a dict, got {policy_kwargs!r}")
        names, var_keyword = _parameters(policy_class)
        if var_keyword:  # an __init__ that forwards **kwargs to its base: the bases' names, if the chain ends
            names, var_keyword = _init_parameters(policy_class), _forwards_to_object(policy_class)
        if not var_keyword:
            _check_keys(
                policy_kwargs, names - _POLICY_BUILT_IN, f"policy_kwargs key of {policy_class.__name__}", origin
            )

    buffer_class = hyperparams.get("replay_buffer_class")
    origin = _where("replay_buffer_class", where, overrides)
    if isinstance(buffer_class, str):
        buffer_class = eval_in_zoo_namespace(buffer_class, "replay_buffer_class", origin)
    if buffer_class is not None and not isinstance(buffer_class, type):
        raise ZooConfigError(f"replay_buffer_class in {origin} must be a class, got {buffer_class!r}")
    buffer_kwargs = hyperparams.get("replay_buffer_kwargs")
    origin = _where("replay_buffer_kwargs", where, overrides)
    if isinstance(buffer_kwargs, str):
        buffer_kwargs = eval_in_zoo_namespace(buffer_kwargs, "replay_buffer_kwargs", origin)
    if buffer_kwargs is not None:
        if not isinstance(buffer_kwargs, dict):
            raise ZooConfigError(f"replay_buffer_kwargs in {origin} must be a dict, got {buffer_kwargs!r}")
        if buffer_class is not None:
            names, var_keyword = _parameters(buffer_class)
            if not var_keyword:
                _check_keys(
                    buffer_kwargs,
                    names - _BUFFER_BUILT_IN,
                    f"replay_buffer_kwargs key of {buffer_class.__name__}",
                    origin,
                )


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any] | None, where: str) -> None:
    """Check env kwargs against the env's constructor (and ``gymnasium.make``'s own keyword arguments)."""
    if not env_kwargs:
        return
    if not isinstance(env_kwargs, dict):
        raise ZooConfigError(f"env_kwargs in {where} must be a dict, got {env_kwargs!r}")
    spec = gym.spec(env_id)
    try:
        creator = (
            gym.envs.registration.load_env_creator(spec.entry_point)
            if isinstance(spec.entry_point, str)
            else spec.entry_point
        )
    except Exception:  # let gymnasium report an entry point that does not import
        return
    names, var_keyword = _parameters(creator)
    if not var_keyword:
        _check_keys(env_kwargs, (names - {"self"}) | GYM_MAKE_KEYS, f"env kwarg of {env_id}", where)


def check_config_has_env(config: str, algo: str, env_id: str, is_atari: bool) -> None:
    """Raise :class:`ZooConfigError` when a yaml file has no entry for ``env_id`` (with close matches)."""
    if not (config.endswith(".yml") or config.endswith(".yaml")):
        return
    try:
        with open(config) as file:
            entries = yaml.safe_load(file)
    except FileNotFoundError as error:
        raise ZooConfigError(f"Hyper-parameter file {config} not found (algo {algo})") from error
    except yaml.YAMLError as error:
        raise ZooConfigError(f"Hyper-parameter file {config} is not valid yaml: {error}") from error
    if not isinstance(entries, dict):
        raise ZooConfigError(f"Hyper-parameter file {config} must map env ids to hyper-parameters")
    if env_id in entries or "default" in entries or (is_atari and "atari" in entries):
        return
    env_ids = sorted(key for key in entries if isinstance(key, str) and not key.startswith("_"))
    raise ZooConfigError(
        f"No hyper-parameters for {env_id} in {config} (algo {algo}){_suggest(env_id, env_ids)}. "
        f"It has entries for {len(env_ids)} envs: {', '.join(env_ids)}. "
        "Pass another file with -conf, or add an entry."
    )


# ---------------------------------------------------------------------------- Optuna


_optimize_context = threading.local()


class _MergePolicyKwargs:
    """Wraps an rl-zoo3 sampler: its ``policy_kwargs`` are merged into the yaml's (set by the running objective)."""

    def __init__(self, sampler: Callable[..., dict[str, Any]]) -> None:
        self.sampler = sampler

    def __call__(self, trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        sampled = self.sampler(trial, n_actions, n_envs, additional_args)
        base = getattr(_optimize_context, "policy_kwargs", None)
        if base and isinstance(sampled.get("policy_kwargs"), dict):
            sampled = {**sampled, "policy_kwargs": {**base, **sampled["policy_kwargs"]}}
        return sampled


def install_sampler_wrappers(samplers: dict[str, Callable[..., dict[str, Any]]]) -> None:
    """Wrap every sampler of rl-zoo3's ``HYPERPARAMS_SAMPLER`` once (see :class:`_MergePolicyKwargs`)."""
    for algo, sampler in list(samplers.items()):
        if not isinstance(sampler, _MergePolicyKwargs):
            samplers[algo] = _MergePolicyKwargs(sampler)


# ---------------------------------------------------------------------------- the manager


class _TrialPolicyKwargs(dict):
    """``policy_kwargs`` of a stored Optuna trial (to be merged into the yaml's, see ``read_hyperparameters``)."""


class HPGExperimentManager(ExperimentManager):
    """rl-zoo3's experiment manager plus the checks, the scheduled noise and the Optuna merges described above."""

    def load_trial(
        self, storage: str, study_name: str, trial_id: int | None = None, convert: bool = True
    ) -> dict[str, Any]:
        params = super().load_trial(storage, study_name, trial_id, convert)
        if convert and isinstance(params.get("policy_kwargs"), dict):
            params = {**params, "policy_kwargs": _TrialPolicyKwargs(params["policy_kwargs"])}
        return params

    def _yaml_policy_kwargs(self) -> str | dict[str, Any] | None:
        if not (self.config.endswith(".yml") or self.config.endswith(".yaml")):
            return None
        with open(self.config) as file:
            entries = yaml.safe_load(file)
        entry = entries.get(self.env_name.gym_id, entries.get("default", {}))
        return entry.get("policy_kwargs") if isinstance(entry, dict) else None

    def _merge_trial_policy_kwargs(self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any]) -> None:
        """A re-trained trial (``--trial-id``) keeps the yaml's policy_kwargs, updated by the sampled ones."""
        sampled = hyperparams.get("policy_kwargs")
        if not isinstance(sampled, _TrialPolicyKwargs):
            return
        base = self._yaml_policy_kwargs()
        base_dict = eval_in_zoo_namespace(base, "policy_kwargs", self.config) if isinstance(base, str) else base
        hyperparams["policy_kwargs"] = {**(base_dict or {}), **sampled}
        if isinstance(base, str):  # keep config.yml readable and evaluable by rl-zoo3
            saved_hyperparams["policy_kwargs"] = f"{{**{base}, **{dict(sampled)!r}}}"
        else:
            saved_hyperparams["policy_kwargs"] = {**(base or {}), **sampled}

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        check_config_has_env(self.config, self.algo, self.env_name.gym_id, self._is_atari)
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        self._merge_trial_policy_kwargs(hyperparams, saved_hyperparams)
        where = f"{self.config} [{self.env_name.gym_id}]"
        check_hyperparams(self.algo, hyperparams, where, overrides=self.custom_hyperparams or ())
        env_kwargs = hyperparams.get("env_kwargs") or self.env_kwargs
        check_env_kwargs(self.env_name.gym_id, env_kwargs, where if hyperparams.get("env_kwargs") else "--env-kwargs")
        if self._eval_env_kwargs_args:
            check_env_kwargs(self.env_name.gym_id, self._eval_env_kwargs_args, "--eval-env-kwargs")
        return hyperparams, saved_hyperparams

    def _preprocess_action_noise(
        self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any], env: VecEnv
    ) -> dict[str, Any]:
        noise_type = hyperparams.get("noise_type")
        if noise_type is not None and str(noise_type).strip() == "linear-normal":
            if not isinstance(env.action_space, spaces.Box):
                raise ZooConfigError(f"noise_type linear-normal needs a Box action space, got {env.action_space}")
            self.n_actions = env.action_space.shape[0]
            noise = LinearNormalActionNoise(
                mean=np.zeros(self.n_actions, dtype=np.float32),
                initial_sigma=float(hyperparams.pop("noise_std")),
                final_sigma=float(hyperparams.pop("noise_std_final", 0.1)),
                schedule_steps=int(hyperparams.pop("noise_std_schedule_steps", 100_000)),
            )
            del hyperparams["noise_type"]
            hyperparams["action_noise"] = noise
            print(f"Applying {noise!r}")
        self._add_frame_layout(hyperparams, env)
        return super()._preprocess_action_noise(hyperparams, saved_hyperparams, env)

    @staticmethod
    def _add_frame_layout(hyperparams: dict[str, Any], env: VecEnv) -> None:
        """
        Give an ``NStepFrameStackReplayBuffer`` the frame layout the env declares, for every algorithm: SB3's own
        TD3 / SAC (the ``td3``, ``sac``, ``drqv2`` baselines) do not look for it, and would store each observation
        whole. The observation space is the one SB3 will see (after its automatic ``VecTransposeImage``).
        """
        buffer_class = hyperparams.get("replay_buffer_class")
        if not (isinstance(buffer_class, type) and issubclass(buffer_class, NStepFrameStackReplayBuffer)):
            return
        wrapped = BaseAlgorithm._wrap_env(env, verbose=0, monitor_wrapper=False)
        hyperparams["replay_buffer_kwargs"] = buffer_class.with_env_frame_layout(
            hyperparams.get("replay_buffer_kwargs") or {}, wrapped, wrapped.observation_space
        )

    def objective(self, trial: optuna.Trial) -> float:
        hyperparams = self._hyperparams
        policy_kwargs = hyperparams.get("policy_kwargs")
        _optimize_context.policy_kwargs = dict(policy_kwargs) if isinstance(policy_kwargs, dict) else None
        if isinstance(hyperparams.get("action_noise"), LinearNormalActionNoise):
            # every trial starts the exploration schedule afresh (the noise object counts its calls)
            self._hyperparams = {**hyperparams, "action_noise": copy.deepcopy(hyperparams["action_noise"])}
        try:
            return super().objective(trial)
        finally:
            _optimize_context.policy_kwargs = None
            self._hyperparams = hyperparams
