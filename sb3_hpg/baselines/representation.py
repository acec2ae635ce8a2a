"""
"DrQ plus an encoder-shaping loss": the base of the representation-learning baselines DBC, DeepMDP and SAC-AE.

:class:`RepresentationSAC` is :class:`~sb3_hpg.DrQ` (SAC on this package's batch path: n-step returns, DrQ
augmentation, one online and one target encoder pass per batch, the shared encoder trained by the critic) with one
hook, :meth:`RepresentationSAC._representation_loss`, whose loss is stepped together with the critic's: the encoder
learns from both, the model the loss trains (``policy.representation``) from it alone, and the actor reads the
features detached. :class:`RepresentationSACPolicy` is the matching DrQ policy.
"""

import inspect
from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_hpg.common.latent_models import (
    REWARD_INPUTS,
    TRANSITION_MODELS,
    GaussianTransitionModel,
    LatentModel,
    LatentModelLosses,
)
from sb3_hpg.common.off_policy import EncodedBatch, check_keyword_arguments
from sb3_hpg.common.torch_layers import StateEncoder
from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples, TrainLogs
from sb3_hpg.drq.algo import DrQ, SoftTarget
from sb3_hpg.drq.policies import DrQPolicy

#: The targets of the latent-model losses (``model_targets``): the theory's 1-step transition, or the critic's
#: n-step return and o_{t+n} (the authors' code)
MODEL_TARGETS = ("one_step", "n_step")
#: When an auxiliary loss is stepped (``reconstruction_step``): with the critic loss, in one backward (``"joint"``), or
#: in its own step after the critic, actor and target updates (``"separate"``, the authors' decoders)
REPRESENTATION_STEPS = ("joint", "separate")
#: The SD forms of the latent transition model (the policy's ``transition_sigma``)
TRANSITION_SIGMAS = ("log_tanh", "sigmoid")
#: The initialisations of the representation models (the policy's ``weight_init``)
WEIGHT_INITS = ("default", "orthogonal")


#: The authors' SAC family (SAC-AE, DBC, DeepMDP; ``agents/sac.py``, ``models/core.py``, ``cfgs/agent/*.yaml``) in DrQ's
#: options, shared by the three "authors" tables
AUTHORS_SAC: dict[str, Any] = {
    "critic_loss_scale": 1.0,  # critic_loss = sum_j mse(Q_j, y), not halved (dbc.py:186, :194)
    "temperature_loss": "alpha",  # alpha (-log pi - H_bar), sac.py:140
    "ent_coef_betas": (0.5, 0.999),  # alpha_beta 0.5 (cfgs/agent/*.yaml, sac.py:60)
    "target_encoder": False,  # next observations through the online encoder without gradient (dbc.py:260)
    "target_actor": False,  # a' ~ pi(. | s'), the online actor (dbc.py:179): no target actor in their SAC family
    "policy_kwargs": {
        "log_std_squash": "tanh",  # log sigma = -10 + 6 (tanh(x) + 1), models/core.py:153-159
        "log_std_bounds": (-10.0, 2.0),
        "weight_init": "orthogonal",  # utils.weight_init
        "net_arch": [256, 256],  # hidden_dim 256, two hidden layers
    },
}


def orthogonal_representation_init(module: nn.Module) -> None:
    """
    The authors' ``utils.weight_init`` on a representation model: orthogonal weights (gain 1 for linear layers,
    the ReLU gain for convolutions and transposed convolutions), zero biases; other layers keep their defaults.
    """
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight)
        elif isinstance(layer, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.orthogonal_(layer.weight, nn.init.calculate_gain("relu"))
        else:
            continue
        if layer.bias is not None:
            nn.init.zeros_(layer.bias)


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` must be one of ``choices`` (a ValueError naming the option and the allowed values)."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


class RepresentationSACPolicy(DrQPolicy):
    """
    DrQ's policy (SB3's SAC actor and twin critic with target on one shared encoder E, trained by the critic and
    here also by the algorithm's representation loss; the actor reads E's features detached) plus the model of that
    loss, ``representation`` (built by :meth:`_make_representation`, stepped by its own optimiser).

    :param representation_net_arch: Hidden layers of the representation model's MLPs (default ``[256]``, the DHPG
        paper's one hidden layer of 256 for every model)
    :param args: the arguments of :class:`~sb3_hpg.drq.policies.DrQPolicy` (``net_arch``, ``activation_fn``,
        ``features_extractor_class``, ``share_features_extractor``, ``optimizer_class``, ...)
    :param kwargs: idem
    """

    algorithm_name: ClassVar[str] = "RepresentationSAC"
    representation: nn.Module

    def __init__(self, *args: Any, representation_net_arch: list[int] | None = None, **kwargs: Any) -> None:
        self.representation_net_arch = [256] if representation_net_arch is None else list(representation_net_arch)
        super().__init__(*args, **kwargs)

    def _make_representation(self, features_dim: int, action_dim: int) -> nn.Module:
        """The model trained by the representation loss (subclasses)."""
        raise NotImplementedError

    def _orthogonal_representation_init(self) -> None:
        """``weight_init="orthogonal"``: the authors' initialisation of the representation model (subclasses refine)."""
        orthogonal_representation_init(self.representation)

    def _representation_optimizer_kwargs(self) -> dict[str, Any]:
        """Extra keyword arguments of the representation model's optimiser (e.g. SAC-AE's weight decay)."""
        return {}

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        features_dim = self.critic.features_extractor.features_dim
        self.representation = self._make_representation(features_dim, get_action_dim(self.action_space)).to(self.device)
        if getattr(self, "weight_init", "default") == "orthogonal":  # DrQ's policy option, the authors' weight_init
            self._orthogonal_representation_init()
        self.representation.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.representation.parameters(),
            lr=lr_schedule(1),
            **{**self.optimizer_kwargs, **self._representation_optimizer_kwargs()},
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), **self._representation_arguments()}

    def _representation_arguments(self) -> dict[str, Any]:
        """The constructor arguments of the representation model, saved with the policy (subclasses extend it)."""
        return {"representation_net_arch": self.representation_net_arch}

    def set_training_mode(self, mode: bool) -> None:
        super().set_training_mode(mode)
        self.representation.train(mode)


class RepresentationSAC(DrQ):
    """
    DrQ with an encoder-shaping loss: the base of :class:`~sb3_hpg.DBC`, :class:`~sb3_hpg.DeepMDP` and
    :class:`~sb3_hpg.SACAE`.

    Each gradient step is DrQ's (soft n-step TD loss of the twin critic, next action a' ~ pi(. | E_targ(o'))), with
    :meth:`_representation_loss` back-propagated together with the critic loss; the critic optimiser (critic and
    encoder) and the representation model's optimiser step; every ``policy_delay`` steps the actor (on detached
    features) and the temperature; every ``target_update_interval`` steps the target critic and target encoder.

    Defaults are the DHPG paper's shared settings (table 3), as HomomorphicSAC's: ``learning_rate=1e-4``,
    ``buffer_size=1e6``, ``learning_starts=2000``, ``batch_size=256``, ``tau=0.01``, ``n_steps=3``, actor and targets
    every 2 updates, one augmentation (K = M = 1), temperature initial 0.01 with its own learning rate 0.1.

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param learning_rate: learning rate of every network optimiser (a schedule of the remaining progress is allowed)
    :param buffer_size: size of the replay buffer
    :param learning_starts: steps of uniformly random actions before learning starts
    :param batch_size: minibatch size of each gradient update
    :param n_steps: n of the n-step return of the critic (1: plain TD); the representation losses use 1-step fields
    :param ent_coef: entropy coefficient alpha (``"auto"``, ``"auto_<init>"`` or a float > 0)
    :param ent_coef_learning_rate: learning rate of the learned temperature; ``None``: ``learning_rate``
    :param kwargs: the arguments of :class:`~sb3_hpg.DrQ` (``tau``, ``gamma``, ``policy_delay``,
        ``target_update_interval``, ``augment_images``, ``mixed_precision``, ``policy_kwargs``, ...); gSDE is not
        supported
    """

    policy: RepresentationSACPolicy
    _averages_augmentations = False

    def __init__(
        self,
        policy: str | type[RepresentationSACPolicy],
        env: Any,
        learning_rate: float | Schedule = 1e-4,
        buffer_size: int = 1_000_000,
        learning_starts: int = 2000,
        batch_size: int = 256,
        n_steps: int = 3,
        ent_coef: str | float = "auto_0.01",
        ent_coef_learning_rate: float | Schedule | None = 0.1,
        **kwargs: Any,
    ) -> None:
        check_keyword_arguments(type(self).__name__, kwargs, inspect.signature(DrQ.__init__).parameters)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            n_steps=n_steps,
            ent_coef=ent_coef,
            ent_coef_learning_rate=ent_coef_learning_rate,
            **kwargs,
        )

    #: ``defaults="auto"`` is the package's table on images and states alike
    auto_default_tables: ClassVar[tuple[str, str]] = ("paper", "paper")

    @classmethod
    def _adapt_table(cls, table: dict[str, Any], env: Any) -> dict[str, Any]:
        """The table of defaults for this env (subclasses: e.g. DeepMDP's authors' decoder on images only)."""
        return table

    @classmethod
    def _resolve_defaults(
        cls, defaults: str, env: Any, kwargs: dict[str, Any], own: dict[str, tuple[Any, Any]]
    ) -> tuple[Any, dict[str, Any]]:
        """
        Apply the table of defaults ``defaults`` names (``default_tables``): the subclass's own arguments ``own``
        (``name: (given value or None, value without a table entry)``) are resolved here, the others fill ``kwargs``
        where not given (``policy_kwargs`` merged under the user's).

        :return: the env (made if given by id) and the resolved own arguments
        """
        env, table = cls._default_table(defaults, env, kwargs.get("verbose", 0))
        table = cls._adapt_table(table, env)
        resolved = {
            name: table.get(name, fallback) if value is None else value for name, (value, fallback) in own.items()
        }
        cls._fill_from_table({name: value for name, value in table.items() if name not in own}, kwargs)
        return env, resolved

    def _create_aliases(self) -> None:
        super()._create_aliases()
        self.representation = self.policy.representation

    def _critic_side_optimizers(self) -> list[th.optim.Optimizer]:
        return [self.representation.optimizer]

    # ------------------------------------------------------------------ batch fields and the separate step

    def _reads_one_step_fields(self) -> bool:
        """
        Whether a loss reads the 1-step next observation (o_{t+1}, its features): if not, ``_encode_batch`` neither
        augments nor encodes it (the authors' draws: the shifts of o_t and o_{t+n} only). Subclasses decide; the
        package's defaults keep computing it (their random draws and results unchanged).
        """
        return True

    def _reads_one_step_next_features(self) -> bool:
        return self._reads_one_step_fields()

    def _draws_unread_one_step_shift(self) -> bool:
        return False  # an unread o_{t+1} is neither augmented nor encoded (its features None: a read fails loudly)

    def _has_separate_step(self) -> bool:
        """Whether each gradient step ends with :meth:`_separate_step` (subclasses: ``reconstruction_step``)."""
        return False

    def _gradient_step(self, data: HomomorphicReplayBufferSamples, logs: TrainLogs) -> None:
        self._pending_batch: EncodedBatch | None = None
        super()._gradient_step(data, logs)
        batch, self._pending_batch = self._pending_batch, None
        if batch is not None:
            with th.profiler.record_function("representation/separate_step"):
                self._separate_step(batch, logs)

    def _separate_step_optimizers(self) -> list[th.optim.Optimizer]:
        """The optimisers of the separate step besides the critic's (which holds the encoder)."""
        raise NotImplementedError

    def _update_learning_rates(self) -> None:
        super()._update_learning_rates()
        if self._has_separate_step():
            optimizers = [o for o in self._separate_step_optimizers() if o not in self._critic_side_optimizers()]
            self._update_learning_rate(optimizers)

    def _separate_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """The loss of the separate step and its parts (subclasses)."""
        raise NotImplementedError

    def _separate_step(self, batch: EncodedBatch, logs: TrainLogs) -> None:
        """
        The authors' separate encoder-and-decoder step, after the critic, actor and target updates: one backward of
        :meth:`_separate_loss` and one step of the encoder (through the critic optimiser, whose other parameters
        have no gradient then and are left as they are) and of :meth:`_separate_step_optimizers`. Gradients that the
        loss leaves in other models (DeepMDP's P_hat) are not stepped; the next critic step clears them.
        """
        optimizers = [self.policy.critic.optimizer, *self._separate_step_optimizers()]
        for optimizer in optimizers:
            optimizer.zero_grad(set_to_none=True)
        with self._autocast():
            loss, parts = self._separate_loss(batch)
        loss.backward()
        for optimizer in optimizers:
            optimizer.step()
        for key, value in parts.items():
            logs[key].append(th.as_tensor(value).detach())

    # ------------------------------------------------------------------ the hook

    def _representation_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        """
        The encoder-shaping loss of one batch, stepped with the critic loss (subclasses).

        :return: the weighted total and its parts, logged as ``train/<key>``
        """
        raise NotImplementedError

    def _critic_side_losses(
        self, batch: EncodedBatch, target: SoftTarget, q_values: tuple[th.Tensor, ...], logs: TrainLogs
    ) -> th.Tensor | None:
        if self._has_separate_step():
            self._pending_batch = batch
        with th.profiler.record_function("representation/losses"):
            representation_loss, parts = self._representation_loss(batch)
        logs["representation_loss"].append(th.as_tensor(representation_loss).detach())
        for key, value in parts.items():
            logs[key].append(th.as_tensor(value).detach())
        return representation_loss

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "representation", "_pending_batch"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        return [*state_dicts, "representation.optimizer"], tensors

    @staticmethod
    def _check_coefficients(**coefficients: float) -> None:
        """Every loss weight must be a finite number >= 0."""
        for name, value in coefficients.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < float("inf")):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


class LatentModelSACPolicy(RepresentationSACPolicy):
    """
    :class:`RepresentationSACPolicy` whose ``representation`` is a :class:`~sb3_hpg.common.latent_models.LatentModel`
    on the encoder's features: a latent transition model P_hat(z' | z, a) and a reward model (DBC, DeepMDP). The
    encoder of state observations is a :class:`~sb3_hpg.common.torch_layers.StateEncoder` (MLP [256] to 50 features,
    LayerNorm, tanh) unless ``features_extractor_class`` is given, so that the latent losses have an encoder to shape.

    :param transition_model: ``"gaussian"`` (:class:`~sb3_hpg.common.latent_models.GaussianTransitionModel`,
        trained by the NLL of the next latent) or ``"deterministic"`` (its mean alone, trained by the squared
        distance to the next latent)
    :param transition_sigma: the SD form of P_hat: ``"log_tanh"`` (default: log-SD squashed into [-5, 2]) or
        ``"sigmoid"`` (the authors' ``ProbabilisticTransitionModel``: ``1e-4 + (10 - 1e-4) sigmoid``)
    :param reward_input: what the reward model reads: ``None`` (the algorithm's: DBC ``"next_latent"``, DeepMDP
        ``"latent_action"``), ``"next_latent"`` (R_hat of a reparameterised sample of P_hat(z, a): DBC's, and the
        authors' DeepMDP's) or ``"latent_action"`` (R_hat(z, a), the DeepMDP paper's)
    :param model_weight_decay: L2 weight decay of the latent model's optimiser (set by the algorithm; authors 1e-7)
    :param args: the arguments of :class:`RepresentationSACPolicy` (``representation_net_arch``: hidden layers of
        P_hat and of the reward model, default ``[256]``)
    :param kwargs: idem
    """

    default_features_extractor_class = StateEncoder
    #: what the reward model reads (:data:`~sb3_hpg.common.latent_models.REWARD_INPUTS`) when ``reward_input=None``
    reward_input: ClassVar[str] = "next_latent"
    representation: LatentModel

    def __init__(
        self,
        *args: Any,
        transition_model: str = "gaussian",
        transition_sigma: str = "log_tanh",
        reward_input: str | None = None,
        model_weight_decay: float = 0.0,
        **kwargs: Any,
    ) -> None:
        if transition_model not in TRANSITION_MODELS:
            raise ValueError(f"transition_model must be one of {TRANSITION_MODELS}, got {transition_model!r}")
        check_choice("transition_sigma", transition_sigma, TRANSITION_SIGMAS)
        if reward_input is not None:
            check_choice("reward_input", reward_input, REWARD_INPUTS)
        self.transition_model = transition_model
        self.transition_sigma = transition_sigma
        self.reward_input_option = reward_input
        self.model_weight_decay = float(model_weight_decay)
        super().__init__(*args, **kwargs)

    def _model_reward_input(self) -> str:
        return type(self).reward_input if self.reward_input_option is None else self.reward_input_option

    def _make_representation(self, features_dim: int, action_dim: int) -> nn.Module:
        model = LatentModel(
            features_dim,
            action_dim,
            self.representation_net_arch,
            self.activation_fn,
            transition_model=self.transition_model,
            reward_input=self._model_reward_input(),
        )
        if self.transition_sigma != "log_tanh":
            model.transition_model = GaussianTransitionModel(
                features_dim,
                action_dim,
                self.representation_net_arch,
                self.activation_fn,
                sigma_form=self.transition_sigma,
            )
        return model

    def _orthogonal_representation_init(self) -> None:
        super()._orthogonal_representation_init()
        # P_hat's last layer holds the mean and the SD heads: each orthogonal on its own (two heads, as the authors')
        last = [module for module in self.representation.transition_model.net if isinstance(module, nn.Linear)][-1]
        with th.no_grad():
            for head in last.weight.chunk(2, dim=0):
                nn.init.orthogonal_(head)

    def _representation_optimizer_kwargs(self) -> dict[str, Any]:
        return {"weight_decay": self.model_weight_decay} if self.model_weight_decay else {}

    def _representation_arguments(self) -> dict[str, Any]:
        arguments = {**super()._representation_arguments(), "transition_model": self.transition_model}
        if self.transition_sigma != "log_tanh":
            arguments["transition_sigma"] = self.transition_sigma
        if self.reward_input_option is not None:
            arguments["reward_input"] = self.reward_input_option
        if self.model_weight_decay:
            arguments["model_weight_decay"] = self.model_weight_decay
        return arguments


class LatentModelSAC(RepresentationSAC):
    """
    :class:`RepresentationSAC` with the latent-model losses of a
    :class:`~sb3_hpg.common.latent_models.LatentModel` (DeepMDP; DBC adds its bisimulation loss) on the 1-step
    fields of the batch (``model_targets="one_step"``, default): z = E(o_t) with gradient, z' = E_targ(o_{t+1}) a
    fixed target.

    - transition loss (weight ``transition_coef``): Gaussian NLL of z' under P_hat(. | z, a) (or, with the policy's
      ``transition_model="deterministic"``, ``||P_hat(z, a) - z'||^2``), terminal steps masked; it trains P_hat and
      the encoder;
    - reward loss (weight ``reward_coef``): squared error of the reward model; it trains the reward model, the
      encoder and (reward on the predicted next latent) P_hat.

    The latent model's optimiser is stepped with the critic's at every gradient step. (The authors' DBC and DeepMDP
    zero its gradients after the backward and never step it, ``dbc.py:201``, ``deepmdp.py:167``, so that P_hat and
    R_hat keep their initial weights: a defect of their code, deliberately not reproduced, not even by
    ``defaults="authors"``: the bisimulation target and the reward loss would read an untrained model.)

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param transition_coef: weight of the transition loss
    :param reward_coef: weight of the reward loss
    :param model_targets: the targets of the model losses: ``"one_step"`` (default: r_t, o_{t+1} and its
        termination, the theory's 1-step transition) or ``"n_step"`` (the critic's n-step return R_t^(n), o_{t+n}
        and the termination inside the window, the authors' code; the 1-step next observation is then neither
        augmented nor encoded)
    :param model_weight_decay: L2 weight decay (Adam's ``weight_decay``) of the latent model's optimiser (default 0;
        the authors' ``weight_lambda`` 1e-7)
    :param kwargs: the arguments of :class:`RepresentationSAC` and of SB3's ``SAC``
    """

    policy: LatentModelSACPolicy
    representation: LatentModel

    def __init__(
        self,
        policy: Any,
        env: Any,
        transition_coef: float = 1.0,
        reward_coef: float = 1.0,
        model_targets: str = "one_step",
        model_weight_decay: float = 0.0,
        **kwargs: Any,
    ) -> None:
        self._check_coefficients(
            transition_coef=transition_coef, reward_coef=reward_coef, model_weight_decay=model_weight_decay
        )
        self.transition_coef = float(transition_coef)
        self.reward_coef = float(reward_coef)
        self.model_targets = check_choice("model_targets", model_targets, MODEL_TARGETS)
        self.model_weight_decay = float(model_weight_decay)
        super().__init__(policy, env, **kwargs)

    def _algorithm_policy_kwargs(self) -> dict[str, Any]:
        return {**super()._algorithm_policy_kwargs(), "model_weight_decay": self.model_weight_decay}

    def _reads_one_step_fields(self) -> bool:
        return self.model_targets == "one_step"

    def _model_targets(self, batch: EncodedBatch) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """The rewards, next features, terminations and next observations the model losses read (``model_targets``)."""
        if self.model_targets == "n_step":
            return batch.rewards, batch.next_features, batch.dones, batch.next_observations
        return (
            batch.one_step_rewards,
            batch.one_step_next_features,
            batch.one_step_dones,
            batch.one_step_next_observations,
        )

    def _latent_model_losses(self, batch: EncodedBatch) -> tuple[LatentModelLosses, th.Tensor]:
        """The latent model's losses of the batch and their weighted sum."""
        rewards, next_features, dones, _ = self._model_targets(batch)
        losses = self.representation.losses(batch.features, batch.actions, rewards, next_features, dones)
        return losses, self.transition_coef * losses.transition + self.reward_coef * losses.reward

    def _representation_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        losses, total = self._latent_model_losses(batch)
        return total, {"transition_loss": losses.transition, "reward_loss": losses.reward}
