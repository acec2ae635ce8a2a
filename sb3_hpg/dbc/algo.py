"""DBC: Deep Bisimulation for Control (Zhang et al., ICLR 2021) on this package's SAC batch path."""

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from torch.nn import functional as F

from sb3_hpg.baselines.representation import AUTHORS_SAC, LatentModelSAC, check_choice
from sb3_hpg.common.latent_models import bisimulation_loss
from sb3_hpg.common.off_policy import EncodedBatch
from sb3_hpg.dbc.policies import CnnPolicy, DBCPolicy, MlpPolicy

#: The forms of the bisimulation loss (``bisimulation_form``)
BISIMULATION_FORMS = ("l1", "elementwise_smooth_l1")

#: DBC's tables of defaults (``defaults=``): ``"paper"`` is this signature's; ``"authors"`` the released DBC agent
DEFAULT_TABLES: dict[str, dict[str, Any]] = {
    "paper": {},
    "authors": {
        **AUTHORS_SAC,
        "bisimulation_form": "elementwise_smooth_l1",  # dbc.py:148-159
        "bisimulation_transition_weight": "discount",  # bisimilarity = r_dist + discount * transition_dist
        "model_targets": "n_step",  # the batch's n-step reward and o_{t+n}
        "model_weight_decay": 1e-7,  # weight_lambda (transition_reward_opt)
        "policy_kwargs": {
            **AUTHORS_SAC["policy_kwargs"],
            "representation_net_arch": [256, 256],  # RewardPredictor, ProbabilisticTransitionModel
            "transition_sigma": "sigmoid",  # 1e-4 + (10 - 1e-4) sigmoid (transition_model.py:384-385)
        },
    },
}


def elementwise_bisimulation_loss(
    latents: th.Tensor,
    rewards: th.Tensor,
    next_mean: th.Tensor,
    next_std: th.Tensor,
    transition_weight: float | th.Tensor,
    permutation: th.Tensor,
) -> th.Tensor:
    """
    The authors' DBC bisimulation loss (``DBCAgent.get_bisim_loss``, ``bisimulation_form="elementwise_smooth_l1"``):
    ``mean_{i,d} (smoothL1(z_id - z_jd) - smoothL1(r_i - r_j) - c_i sqrt((mu_id - mu_jd)^2 + (sigma_id - sigma_jd)^2))^2``
    with j = ``permutation[i]`` and c a float or each sample's ``(batch, 1)`` weight. The right-hand side is a
    detached target: only what produced ``latents`` learns.
    """
    distance = F.smooth_l1_loss(latents, latents[permutation], reduction="none")
    with th.no_grad():
        reward_distance = F.smooth_l1_loss(rewards, rewards[permutation], reduction="none")
        mean, std = next_mean.detach(), next_std.detach()
        transition_distance = th.sqrt((mean - mean[permutation]).pow(2) + (std - std[permutation]).pow(2))
        target = reward_distance + transition_weight * transition_distance
    return (distance - target).pow(2).mean()


class DBC(LatentModelSAC):
    """
    Deep Bisimulation for Control (DBC, Zhang et al., ICLR 2021): SAC whose encoder phi is shaped into a
    bisimulation metric, one of the DHPG paper's pixel baselines.

    Losses of each gradient step, on the 1-step fields of the batch (z = phi(o_t) with gradient, z' the target
    encoder's phi(o_{t+1})), back-propagated together with the critic's soft n-step TD loss:

    - bisimulation loss (weight ``bisimulation_coef``): for the batch against a random permutation of itself,
      ``(||z_i - z_j||_1 - |r_i - r_j| - c W2(P_hat(. | z_i, a_i), P_hat(. | z_j, a_j)))^2``, the right-hand side
      detached (:func:`~sb3_hpg.common.latent_models.bisimulation_loss`), ``c = bisimulation_transition_weight``
      (default: ``gamma``, as DBC). It trains the encoder only.
    - transition loss (weight ``transition_coef``): Gaussian NLL of z' under P_hat(. | z, a), terminal steps masked;
      it trains P_hat and the encoder.
    - reward loss (weight ``reward_coef``): squared error of the reward decoder R_hat on a reparameterised sample
      of P_hat(. | z, a) against r_t; it trains R_hat, P_hat and the encoder.

    The actor reads phi's features detached (the actor loss never moves the encoder). Where this differs from the
    DBC paper / code (encoder tau and learning rates, one optimiser step with the critic, L1 norm instead of a
    per-dimension smooth L1...): the documentation's "Differences from the paper and the authors' code" page,
    section "Baselines: DBC, DeepMDP, SAC-AE" (``docs/differences.rst``).

    :param policy: The policy model to use (``MlpPolicy`` for states, ``CnnPolicy`` for pixels)
    :param env: The environment to learn from (if registered in Gym, can be str)
    :param bisimulation_coef: weight of the bisimulation loss (DBC: 0.5)
    :param bisimulation_transition_weight: c, the weight of the W2 term of the bisimulation target: ``None``
        (default: ``gamma``), a float >= 0, or ``"discount"`` (each sample's bootstrap discount of the model targets:
        gamma^k of the n-step window with ``model_targets="n_step"``, gamma with ``"one_step"``; the authors' code)
    :param bisimulation_form: ``"l1"`` (default): ``(||z_i - z_j||_1 - |r_i - r_j| - c W2_ij)^2`` averaged over the
        batch, W2 of the whole vectors; ``"elementwise_smooth_l1"`` (the authors', ``dbc.py:148-159``): per latent
        dimension d, ``(smoothL1(z_id - z_jd) - smoothL1(r_i - r_j) - c sqrt((mu_id - mu_jd)^2 + (sigma_id -
        sigma_jd)^2))^2``, averaged over the batch and the dimensions. With it the permutation is drawn before the
        reward loss's sample of P_hat (the authors' order of the random draws).
    :param defaults: the table of defaults of the arguments not given: ``"paper"`` (default: this signature's,
        the DHPG paper's shared settings) or ``"authors"`` (:data:`DEFAULT_TABLES`: the authors' released DBC agent,
        ``cfgs/agent/dbc_aug.yaml``, update for update, its model optimiser stepping; ``docs/differences.rst``,
        "Baselines: DBC, DeepMDP, SAC-AE")
    :param kwargs: ``transition_coef`` and ``reward_coef`` (weights of the latent-model losses, DBC: 1 and 1),
        ``model_targets``, ``model_weight_decay`` (:class:`~sb3_hpg.baselines.LatentModelSAC`), the arguments of
        :class:`~sb3_hpg.baselines.RepresentationSAC` (``learning_rate``, ``n_steps``, ``augment_images``,
        ``policy_delay``, ``ent_coef``, ...) and of SB3's ``SAC``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy}
    default_tables: ClassVar[dict[str, dict[str, Any]]] = DEFAULT_TABLES
    policy: DBCPolicy

    def __init__(
        self,
        policy: str | type[DBCPolicy],
        env: Any,
        bisimulation_coef: float = 0.5,
        bisimulation_transition_weight: float | str | None = None,
        bisimulation_form: str | None = None,
        defaults: str = "paper",
        **kwargs: Any,
    ) -> None:
        env, own = self._resolve_defaults(
            defaults,
            env,
            kwargs,
            dict(
                bisimulation_transition_weight=(bisimulation_transition_weight, None),
                bisimulation_form=(bisimulation_form, "l1"),
            ),
        )
        bisimulation_transition_weight, bisimulation_form = (
            own["bisimulation_transition_weight"],
            own["bisimulation_form"],
        )
        self.defaults = defaults
        self._check_coefficients(bisimulation_coef=bisimulation_coef)
        if bisimulation_transition_weight is not None and bisimulation_transition_weight != "discount":
            if isinstance(bisimulation_transition_weight, str):
                raise ValueError(
                    "bisimulation_transition_weight must be None, a finite number >= 0 or 'discount', "
                    f"got {bisimulation_transition_weight!r}"
                )
            self._check_coefficients(bisimulation_transition_weight=bisimulation_transition_weight)
        self.bisimulation_coef = float(bisimulation_coef)
        self.bisimulation_transition_weight = bisimulation_transition_weight
        self.bisimulation_form = check_choice("bisimulation_form", bisimulation_form, BISIMULATION_FORMS)
        super().__init__(policy, env, **kwargs)

    def _bisimulation_weight(self, batch: EncodedBatch) -> float | th.Tensor:
        weight = self.bisimulation_transition_weight
        if weight is None:
            return self.gamma
        if weight == "discount":
            return batch.discounts if self.model_targets == "n_step" else self.gamma
        return float(weight)

    def _representation_loss(self, batch: EncodedBatch) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        latents = batch.features
        elementwise = self.bisimulation_form == "elementwise_smooth_l1"
        if elementwise:  # the authors' order: the permutation, then the reward loss's sample of P_hat
            permutation = th.randperm(latents.shape[0], device=latents.device)
        model, total = self._latent_model_losses(batch)
        if not elementwise:
            permutation = th.randperm(latents.shape[0], device=latents.device)
        rewards = self._model_targets(batch)[0]
        weight = self._bisimulation_weight(batch)
        if elementwise:
            bisimulation = elementwise_bisimulation_loss(
                latents, rewards, model.next_mean, model.next_std, weight, permutation
            )
        else:
            weight = weight.reshape(-1) if isinstance(weight, th.Tensor) else weight
            bisimulation = bisimulation_loss(latents, rewards, model.next_mean, model.next_std, weight, permutation)  # type: ignore[arg-type]
        parts = {"bisimulation_loss": bisimulation, "transition_loss": model.transition, "reward_loss": model.reward}
        return total + self.bisimulation_coef * bisimulation, parts
