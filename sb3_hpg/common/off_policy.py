"""Training machinery shared by HomomorphicTD3 and HomomorphicSAC (mixed into SB3's TD3 / SAC)."""

import contextlib
import dataclasses
import io
import json
import numbers
import pathlib
import warnings
import zipfile
from collections import defaultdict
from collections.abc import Iterable, Iterator
from difflib import get_close_matches
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.utils import polyak_update
from torch.nn import functional as F
from torch.profiler import record_function

from sb3_hpg.common.augmentation import random_shift
from sb3_hpg.common.buffers import NStepFrameStackReplayBuffer
from sb3_hpg.common.homomorphism import (
    HomomorphismLosses,
    action_image,
    action_image_width,
    action_jacobian_min_singular_value,
    action_probe_points,
)
from sb3_hpg.common.policies import check_observation_space
from sb3_hpg.common.precision import MIXED_PRECISION_MODES, autocast, check_mixed_precision
from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples, TrainLogs


class NonFiniteError(ValueError):
    """A non-finite value where training needs finite ones (an env's reward or observation, a loss, ...)."""


def saved_algorithm(path: str | pathlib.Path | io.BufferedIOBase) -> tuple[str | None, str | None]:
    """
    The algorithm class name (this package's saves) and the policy class name of an SB3 zip, read from its ``data``
    member without loading the weights; ``None`` where the zip does not say.
    """
    if isinstance(path, (str, pathlib.Path)):
        path = pathlib.Path(path)
        if not path.is_file():
            path = path.with_name(path.name + ".zip")  # as SB3's open_path
        if not path.is_file() or not zipfile.is_zipfile(path):
            return None, None
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    else:
        position = path.tell()
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
        path.seek(position)
    policy_class = data.get("policy_class")
    policy_name = None
    if isinstance(policy_class, dict):
        policy_name = policy_class.get("__module__", "") + "." + str(policy_class.get(":type:", ""))
        try:
            from stable_baselines3.common.save_util import json_to_data

            policy_name = json_to_data(json.dumps({"policy_class": policy_class}))["policy_class"].__qualname__
        except Exception:  # not loadable here: the caller falls back to SB3's own error
            policy_name = None
    algorithm = data.get("saved_algorithm")
    return (algorithm if isinstance(algorithm, str) else None), policy_name


def check_keyword_arguments(algorithm: str, kwargs: dict[str, Any], accepted: Iterable[str]) -> None:
    """
    Raise a ``TypeError`` naming ``algorithm`` (not the base class the keywords travel on to) for the first keyword
    argument not in ``accepted``, with the closest accepted names and, where the name is another of this package's
    algorithms' arguments, which.
    """
    accepted = set(accepted)
    unknown = sorted(set(kwargs) - accepted)
    if not unknown:
        return
    name = unknown[0]
    own = _package_algorithm_arguments().get(algorithm, set())
    known = accepted | own | {field.name for field in dataclasses.fields(AbstractSideOptions)}
    close = get_close_matches(name, sorted(known), 3)
    hints = [f"did you mean {' or '.join(map(repr, close))}?"] if close else []
    others = [other for other, names in _package_algorithm_arguments().items() if name in names and other != algorithm]
    if others:
        hints.append(f"{name!r} is an argument of {', '.join(others)}")
    raise TypeError(
        f"{algorithm}() got an unexpected keyword argument {name!r}" + (f"; {'; '.join(hints)}" if hints else "")
    )


def _package_algorithm_arguments() -> dict[str, set[str]]:
    """The constructor arguments (their own and their base classes') of this package's algorithms imported so far."""
    import inspect

    arguments: dict[str, set[str]] = {}
    pending = list(EncodedOffPolicyMixin.__subclasses__())
    while pending:
        algorithm = pending.pop()
        pending.extend(algorithm.__subclasses__())
        if not algorithm.__module__.startswith("sb3_hpg.") or not getattr(algorithm, "policy_aliases", None):
            continue
        arguments[algorithm.__name__] = {
            parameter
            for klass in algorithm.__mro__
            if "__init__" in vars(klass)
            for parameter in inspect.signature(klass.__init__).parameters
            if parameter not in ("self", "kwargs", "args")
        }
    return dict(sorted(arguments.items()))


def check_interval(name: str, value: Any) -> int:
    """An update interval: an integer >= 1 (in gradient steps)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1 (in gradient steps), got {value!r}")
    return int(value)


class EncodedBatch(NamedTuple):
    """
    A replay batch after augmentation and encoding: every encoder runs once per batch.

    :param observations: o_t (augmented), for an actor with its own encoder
    :param next_observations: o_{t+k} (augmented), for a target actor with its own encoder
    :param actions: a_t
    :param rewards: n-step return
    :param dones: termination inside the n-step window
    :param discounts: gamma^k of the bootstrap term
    :param one_step_rewards: r_t
    :param one_step_dones: termination of t -> t+1
    :param features: s_t = E(o_t), with gradient into the online encoder
    :param next_features: s_{t+k} = E_targ(o_{t+k}), no gradient
    :param one_step_next_features: s_{t+1} = E_targ(o_{t+1}), no gradient (``None`` where no loss reads it)
    :param one_step_next_observations: o_{t+1} (augmented as the target encoder read it), for a decoder's target
    """

    observations: th.Tensor
    next_observations: th.Tensor
    actions: th.Tensor
    rewards: th.Tensor
    dones: th.Tensor
    discounts: th.Tensor
    one_step_rewards: th.Tensor
    one_step_dones: th.Tensor
    features: th.Tensor
    next_features: th.Tensor
    one_step_next_features: th.Tensor | None
    one_step_next_observations: th.Tensor


class CriticLosses(NamedTuple):
    """
    The abstract side's losses of the critic step of one batch (stepped with the actual critic's TD loss).

    :param critic: the actual critic's TD loss (``None`` where only the abstract side's losses were computed)
    :param abstract_critic: TD loss of the abstract critic (n-step target, detached abstract inputs)
    :param homomorphism: weighted sum of the homomorphism losses
    :param homomorphism_parts: the individual homomorphism losses and f(s), g(s, a)
    :param q_values: Q_1(s, a) of the batch
    :param abstract_q_values: Q_bar_1(f(s), g(s, a)) of the batch
    """

    abstract_critic: th.Tensor
    homomorphism: th.Tensor
    homomorphism_parts: HomomorphismLosses
    q_values: th.Tensor
    abstract_q_values: th.Tensor
    critic: th.Tensor | None = None


class EncodedOffPolicyMixin:
    """
    The batch path every off-policy algorithm of this package shares (DHPG and the representation-learning
    baselines): the replay buffer with 1-step and n-step fields, DrQ augmentation (``augment_images``), one
    online encoder pass and one target-encoder pass per observation batch, the clipped TD loss, Polyak
    averaging of each online parameter once, and logging of the means of a ``train()`` call. Mixed in before
    SB3's ``TD3`` / ``SAC``; what an algorithm adds (homomorphism, bisimulation, reconstruction...) comes from
    a subclass of this mixin.
    """

    # Provided by SB3's OffPolicyAlgorithm / the algorithm
    policy: Any
    observation_space: spaces.Space
    replay_buffer: Any
    replay_buffer_class: Any
    replay_buffer_kwargs: dict[str, Any]
    policy_kwargs: dict[str, Any]
    n_steps: int
    gamma: float
    tau: float
    batch_size: int
    logger: Any

    #: the tables of defaults that ``defaults=`` chooses from, ``{"paper": {...}, "states": {...}, ...}``: each maps
    #: keyword arguments (``policy_kwargs`` too: merged under the user's) to the value used where none is given
    default_tables: ClassVar[dict[str, dict[str, Any]]] = {}
    #: the tables ``defaults="auto"`` picks: (for image observations, for other observations)
    auto_default_tables: ClassVar[tuple[str, str]] = ("paper", "states")

    @classmethod
    def _default_table(cls, defaults: str, env: Any, verbose: int) -> tuple[Any, dict[str, Any]]:
        """
        The env (made if given by id) and the table of defaults ``defaults`` names: ``"auto"`` is the first of
        ``auto_default_tables`` for image observations and the second otherwise (the first without an env:
        ``load()``, where the saved values replace every table value).
        """
        choices = ("auto", *cls.default_tables)
        if not isinstance(defaults, str) or defaults not in choices:
            raise ValueError(f"defaults must be one of {choices}, got {defaults!r}")
        env = maybe_make_env(env, verbose) if env is not None else None
        if defaults == "auto":
            images = env is None or is_image_space(env.observation_space, check_channels=False)
            defaults = cls.auto_default_tables[0] if images else cls.auto_default_tables[1]
        return env, cls.default_tables[defaults]

    @staticmethod
    def _fill_from_table(table: dict[str, Any], kwargs: dict[str, Any]) -> None:
        """
        Fill the keyword arguments not given (absent from ``kwargs``) from a table of defaults; a table's
        ``policy_kwargs`` go under the user's (a key the user gives wins). An algorithm whose signature has a
        ``None`` default for a table's argument drops the ``None`` values from ``kwargs`` first.
        """
        for name, value in table.items():
            if name == "policy_kwargs":
                kwargs["policy_kwargs"] = {**value, **(kwargs.get("policy_kwargs") or {})}
            else:
                kwargs.setdefault(name, value)

    @staticmethod
    def _check_env_spaces(env: Any, verbose: int, algorithm: str) -> Any:
        """
        Make the env (if given by id) and reject unsupported spaces with a message naming the problem,
        before SB3's generic checks (which would suggest a ``MultiInputPolicy`` these algorithms do not have).
        """
        if env is None:
            return env
        env = maybe_make_env(env, verbose)
        if not isinstance(env.action_space, spaces.Box):
            raise ValueError(
                f"{algorithm} needs a continuous (Box) action space, got {env.action_space}: "
                "discrete actions are not supported (the HPG theorems are for continuous actions)."
            )
        check_observation_space(env.observation_space, algorithm)
        return env

    def learn(self, total_timesteps: int, *args: Any, **kwargs: Any) -> Any:
        """SB3's ``learn`` after a check of ``total_timesteps``: an integer >= 0 (``1e5`` is fine, ``-5`` or
        ``1.5`` raise ``ValueError``; SB3 itself would run nothing, or round). ``tb_log_name`` defaults to the
        class name. A call that ends before the model's first gradient step (every step so far within
        ``learning_starts``: the replay buffer filled, no network trained) says so with a ``UserWarning``."""
        if (
            isinstance(total_timesteps, bool)
            or not isinstance(total_timesteps, (int, float, np.integer, np.floating))
            or not np.isfinite(total_timesteps)
            or total_timesteps != int(total_timesteps)
            or total_timesteps < 0
        ):
            raise ValueError(f"total_timesteps must be an integer >= 0, got {total_timesteps!r}")
        if len(args) < 3 and "tb_log_name" not in kwargs:  # (callback, log_interval, tb_log_name, ...)
            kwargs["tb_log_name"] = type(self).__name__
        result = super().learn(int(total_timesteps), *args, **kwargs)  # type: ignore[misc]
        self._warn_if_nothing_trained(int(total_timesteps))
        return result

    def _warn_if_nothing_trained(self, total_timesteps: int) -> None:
        """The warning of :meth:`learn` when no gradient step has been made yet (see there)."""
        if getattr(self, "_n_updates", 0) > 0:
            return
        starts = int(getattr(self, "learning_starts", 0))
        done = int(getattr(self, "num_timesteps", 0))
        call = f"{type(self).__name__}.learn(total_timesteps={total_timesteps}) ended at {done} env steps"
        if done <= starts:
            message = (
                f"{call}, before the first update: nothing was trained (learning_starts={starts}: updates start "
                f"after the first {starts} steps, which only fill the replay buffer). Train with total_timesteps > "
                f"{starts} (more steps, or learn(..., reset_num_timesteps=False) to continue), or pass a smaller "
                "learning_starts."
            )
        else:
            message = (
                f"{call}, past learning_starts={starts}, without an update: nothing was trained (train_freq="
                f"{getattr(self, 'train_freq', None)}, gradient_steps={getattr(self, 'gradient_steps', None)})."
            )
        warnings.warn(message, UserWarning, stacklevel=3)

    @classmethod
    def load(cls, path: Any, *args: Any, **kwargs: Any) -> Any:
        """
        SB3's ``load``, refusing a zip of another algorithm with a ``ValueError`` that names both (SB3 itself would
        build this class around the other's policy, or fail later with an unrelated message).
        """
        saved, policy_name = saved_algorithm(path)
        if saved is not None and saved != cls.__name__:
            raise ValueError(f"{path} holds a {saved} model: load it with {saved}.load, not {cls.__name__}.load")
        if saved is None and policy_name is not None:  # a zip of SB3's own algorithms (or an older save)
            known = {policy.__qualname__ for policy in cls.policy_aliases.values()}  # type: ignore[attr-defined]
            if policy_name not in known:
                raise ValueError(
                    f"{path} holds a model with the policy {policy_name}, not one of {cls.__name__}'s "
                    f"({', '.join(sorted(known))}): load it with the algorithm that saved it"
                )
        return super().load(path, *args, **kwargs)  # type: ignore[misc]

    def save(self, *args: Any, **kwargs: Any) -> None:
        """SB3's ``save``; the zip also records the algorithm's class name (``load`` checks it)."""
        self.saved_algorithm = type(self).__name__
        super().save(*args, **kwargs)  # type: ignore[misc]

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """SB3's, after a check that the env's reward, observation and the action are finite (``check_finite``)."""
        if getattr(self, "check_finite", True):
            step = self.num_timesteps  # type: ignore[attr-defined]
            for name, value in (("reward", reward), ("observation", new_obs), ("action", buffer_action)):
                array = np.asarray(value)
                if array.dtype.kind == "f" and not np.isfinite(array).all():
                    where = np.argwhere(~np.isfinite(array))[0]
                    raise NonFiniteError(
                        f"The env returned a non-finite {name} ({array[tuple(where)]} at index {tuple(where.tolist())}) "
                        f"at env step {step}: training on it would turn every network into NaN. Find where with "
                        "SB3's VecCheckNan wrapper, or pass check_finite=False to train on anyway."
                    )
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)  # type: ignore[misc]

    def _init_encoded(
        self,
        *,
        n_steps: int,
        batch_size: int,
        tau: float,
        augment_images: bool | None,
        augmentation_pad: int,
        mixed_precision: str | None = None,
        target_encoder: bool = True,
        check_finite: bool = True,
    ) -> None:
        """Store and check the batch-path hyper-parameters (called from ``__init__`` before ``_setup_model``)."""
        #: the latest value of every key logged by ``train()`` (empty until the first update)
        self.last_train_logs: dict[str, float] = {}
        self.target_encoder = bool(target_encoder)
        self.check_finite = bool(check_finite)
        if mixed_precision not in MIXED_PRECISION_MODES:
            raise ValueError(f"mixed_precision must be one of {MIXED_PRECISION_MODES}, got {mixed_precision!r}")
        self.mixed_precision = mixed_precision
        if int(n_steps) != n_steps or n_steps < 1:
            raise ValueError(f"n_steps must be an integer >= 1 (1 gives plain TD targets), got {n_steps}")
        learning_starts = self.learning_starts  # type: ignore[attr-defined]
        if isinstance(learning_starts, bool) or int(learning_starts) != learning_starts or learning_starts < 0:
            raise ValueError(
                f"learning_starts must be an integer >= 0 (env steps before the first update), got {learning_starts!r}"
            )
        if batch_size < 2:
            raise ValueError(f"batch_size must be >= 2, got {batch_size}")
        if not 0.0 <= tau <= 1.0:
            raise ValueError(f"tau must be in [0, 1], got {tau}")
        if augmentation_pad < 0:
            raise ValueError(f"augmentation_pad must be >= 0, got {augmentation_pad}")
        self.augment_images = augment_images
        self.augmentation_pad = int(augmentation_pad)
        self.policy_kwargs = dict(self.policy_kwargs)  # never mutate the caller's dict
        for key, value in self._algorithm_policy_kwargs().items():
            if self.policy_kwargs.get(key, value) != value:
                raise ValueError(
                    f"Inconsistent {key}: {value!r} for the algorithm, {self.policy_kwargs[key]!r} in policy_kwargs; "
                    "set it once, on the algorithm."
                )

    def _algorithm_policy_kwargs(self) -> dict[str, Any]:
        """
        Algorithm options that also shape the policy's networks. They are handed to the policy when it is built,
        never written into ``self.policy_kwargs``: the saved ``policy_kwargs`` stay the user's, so that
        ``load(path, policy_kwargs=<the same dict>)`` works as in SB3.
        """
        return {}

    # ------------------------------------------------------------------ setup

    def _setup_model(self) -> None:
        images = is_image_space(self.observation_space, check_channels=False)
        if self.augment_images is None:
            self.augment_images = images
        elif self.augment_images and not images:
            raise ValueError(
                f"augment_images=True needs image observations (uint8 (C, H, W)), got {self.observation_space}"
            )
        if self.replay_buffer_class is None:
            self.replay_buffer_class = NStepFrameStackReplayBuffer
        if not (
            isinstance(self.replay_buffer_class, type)
            and issubclass(self.replay_buffer_class, NStepFrameStackReplayBuffer)
        ):
            raise ValueError(
                f"{type(self).__name__} needs a replay buffer that returns the 1-step and the n-step transition "
                f"in each sample (NStepFrameStackReplayBuffer or a subclass), got {self.replay_buffer_class}"
            )
        self.replay_buffer_kwargs = dict(self.replay_buffer_kwargs)  # never mutate the caller's dict
        self.replay_buffer_kwargs = self.replay_buffer_class.with_env_frame_layout(
            self.replay_buffer_kwargs, self.env, self.observation_space
        )
        for key, value in [("n_steps", self.n_steps), ("gamma", self.gamma)]:
            if self.replay_buffer_kwargs.get(key, value) != value:
                raise ValueError(
                    f"Inconsistent {key}: {value} for the algorithm but {self.replay_buffer_kwargs[key]} in "
                    "replay_buffer_kwargs; set it once, on the algorithm."
                )
            self.replay_buffer_kwargs[key] = value
        # The n-step buffer is configured above: keep SB3 from substituting its own NStepReplayBuffer.
        n_steps, self.n_steps = self.n_steps, 1
        user_policy_kwargs = self.policy_kwargs
        self.policy_kwargs = {**user_policy_kwargs, **self._algorithm_policy_kwargs()}
        try:
            self._setup_sb3_model()
        except TypeError as error:
            unexpected = "unexpected keyword argument" in str(error)
            policy_class = getattr(self, "policy_class", None)
            if not unexpected or not isinstance(policy_class, type):
                raise
            import inspect

            accepted = {
                parameter
                for klass in policy_class.__mro__
                if "__init__" in vars(klass)
                for parameter in inspect.signature(klass.__init__).parameters
                if parameter not in ("self", "kwargs", "args", "observation_space", "action_space", "lr_schedule")
            }
            unknown = sorted(set(self.policy_kwargs) - accepted)
            if not unknown:
                raise
            close = get_close_matches(unknown[0], accepted, 3)
            raise TypeError(
                f"policy_kwargs of {type(self).__name__}: {policy_class.__name__} has no argument {unknown[0]!r}"
                + (f"; did you mean {' or '.join(map(repr, close))}?" if close else "")
            ) from None
        finally:
            self.n_steps = n_steps
            self.policy_kwargs = user_policy_kwargs
        self._online_parameters, self._target_parameters = self.policy.target_update_parameters()
        check_mixed_precision(self.mixed_precision, self.device)  # type: ignore[attr-defined]

    def _setup_sb3_model(self) -> None:
        """The SB3 base class's ``_setup_model`` (an algorithm without some SB3 network overrides it)."""
        super()._setup_model()  # type: ignore[misc]

    def _autocast(self) -> contextlib.AbstractContextManager:
        """The forward passes of a gradient step run in this context: bf16 autocast or fp32 (``mixed_precision``).
        Weights, gradients, optimiser state, Polyak averages and the losses stay fp32."""
        return autocast(getattr(self, "mixed_precision", None), self.device)  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ one gradient step, shared parts

    def _sample_batch(self, batch_size: int) -> HomomorphicReplayBufferSamples:
        """A replay batch with the 1-step and the n-step fields."""
        with record_function("dhpg/sample"):
            return self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[attr-defined]

    def _sample_encoded_batch(self, batch_size: int) -> EncodedBatch:
        """Sample, augment (DrQ random shift, every image independently) and encode a batch."""
        return self._encode_batch(self._sample_batch(batch_size))

    def _encode_batch(self, data: HomomorphicReplayBufferSamples) -> EncodedBatch:
        """
        Augment (``augment_images``: DrQ random shift, every image independently) and encode a replay batch: o_t
        through the online encoder with gradient, the next observations through the target encoder without (or,
        with ``target_encoder=False``, through the online encoder without gradient, as DrQ-v2).
        """
        observations, next_observations = data.observations, data.next_observations
        one_step_next_observations = data.one_step_next_observations
        same_next = self.n_steps == 1
        encode_one_step = same_next or self._reads_one_step_next_features()
        if self.augment_images:
            with record_function("dhpg/augment"):
                observations = random_shift(observations, self.augmentation_pad)
                next_observations = random_shift(next_observations, self.augmentation_pad)
                if same_next:
                    one_step_next_observations = next_observations
                elif encode_one_step or self._draws_unread_one_step_shift():
                    one_step_next_observations = random_shift(one_step_next_observations, self.augmentation_pad)
        observations = self._in_convolution_layout(observations)
        next_observations = self._in_convolution_layout(next_observations)
        if same_next:
            one_step_next_observations = next_observations
        elif encode_one_step:
            one_step_next_observations = self._in_convolution_layout(one_step_next_observations)
        next_encoder = self.policy.critic_target_features if self.target_encoder else self.policy.critic_features
        # Target passes first and one batch at a time: their activations are freed before the online pass
        # builds the graph that the backward keeps (lower peak memory, same compute).
        with th.no_grad(), record_function("dhpg/target_encoder_forward"), self._autocast():
            next_features = next_encoder(next_observations)
            if same_next:
                one_step_next_features = next_features
            elif encode_one_step:
                one_step_next_features = next_encoder(one_step_next_observations)
            else:  # no loss reads it: not encoded (a read fails loudly)
                one_step_next_features = None
        with record_function("dhpg/encoder_forward"), self._autocast():
            features = self.policy.critic_features(observations)
        return EncodedBatch(
            observations=observations,
            next_observations=next_observations,
            actions=data.actions,
            rewards=data.rewards,
            dones=data.dones,
            discounts=data.discounts,
            one_step_rewards=data.one_step_rewards,
            one_step_dones=data.one_step_dones,
            features=features,
            next_features=next_features,
            one_step_next_features=one_step_next_features,
            one_step_next_observations=one_step_next_observations,
        )

    def _in_convolution_layout(self, images: th.Tensor) -> th.Tensor:
        """
        A batch of images (B, C, H, W) in the memory layout the encoder's convolutions are fastest on: channels-last
        (NHWC) on the CPU (oneDNN: fp32 and bf16; on one thread, 256 x 9x84x84, ~30% faster forward and backward
        than NCHW) and under bf16 autocast; unchanged otherwise (fp32 on a GPU) and for anything not a 4-d batch.
        The values and their logical order are unchanged (a copy of the stored uint8 batch, before normalisation).
        """
        if images.dim() != 4:
            return images
        if self.mixed_precision is None and self.device.type != "cpu":  # type: ignore[attr-defined]
            return images
        return images.contiguous(memory_format=th.channels_last)

    @contextlib.contextmanager
    def _critics_frozen(self) -> Iterator[None]:
        """
        The actor losses are computed in this context: the Q-networks of the critic (and of the abstract critic Q_bar)
        and DHPG's homomorphism (f, g, tau_bar, R_bar) take no gradient in it (``requires_grad`` off, restored after),
        so the actor's backward passes through them (Q, Q_bar, g) to the actions without computing their weight
        gradients, which no actor step reads and every critic step discards (``zero_grad(set_to_none=True)``).
        Results unchanged; the actor's backward is cheaper.
        """
        modules = [*self.critic.q_networks]  # type: ignore[attr-defined]
        abstract_critic = getattr(self, "abstract_critic", None)
        if abstract_critic is not None:
            modules.extend(abstract_critic.q_networks)
        homomorphism = getattr(self, "homomorphism", None)
        if homomorphism is not None:
            modules.append(homomorphism)
        parameters = [p for module in modules for p in module.parameters() if p.requires_grad]
        for parameter in parameters:
            parameter.requires_grad_(False)
        try:
            yield
        finally:
            for parameter in parameters:
                parameter.requires_grad_(True)

    def _reads_one_step_next_features(self) -> bool:
        """
        Whether a loss reads s_{t+1} = E(o_{t+1}) (with n-step targets, a batch holds o_{t+1} and o_{t+n}): if not,
        ``_encode_batch`` does not encode o_{t+1} (``one_step_next_features`` is ``None``). ``True`` here (safe);
        the algorithms that read none say so (DrQV2, DHPG with ``abstract_side=False`` or n-step model targets).
        """
        return True

    def _draws_unread_one_step_shift(self) -> bool:
        """
        Whether the augmentation shift of an unread o_{t+1} is still drawn: ``True`` keeps the random draws (and so
        the results) of the package's tables as they were before o_{t+1} was skipped; an ``"authors"`` table draws
        only the shifts of o_t and o_{t+n}, as the authors' agents.
        """
        return getattr(self, "defaults", None) != "authors"

    def _gradient_step(self, data: HomomorphicReplayBufferSamples, logs: TrainLogs) -> None:
        """One gradient step of every network on one replay batch (the algorithm)."""
        raise NotImplementedError

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rates()
        logs = self._new_logs()
        for _ in range(gradient_steps):
            self._gradient_step(self._sample_batch(batch_size), logs)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self._record_train_logs(logs)
        self._record_train_end()

    def _update_learning_rates(self) -> None:
        """Every optimiser follows the learning-rate schedule (the algorithm lists them)."""
        raise NotImplementedError

    def _record_train_end(self) -> None:
        """What a ``train()`` call logs once at its end, besides the means of the step logs."""

    def train_on_samples(self, samples: HomomorphicReplayBufferSamples) -> dict[str, float]:
        """
        One gradient step on a given batch instead of a replay sample (what ``train()`` does per step), e.g. to
        compare the update with a reference implementation on the same data. Learning rates are not updated.

        :param samples: the batch (uint8 images as stored, or state vectors), with the 1-step and n-step fields
        :return: the step's logged values (losses, ...) as floats
        """
        self.policy.set_training_mode(True)
        logs = self._new_logs()
        self._gradient_step(samples, logs)
        values = self._host_values(logs)
        return {key: float(np.mean(value)) for key, value in values.items() if value}

    def _step_critics(self, loss: th.Tensor) -> None:
        """
        One backward of the critic loss plus the losses stepped with it (the algorithm's encoder-shaping or
        abstract-side losses) and one step of the critic optimiser (which holds the online encoder) and of
        ``_critic_side_optimizers()``.
        """
        optimizers = [self.policy.critic.optimizer, *self._critic_side_optimizers()]
        for optimizer in optimizers:
            optimizer.zero_grad(set_to_none=True)
        with record_function("dhpg/critic_backward"):
            loss.backward()
        with record_function("dhpg/critic_optimizer_step"):
            for optimizer in optimizers:
                optimizer.step()

    def _critic_side_optimizers(self) -> list[th.optim.Optimizer]:
        """The optimisers stepped with the critic's, besides it (the models of the losses added to the TD loss)."""
        return []

    @staticmethod
    def _td_loss(current_q_values: tuple[th.Tensor, ...], target_q_values: th.Tensor) -> th.Tensor:
        return sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)  # type: ignore[return-value]

    @staticmethod
    def _saturated_fraction(actions: th.Tensor) -> float:
        """Fraction of action components with |a| > 0.99 (a policy pinned at the bounds of its tanh)."""
        return (actions.detach().abs() > 0.99).float().mean().item()

    def _polyak_update_targets(self) -> None:
        with record_function("dhpg/polyak"):
            polyak_update(self._online_parameters, self._target_parameters, self.tau)

    def _record_train_logs(self, logs: TrainLogs) -> None:
        """
        Record the means of this ``train()`` call; ``last_train_logs`` keeps the latest value of every key. The
        values logged as tensors (detached, on the model's device) come to the host in one transfer here, rather
        than one ``.item()`` each per gradient step: on a GPU each ``.item()`` would wait for the queued kernels.
        """
        if not hasattr(self, "last_train_logs"):
            self.last_train_logs: dict[str, float] = {}
        host = self._host_values(logs)
        if getattr(self, "check_finite", True):
            self._check_finite_logs(host)
        for key, values in host.items():
            if values:
                value = float(np.mean(values))
                self.logger.record(f"train/{key}", value)
                self.last_train_logs[key] = value

    def _check_finite_logs(self, values: dict[str, list[float]]) -> None:
        """
        Stop at the first non-finite loss of this ``train()`` call, naming it and its gradient step (the losses come
        to the host once per call, so the check costs no device sync per step).
        """
        for key in sorted(values, key=lambda k: (k != "critic_loss", k)):  # the critic's loss is logged every step
            for index, value in enumerate(values[key]):
                if not np.isfinite(value):
                    first = self._n_updates - len(values["critic_loss"]) + 1 if "critic_loss" in values else None  # type: ignore[attr-defined]
                    step = (
                        f"gradient step {first + index}"
                        if key == "critic_loss" and first is not None
                        else (
                            f"the train() call ending at gradient step {self._n_updates}"  # type: ignore[attr-defined]
                        )
                    )
                    raise NonFiniteError(
                        f"train/{key} is {value} at {step}: the networks are no longer finite (a non-finite batch, "
                        "or a diverging update: lower learning_rate). Pass check_finite=False to train on anyway."
                    )

    @staticmethod
    def _host_values(logs: TrainLogs) -> dict[str, list[float]]:
        """The logged values as floats: the tensors among them come to the host in one transfer."""
        tensors = [value for values in logs.values() for value in values if isinstance(value, th.Tensor)]
        if not tensors:
            return logs  # type: ignore[return-value]
        device = tensors[0].device
        host = iter(th.stack([value.reshape(()).float().to(device) for value in tensors]).cpu().tolist())
        return {
            key: [next(host) if isinstance(value, th.Tensor) else value for value in values]  # type: ignore[misc]
            for key, values in logs.items()
        }

    @staticmethod
    def _new_logs() -> TrainLogs:
        return defaultdict(list)

    def _excluded_encoded_save_params(self) -> list[str]:
        return ["_online_parameters", "_target_parameters", "last_train_logs", "_pending_diagnostics"]

    # the option and the saved name are attributes of every model (SB3 saves them; older zips lack them)
    check_finite: bool = True
    saved_algorithm: str | None = None


class HomomorphicOffPolicyMixin(EncodedOffPolicyMixin):
    """
    What DHPG adds to the shared batch path, independent of the actor type: the homomorphism losses stepped
    together with the critic, the abstract-critic loss, value equivalence, the diagnostics of the learned map
    and their logging. Mixed in before SB3's ``TD3`` / ``SAC`` (``class HomomorphicTD3(HomomorphicOffPolicyMixin,
    TD3)``).
    """

    #: probe actions per state of the diagnostics (a grid of 33 for a 1-d action)
    _n_probe_actions: int = 33

    abstract_side: bool
    #: keyword arguments taken through ``**kwargs`` (the fields of :class:`AbstractSideOptions`, set below)
    extra_keyword_arguments: ClassVar[tuple[str, ...]] = ()

    def _init_homomorphic(self, options: "AbstractSideOptions", batch_size: int) -> None:
        """Store the options of the abstract side as attributes (called from ``__init__``, before the base class's)."""
        if options.abstract_side and batch_size < 2:
            raise ValueError(f"batch_size must be >= 2 (the lax bisimulation loss compares pairs), got {batch_size}")
        for field in dataclasses.fields(options):
            setattr(self, field.name, getattr(options, field.name))

    def _reads_one_step_next_features(self) -> bool:
        return self.abstract_side and self.model_targets == "one_step"

    def _algorithm_policy_kwargs(self) -> dict[str, Any]:
        return {
            **super()._algorithm_policy_kwargs(),
            "single_critic": self.single_critic,
            "abstract_side": self.abstract_side,
        }

    def _setup_model(self) -> None:
        if self.lax_transition_weight is None:
            self.lax_transition_weight = self.gamma
        super()._setup_model()

    def _create_homomorphic_aliases(self) -> None:
        self.homomorphism = self.policy.homomorphism
        self.abstract_critic = self.policy.abstract_critic
        self.abstract_critic_target = self.policy.abstract_critic_target

    def _homomorphic_optimizers(self) -> list[th.optim.Optimizer]:
        if not self.abstract_side:
            return []
        optimizers = [self.homomorphism.optimizer]
        if self.abstract_critic.optimizer is not None:
            optimizers.append(self.abstract_critic.optimizer)
        return optimizers

    def _homomorphic_state_dicts(self) -> list[str]:
        if not self.abstract_side:
            return []
        names = ["homomorphism.optimizer"]
        if not self.single_critic:
            names.append("abstract_critic.optimizer")
        return names

    # ------------------------------------------------------------------ one gradient step, DHPG parts

    def _homomorphism_losses(self, batch: EncodedBatch) -> tuple[HomomorphismLosses, th.Tensor]:
        """L_lax + L_h on the 1-step transition; returns the parts and their weighted sum."""
        with record_function("dhpg/homomorphism_losses"):
            return self._weighted_homomorphism_losses(batch)

    def _weighted_homomorphism_losses(self, batch: EncodedBatch) -> tuple[HomomorphismLosses, th.Tensor]:
        if self.model_targets == "n_step":  # the authors': the critic's n-step return and s_{t+n}
            rewards, next_features, dones = batch.rewards, batch.next_features, batch.dones
        else:
            rewards, next_features, dones = batch.one_step_rewards, batch.one_step_next_features, batch.one_step_dones
        weight = batch.discounts if self.lax_transition_weight == "discount" else self.lax_transition_weight
        losses = self.homomorphism.losses(
            batch.features,
            batch.actions,
            rewards,
            next_features,
            dones,
            lax_transition_weight=weight,
            lax_distance=self.lax_distance,
        )
        total = (
            self.lax_loss_coef * losses.lax_bisimulation
            + self.transition_loss_coef * losses.transition
            + self.reward_loss_coef * losses.reward
        )
        if self.action_spread_coef > 0:  # drawn only when used: a run without it is unchanged
            spread = self.homomorphism.action_spread_loss(batch.features, target_std=self.action_spread_target)
            losses = losses._replace(action_spread=spread)
            total = total + self.action_spread_coef * spread
        return losses, total

    def _current_abstract_q_values(self, parts: HomomorphismLosses) -> tuple[th.Tensor, ...]:
        """
        Q_bar(f(s), g(s, a)) of the batch. By default (the paper's L_abstract_critic(psi_bar, phi, eta)) the TD
        gradient of the abstract critic also trains f, g and the encoder: the value signal that keeps g from
        ignoring the action. ``detach_abstract_critic_inputs=True`` is the authors' code: Q_bar alone learns.
        """
        abstract_states, abstract_actions = parts.abstract_states, parts.abstract_actions
        if self.detach_abstract_critic_inputs:
            abstract_states, abstract_actions = abstract_states.detach(), abstract_actions.detach()
        return self.abstract_critic(abstract_states, abstract_actions)

    def _critic_side_optimizers(self) -> list[th.optim.Optimizer]:
        return self._homomorphic_optimizers()

    @staticmethod
    def _value_equivalence(q_values: th.Tensor, abstract_q_values: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        mean |Q(s, a) - Q_bar(f(s), g(s, a))| on the batch, raw and normalised by the range of Q on the
        batch (paper appendix F.1).
        """
        with th.no_grad():
            error = (q_values - abstract_q_values).abs().mean()
            q_range = (q_values.max() - q_values.min()).clamp(min=1e-6)
        return error, error / q_range

    # ------------------------------------------------------------------ diagnostics of the learned map

    def _diagnostics_due(self) -> bool:
        """Whether this gradient step computes the diagnostics (every ``diagnostics_interval`` updates)."""
        return self.abstract_side and self.diagnostics_interval > 0 and self._n_updates % self.diagnostics_interval == 0  # type: ignore[attr-defined]

    def _log_map_diagnostics(self, batch: EncodedBatch, logs: TrainLogs) -> th.Tensor:
        """
        Log how much g uses the action, on the batch's states: the width of g's image over probe actions
        covering [-1, 1]^|A| (``g_image_width``, out of 2 per abstract dimension) and the smallest singular value
        of dg/da at the batch's actions (``g_jacobian_min_singular_value``). Draws no random numbers.

        :return: the image of g(s, .) over the probe actions, ``(n_points, batch, abstract_action_dim)``
        """
        states = batch.features.detach()
        probe_actions = action_probe_points(batch.actions.shape[1], self._n_probe_actions, states.device)
        image = action_image(self.homomorphism, states, probe_actions)
        jacobian_min = action_jacobian_min_singular_value(self.homomorphism, states, batch.actions)
        logs["g_image_width"].append(action_image_width(image).mean().item())
        logs["g_jacobian_min_singular_value"].append(jacobian_min.mean().item())
        return image

    def _log_critic_losses(self, losses: CriticLosses, logs: TrainLogs) -> None:
        error, normalised_error = self._value_equivalence(losses.q_values, losses.abstract_q_values)
        logs["abstract_critic_loss"].append(losses.abstract_critic.detach())
        self._log_homomorphism_losses(losses.homomorphism_parts, losses.homomorphism, logs)
        logs["value_equivalence_abs_error"].append(error)
        logs["value_equivalence_error"].append(normalised_error)

    @staticmethod
    def _log_homomorphism_losses(parts: HomomorphismLosses, total: th.Tensor, logs: TrainLogs) -> None:
        logs["lax_bisimulation_loss"].append(parts.lax_bisimulation.detach())
        logs["transition_loss"].append(parts.transition.detach())
        logs["reward_loss"].append(parts.reward.detach())
        if parts.action_spread is not None:
            logs["action_spread_loss"].append(parts.action_spread.detach())
        logs["homomorphism_loss"].append(total.detach())

    def _excluded_homomorphic_save_params(self) -> list[str]:
        return [
            *self._excluded_encoded_save_params(),
            "homomorphism",
            "abstract_critic",
            "abstract_critic_target",
        ]


#: the string options of :class:`AbstractSideOptions` and their values
ABSTRACT_SIDE_CHOICES: dict[str, tuple[str, ...]] = {
    "abstract_critic_update": ("joint", "after"),
    "lax_distance": ("paper", "authors"),
    "model_targets": ("one_step", "n_step"),
}


@dataclasses.dataclass
class AbstractSideOptions:
    """
    The constructor options of DHPG's abstract side, shared by HomomorphicTD3 and HomomorphicSAC: each is a keyword
    argument of both algorithms and an attribute of the model. A new option is a new field here (and its use).

    :param abstract_side: ``False`` switches the abstract side off: no homomorphism, abstract critic or abstract
        policy is built or trained, and the update is the base algorithm's (``DrQV2`` / ``DrQ``) bit for bit on the
        same seed and settings (tested): the exact ablation of DHPG
    :param lax_loss_coef: weight of the lax bisimulation loss
    :param transition_loss_coef: weight of the abstract transition loss
    :param reward_loss_coef: weight of the abstract reward loss
    :param lax_transition_weight: alpha, the weight of the W2 transition distance in the lax bisimulation
        target (default ``None``: ``gamma``, as in DBC; ``"discount"``: each sample's gamma^k of its model target,
        the authors' agents, which with ``model_targets="n_step"`` is gamma^n)
    :param single_critic: one critic serves both MDPs (the abstract critic is the actual one)
    :param detach_abstract_critic_inputs: ``False`` (default, the paper's L_abstract_critic(psi_bar, phi, eta)):
        the abstract critic's TD gradient also trains f, g and the encoder; ``True``: the authors' code, Q_bar
        reads f(s), g(s, a) detached and nothing keeps g from ignoring the action (``benchmarks/RESULTS.md``)
    :param action_spread_coef: weight of the anti-collapse term of g (per-state SD floor of g(s, .) over uniform
        actions, :meth:`MDPHomomorphism.action_spread_loss`); 0 switches it off
    :param action_spread_target: the SD floor of that term (the identity map has 0.577)
    :param diagnostics_interval: every this many gradient steps, log the diagnostics of the learned map
        (``train/g_image_width``, ``train/g_jacobian_min_singular_value``, ``train/saturated_action_fraction``,
        ``train/actor_grad_ratio``, ``train/actor_grad_cosine``, ...); 0: never
    :param abstract_critic_update: ``"joint"`` (default): the abstract critic's TD loss is summed with the critic's
        and the homomorphism losses, one backward, one step; ``"after"`` (the authors' agents): its own step after
        the critic-and-homomorphism step, on f(s), g(s, a) of the stepped f and g, detached
    :param lax_distance: ``"paper"`` (default): ``(||f(s_i) - f(s_j)||_1 - |r_i - r_j| - alpha W2_ij)^2`` with W2
        between the diagonal Gaussians as vectors; ``"authors"``: per-dimension mean of smooth-L1 for the abstract
        distance, smooth-L1 of the rewards, and the per-dimension W2 averaged over dimensions
    :param model_targets: ``"one_step"`` (default, the theory's tau and R): the homomorphism losses read r_t and
        s_{t+1}; ``"n_step"`` (the authors' agents): the n-step return and s_{t+n} of the critic's target
    """

    abstract_side: bool = True
    lax_loss_coef: float = 1.0
    transition_loss_coef: float = 1.0
    reward_loss_coef: float = 1.0
    lax_transition_weight: float | str | None = None
    single_critic: bool = False
    detach_abstract_critic_inputs: bool = False
    action_spread_coef: float = 0.0
    action_spread_target: float = 0.3
    diagnostics_interval: int = 100
    abstract_critic_update: str = "joint"
    lax_distance: str = "paper"
    model_targets: str = "one_step"

    def __post_init__(self) -> None:
        for name, choices in ABSTRACT_SIDE_CHOICES.items():
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        if not isinstance(self.abstract_side, (bool, np.bool_)):
            raise ValueError(f"abstract_side must be True or False, got {self.abstract_side!r}")
        interval = self.diagnostics_interval
        if isinstance(interval, bool) or int(interval) != interval or interval < 0:
            raise ValueError(f"diagnostics_interval must be an integer >= 0 (0: never), got {interval}")
        for name in ["lax_loss_coef", "transition_loss_coef", "reward_loss_coef", "action_spread_coef"]:
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.action_spread_target < 0:
            raise ValueError(f"action_spread_target must be >= 0, got {self.action_spread_target}")
        weight = self.lax_transition_weight
        if isinstance(weight, str) and weight != "discount":
            raise ValueError(f"lax_transition_weight must be a float >= 0, None (gamma) or 'discount', got {weight!r}")
        if isinstance(weight, str):
            pass
        elif weight is not None and weight < 0:
            raise ValueError(f"lax_transition_weight must be >= 0, got {weight}")
        elif weight is not None and weight >= 1:
            warnings.warn(
                f"lax_transition_weight={weight} >= 1: the lax bisimulation target is no longer a "
                "contraction and the abstract distances can grow without bound."
            )
        self.abstract_side = bool(self.abstract_side)
        self.single_critic = bool(self.single_critic)
        self.detach_abstract_critic_inputs = bool(self.detach_abstract_critic_inputs)
        self.diagnostics_interval = int(interval)
        for name in [
            "lax_loss_coef",
            "transition_loss_coef",
            "reward_loss_coef",
            "action_spread_coef",
            "action_spread_target",
        ]:
            setattr(self, name, float(getattr(self, name)))

    def check_hpg_update(self, hpg_update: str) -> None:
        """An ``hpg_update`` other than ``"sum"`` trains the actor through the abstract side: not without it."""
        if not self.abstract_side and hpg_update != "sum":
            raise ValueError(
                f"Inconsistent hyper-parameters: hpg_update={hpg_update!r} trains the actor through the abstract "
                "side, which abstract_side=False switches off."
            )

    @classmethod
    def pop_from(cls, kwargs: dict[str, Any]) -> "AbstractSideOptions":
        """The options found in an algorithm's keyword arguments (removed from ``kwargs``), the rest at default."""
        names = [field.name for field in dataclasses.fields(cls)]
        return cls(**{name: kwargs.pop(name) for name in names if name in kwargs})


#: the keyword arguments of a DHPG algorithm that its ``__init__`` takes through ``**kwargs`` (for introspection,
#: e.g. the zoo's check of yaml keys)
HomomorphicOffPolicyMixin.extra_keyword_arguments = tuple(
    field.name for field in dataclasses.fields(AbstractSideOptions)
)
