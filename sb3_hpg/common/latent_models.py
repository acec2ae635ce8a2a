"""
Latent models shared by DHPG and the representation-learning baselines: the probabilistic latent transition
model (DHPG's abstract tau_bar, DBC's and DeepMDP's P_hat), a latent reward model, and the two losses built on
them, the Gaussian negative log-likelihood of the next latent and the bisimulation-metric loss.
"""

from typing import NamedTuple

import torch as th
from torch import nn

from sb3_hpg.common.torch_layers import create_mlp_module

#: What the reward model of :class:`LatentModel` reads
REWARD_INPUTS = ("next_latent", "latent_action")
#: The transition models of :class:`LatentModel`
TRANSITION_MODELS = ("gaussian", "deterministic")
#: The SD forms of :class:`GaussianTransitionModel`
SIGMA_FORMS = ("log_tanh", "sigmoid")
#: The SD range of ``sigma_form="sigmoid"`` (the authors' ``ProbabilisticTransitionModel``)
SIGMOID_SIGMA_MIN, SIGMOID_SIGMA_MAX = 1e-4, 10.0


class GaussianTransitionModel(nn.Module):
    """
    Latent transition model P_hat(s' | s, a) (DHPG's abstract tau_bar_nu(s_bar' | s_bar, a_bar), DBC's and
    DeepMDP's P_hat(z' | z, a)): a diagonal Gaussian whose mean and log-SD are an MLP of (s, a); the log-SD is
    squashed into ``[log_std_min, log_std_max]``.

    :param state_dim: dimension of the (abstract) latent state (DHPG: of s_bar)
    :param action_dim: dimension of the (abstract) action (DHPG: of a_bar)
    :param net_arch: hidden layer sizes
    :param activation_fn: activation function
    :param log_std_min: lower bound of log sigma (``sigma_form="log_tanh"``)
    :param log_std_max: upper bound of log sigma (``sigma_form="log_tanh"``)
    :param sigma_form: ``"log_tanh"`` (default): ``sigma = exp(lo + (hi - lo) (tanh(x) + 1) / 2)`` with the log bounds
        above; ``"sigmoid"`` (the authors' ``ProbabilisticTransitionModel``): ``sigma = 1e-4 + (10 - 1e-4) sigmoid(x)``
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        log_std_min: float = -5.0,
        log_std_max: float = 2.0,
        sigma_form: str = "log_tanh",
    ) -> None:
        super().__init__()
        if log_std_min >= log_std_max:
            raise ValueError(f"log_std_min ({log_std_min}) must be < log_std_max ({log_std_max})")
        if sigma_form not in SIGMA_FORMS:
            raise ValueError(f"sigma_form (transition_sigma) must be one of {SIGMA_FORMS}, got {sigma_form!r}")
        self.state_dim = state_dim
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max
        self.sigma_form = sigma_form
        self.net = create_mlp_module(state_dim + action_dim, 2 * state_dim, net_arch, activation_fn)

    def forward(self, states: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        :return: mean and standard deviation of the next latent state, each ``(batch, state_dim)``
        """
        mean, raw_sigma = self.net(th.cat([states, actions.to(states.dtype)], dim=1)).float().chunk(2, dim=1)
        if self.sigma_form == "sigmoid":
            return mean, SIGMOID_SIGMA_MIN + (SIGMOID_SIGMA_MAX - SIGMOID_SIGMA_MIN) * th.sigmoid(raw_sigma)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (th.tanh(raw_sigma) + 1.0)
        return mean, log_std.exp()


def masked_gaussian_nll(mean: th.Tensor, std: th.Tensor, targets: th.Tensor, dones: th.Tensor) -> th.Tensor:
    """
    Negative log-likelihood (without the constant) of ``targets`` under the diagonal Gaussians (mean, std),
    averaged over dimensions, then over the non-terminal rows (after a termination the next observation is not
    a state of the task); 0 for a batch of terminal rows only.

    :param mean: ``(batch, dim)``
    :param std: ``(batch, dim)``
    :param targets: ``(batch, dim)``, used as they are (detach them for a fixed target)
    :param dones: ``(batch, 1)``, 1.0 where the transition terminates
    """
    nll = (0.5 * ((targets - mean) / std).pow(2) + th.log(std)).mean(dim=1, keepdim=True)
    not_terminal = 1.0 - dones
    return (nll * not_terminal).sum() / not_terminal.sum().clamp(min=1.0)


def bisimulation_loss(
    latents: th.Tensor,
    rewards: th.Tensor,
    next_mean: th.Tensor,
    next_std: th.Tensor,
    transition_weight: float,
    permutation: th.Tensor,
) -> th.Tensor:
    """
    Bisimulation-metric loss of a batch against a permutation of itself (DBC, DHPG's lax bisimulation eq. 30):
    ``mean_i (||z_i - z_j||_1 - |r_i - r_j| - c W2_ij)^2``, j = ``permutation[i]``, with
    ``W2_ij = sqrt(||mu_i - mu_j||^2 + ||sigma_i - sigma_j||^2)`` the 2-Wasserstein distance between the predicted
    next-latent Gaussians. The right-hand side is a detached target: only what produced ``latents`` learns.

    :param latents: z, ``(batch, dim)``, with gradient
    :param rewards: ``(batch, 1)``
    :param next_mean: mean of the predicted next latent, ``(batch, dim')``
    :param next_std: its standard deviation, ``(batch, dim')``
    :param transition_weight: c, the weight of the W2 term (DBC: gamma)
    :param permutation: a permutation of ``range(batch)``
    """
    distance = (latents - latents[permutation]).abs().sum(dim=1)
    with th.no_grad():
        reward_distance = (rewards - rewards[permutation]).abs().squeeze(1)
        mean, std = next_mean.detach(), next_std.detach()
        transition_distance = th.sqrt(
            (mean - mean[permutation]).pow(2).sum(dim=1) + (std - std[permutation]).pow(2).sum(dim=1)
        )
        target = reward_distance + transition_weight * transition_distance
    return (distance - target).pow(2).mean()


class LatentModelLosses(NamedTuple):
    """
    Output of :meth:`LatentModel.losses`.

    :param transition: loss of the transition model on the next latent
    :param reward: squared error of the reward model
    :param next_mean: mean of the predicted next latent (attached)
    :param next_std: its standard deviation (attached; ones for a deterministic model)
    """

    transition: th.Tensor
    reward: th.Tensor
    next_mean: th.Tensor
    next_std: th.Tensor


class LatentModel(nn.Module):
    """
    A latent MDP model on the encoder's features z = E(o): transition model P_hat(z' | z, a) and reward model.

    - ``transition_model="gaussian"``: :class:`GaussianTransitionModel`, trained by the Gaussian NLL of the
      next latent (DBC; the DeepMDP of the DBC code base); ``"deterministic"``: the same network's mean alone,
      trained by the squared L2 distance to the next latent (DeepMDP's deterministic model, where the
      Wasserstein transition loss reduces to a distance of the predictions).
    - ``reward_input="next_latent"``: R_hat(z_hat'), on a reparameterised sample of the predicted next latent
      (DBC's reward decoder); ``"latent_action"``: R_hat(z, a) (DeepMDP).

    The transition loss is masked on terminal transitions (after a termination the next observation is not a state
    of the task); the reward loss is not (the reward of a terminal step is a reward of the task).

    :param latent_dim: dimension of z
    :param action_dim: dimension of a
    :param net_arch: hidden layers of both networks
    :param activation_fn: activation function
    :param transition_model: ``"gaussian"`` or ``"deterministic"``
    :param reward_input: ``"next_latent"`` or ``"latent_action"``
    """

    def __init__(
        self,
        latent_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        transition_model: str = "gaussian",
        reward_input: str = "next_latent",
    ) -> None:
        super().__init__()
        if transition_model not in TRANSITION_MODELS:
            raise ValueError(f"transition_model must be one of {TRANSITION_MODELS}, got {transition_model!r}")
        if reward_input not in REWARD_INPUTS:
            raise ValueError(f"reward_input must be one of {REWARD_INPUTS}, got {reward_input!r}")
        self.transition_model_type = transition_model
        self.reward_input = reward_input
        self.transition_model = GaussianTransitionModel(latent_dim, action_dim, net_arch, activation_fn)
        reward_in = latent_dim if reward_input == "next_latent" else latent_dim + action_dim
        self.reward_model = create_mlp_module(reward_in, 1, net_arch, activation_fn)

    def losses(
        self, latents: th.Tensor, actions: th.Tensor, rewards: th.Tensor, next_latents: th.Tensor, dones: th.Tensor
    ) -> LatentModelLosses:
        """
        Transition and reward losses of 1-step transitions.

        :param latents: z_t, with gradient into the encoder
        :param actions: a_t
        :param rewards: r_t, ``(batch, 1)``
        :param next_latents: z_{t+1}, a fixed target (detached here)
        :param dones: termination of t -> t+1, ``(batch, 1)``
        """
        mean, std = self.transition_model(latents, actions)
        next_latents = next_latents.detach()
        if self.transition_model_type == "gaussian":
            transition = masked_gaussian_nll(mean, std, next_latents, dones)
            predicted = mean + std * th.randn_like(std)
        else:
            std = th.ones_like(mean)
            not_terminal = 1.0 - dones
            squared = (mean - next_latents).pow(2).sum(dim=1, keepdim=True)
            transition = (squared * not_terminal).sum() / not_terminal.sum().clamp(min=1.0)
            predicted = mean
        reward_features = predicted if self.reward_input == "next_latent" else th.cat([latents, actions], dim=1)
        reward = (self.reward_model(reward_features).float() - rewards).pow(2).mean()
        return LatentModelLosses(transition, reward, mean, std)
