"""
The learned continuous MDP homomorphism h = (f, g) of DHPG and its losses (paper section 6, eqs. 30-31).

Algorithm-independent: used unchanged by ``HomomorphicTD3`` and ``HomomorphicSAC``.
"""

from typing import NamedTuple

import torch as th
from torch import nn

# GaussianTransitionModel is shared with DBC / DeepMDP and lives in latent_models (importable from here, as before)
from sb3_hpg.common.latent_models import GaussianTransitionModel, bisimulation_loss, masked_gaussian_nll
from sb3_hpg.common.torch_layers import create_mlp_module, orthogonal_init

#: The distances of the lax bisimulation loss (``lax_distance``)
LAX_DISTANCES = ("paper", "authors")
#: The initialisations of the abstract side's networks (``weight_init``)
WEIGHT_INITS = ("default", "orthogonal")


def authors_lax_bisimulation_loss(
    abstract_states: th.Tensor,
    rewards: th.Tensor,
    next_mean: th.Tensor,
    next_std: th.Tensor,
    transition_weight: float | th.Tensor,
    permutation: th.Tensor,
) -> th.Tensor:
    """
    The authors' form of the lax bisimulation loss (``HPGAgent.get_lax_bisim``, ``lax_distance="authors"``):
    ``mean_i (d_i - (rho_i + c_i w_i))^2`` with ``d_i`` the per-dimension mean of smooth-L1 between f(s_i) and f(s_j),
    ``rho_i`` smooth-L1 between the rewards, ``w_i`` the per-dimension 2-Wasserstein distance
    ``sqrt((mu_i - mu_j)^2 + (sigma_i - sigma_j)^2)`` averaged over dimensions, and ``c_i`` the weight (a float or
    each sample's ``(batch, 1)`` discount). The target is detached: only f (and the encoder) learn from it.
    """
    distance = nn.functional.smooth_l1_loss(abstract_states, abstract_states[permutation], reduction="none").mean(1)
    with th.no_grad():
        reward_distance = nn.functional.smooth_l1_loss(rewards, rewards[permutation], reduction="none").mean(1)
        mean, std = next_mean.detach(), next_std.detach()
        transition_distance = th.sqrt((mean - mean[permutation]).pow(2) + (std - std[permutation]).pow(2)).mean(1)
        weight = transition_weight.reshape(-1) if isinstance(transition_weight, th.Tensor) else transition_weight
        target = reward_distance + weight * transition_distance
    return (distance - target).pow(2).mean()


class HomomorphismLosses(NamedTuple):
    """
    Output of :meth:`MDPHomomorphism.losses`.

    :param lax_bisimulation: L_lax (eq. 30)
    :param transition: transition term of L_h (eq. 31): Gaussian NLL of f(s_{t+1})
    :param reward: reward term of L_h (eq. 31)
    :param abstract_states: s_bar_t = f(s_t), still attached to the graph
    :param abstract_actions: a_bar_t = g(s_t, a_t), still attached to the graph
    :param action_spread: the anti-collapse term of g (:meth:`MDPHomomorphism.action_spread_loss`) when used
    """

    lax_bisimulation: th.Tensor
    transition: th.Tensor
    reward: th.Tensor
    abstract_states: th.Tensor
    abstract_actions: th.Tensor
    action_spread: th.Tensor | None = None


class CoordinateProjection(nn.Module):
    """
    A fixed (parameter-free) map that keeps some coordinates of its input: a ground-truth f or g when the
    environment's symmetry is known (e.g. 3D mountain car: f(x, y, vx, vy) = (x, vx), g_s(ax, ay) = ax).

    :param indices: the coordinates kept, in order
    :param offset: added to every index (g reads the concatenation (s, a), so action indices are offset by |s|)
    """

    def __init__(self, indices: list[int] | tuple[int, ...], offset: int = 0) -> None:
        super().__init__()
        if len(indices) == 0:
            raise ValueError("A coordinate projection needs at least one index")
        self.register_buffer("indices", th.as_tensor([int(i) + offset for i in indices], dtype=th.long))

    def forward(self, inputs: th.Tensor) -> th.Tensor:
        return inputs.index_select(-1, self.indices)


class MDPHomomorphism(nn.Module):
    """
    Learned continuous MDP homomorphism h = (f_phi, g_eta) with the abstract MDP models of DHPG:

    - ``state_encoder`` f_phi(s) -> s_bar
    - ``action_encoder`` g_eta(s, a) -> a_bar (state-dependent, tanh-bounded to [-1, 1] like actions)
    - ``transition_model`` tau_bar_nu(s_bar' | s_bar, a_bar), diagonal Gaussian
    - ``reward_model`` R_bar_rho(s_bar'), the reward predicted from the predicted next abstract state,
      so that R(s, a) = R_bar(f(s), g(s, a)) can hold

    The losses (:meth:`losses`) use 1-step transitions (s_t, a_t, r_t, s_{t+1}), as the theory's tau and R.

    Choices the paper leaves open, as implemented here:

    - lax bisimulation loss (eq. 30): ``mean_i (||f(s_i) - f(s_j)||_1 - |r_i - r_j| - alpha W2_ij)^2`` with
      j a random permutation of the batch and ``W2_ij = sqrt(||mu_i - mu_j||^2 + ||sigma_i - sigma_j||^2)``
      between the predicted next-abstract-state Gaussians. The right-hand side is a detached target (as in
      DBC): only f (and the pixel encoder) learn from it. The distance is the paper's L1 norm. Since
      ``||x||_2 <= ||x||_1``, the target's transition term never grows faster than the abstract distance when
      alpha < 1, so the fixed point is bounded (the authors' per-dimension mean of smooth-L1 against an
      unnormalised W2 has no such guarantee).
    - transition term of eq. 31: Gaussian negative log-likelihood of the detached f(s_{t+1}) under
      tau_bar(f(s_t), g(s_t, a_t)) (rather than the paper's squared error on one sample), masked on
      terminal transitions (after a termination the next observation is not a state of the task).
    - reward term of eq. 31: squared error of R_bar on a reparameterised sample of the predicted next
      abstract state against r_t.
    - what else trains f and g, outside this module: the abstract critic's TD loss (the paper's
      L_abstract_critic(psi_bar, phi, eta); the algorithms' ``detach_abstract_critic_inputs=False``, default) and,
      optionally, :meth:`action_spread_loss`. The losses above are blind to the scale of g's output (tau_bar can
      undo any shrinking), so on their own they let g collapse in the action: see ``benchmarks/RESULTS.md``.

    :param state_dim: dimension of the latent state s (the pixel encoder's features, or the observation)
    :param action_dim: dimension of the action a
    :param abstract_state_dim: dimension of s_bar (paper: 50)
    :param abstract_action_dim: dimension of a_bar (default: ``action_dim``; smaller is an "action collapse")
    :param net_arch: hidden layers of f, g, tau_bar and R_bar (default ``[256]``)
    :param activation_fn: activation function
    :param true_homomorphism: a known ground-truth map instead of learned f and g (the paper's "DHPG + true
        (f, g)"): ``dict(state_indices=[...], action_indices=[...])``, coordinate projections of s and a; the
        abstract dimensions are then their lengths, and only tau_bar and R_bar are learned
    :param transition_sigma: the SD form of tau_bar: ``"log_tanh"`` (default, log-SD squashed into [-5, 2]) or
        ``"sigmoid"`` (the authors': ``1e-4 + (10 - 1e-4) sigmoid``)
    :param weight_init: ``"default"`` (PyTorch's) or ``"orthogonal"`` (the authors' ``weight_init``: orthogonal weights,
        zero biases, tau_bar's mean and SD heads each orthogonal)
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        abstract_state_dim: int = 50,
        abstract_action_dim: int | None = None,
        net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        true_homomorphism: dict[str, list[int]] | None = None,
        transition_sigma: str = "log_tanh",
        weight_init: str = "default",
    ) -> None:
        super().__init__()
        if weight_init not in WEIGHT_INITS:
            raise ValueError(f"weight_init must be one of {WEIGHT_INITS}, got {weight_init!r}")
        if true_homomorphism is not None:
            unknown = set(true_homomorphism) - {"state_indices", "action_indices"}
            if unknown or not {"state_indices", "action_indices"} <= set(true_homomorphism):
                raise ValueError(
                    f"true_homomorphism needs exactly the keys state_indices and action_indices, got {true_homomorphism}"
                )
            state_indices, action_indices = true_homomorphism["state_indices"], true_homomorphism["action_indices"]
            if any(not 0 <= i < state_dim for i in state_indices) or any(
                not 0 <= i < action_dim for i in action_indices
            ):
                raise ValueError(
                    f"true_homomorphism indices out of range for a {state_dim}-d state and a {action_dim}-d action: {true_homomorphism}"
                )
            abstract_state_dim, abstract_action_dim = len(state_indices), len(action_indices)
        abstract_action_dim = action_dim if abstract_action_dim is None else abstract_action_dim
        net_arch = [256] if net_arch is None else list(net_arch)
        for name, value in [
            ("state_dim", state_dim),
            ("action_dim", action_dim),
            ("abstract_state_dim", abstract_state_dim),
            ("abstract_action_dim", abstract_action_dim),
        ]:
            if int(value) < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        self.state_dim = state_dim
        self.action_dim = action_dim
        self.abstract_state_dim = abstract_state_dim
        self.abstract_action_dim = abstract_action_dim

        self.true_homomorphism = true_homomorphism
        self.state_encoder: nn.Module
        self.action_encoder: nn.Module
        if true_homomorphism is None:
            self.state_encoder = create_mlp_module(state_dim, abstract_state_dim, net_arch, activation_fn)
            self.action_encoder = create_mlp_module(
                state_dim + action_dim, abstract_action_dim, net_arch, activation_fn, squash_output=True
            )
        else:
            self.state_encoder = CoordinateProjection(true_homomorphism["state_indices"])
            self.action_encoder = CoordinateProjection(true_homomorphism["action_indices"], offset=state_dim)
        self.transition_model = GaussianTransitionModel(
            abstract_state_dim, abstract_action_dim, net_arch, activation_fn, sigma_form=transition_sigma
        )
        self.reward_model = create_mlp_module(abstract_state_dim, 1, net_arch, activation_fn)
        self.weight_init = weight_init
        if weight_init == "orthogonal":
            self.apply(orthogonal_init)
            # tau_bar's last layer holds the mean and the SD heads: each orthogonal on its own (two heads, as theirs)
            last = [module for module in self.transition_model.net if isinstance(module, nn.Linear)][-1]
            with th.no_grad():
                for head in last.weight.chunk(2, dim=0):
                    nn.init.orthogonal_(head)

    def encode_state(self, states: th.Tensor) -> th.Tensor:
        """s_bar = f(s) (fp32, under bf16 autocast too)."""
        return self.state_encoder(states).float()

    def encode_action(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """a_bar = g(s, a) (fp32, under bf16 autocast too)."""
        return self.action_encoder(th.cat([states, actions.to(states.dtype)], dim=-1)).float()

    def encode_action_samples(self, states: th.Tensor, actions: th.Tensor, train_parameters: bool = True) -> th.Tensor:
        """
        a_bar = g(s, a_k) for K actions per state, ``(batch, state_dim)`` and ``(K, batch, action_dim)`` ->
        ``(K, batch, abstract_action_dim)`` (fp32, under bf16 autocast too): :meth:`encode_action` on the states
        repeated K times, computed without repeating them. g's first layer is split, W [s; a] + b =
        (W_s s + b) + W_a a: its state part runs once per state, and the K x batch rows of the first hidden layer
        come from one fused multiply-add (``baddbmm``), rectified in place.

        :param states: s, ``(batch, state_dim)``
        :param actions: K actions per state, ``(K, batch, action_dim)``
        :param train_parameters: if False, g's parameters are used detached: gradients still reach ``states`` and
            ``actions`` (e.g. the acting policy, through the lifting loss) but none of g's weight gradients, most
            of the backward pass over the K x batch rows, is computed
        """
        if states.dim() != 2 or actions.dim() != 3 or actions.shape[1] != states.shape[0]:
            raise ValueError(
                f"encode_action_samples needs states (batch, state_dim) and actions (K, batch, action_dim), got "
                f"{tuple(states.shape)} and {tuple(actions.shape)}"
            )
        encoder = self.action_encoder
        layers = list(encoder) if isinstance(encoder, nn.Sequential) else []
        if not layers or not isinstance(layers[0], nn.Linear):  # a ground-truth projection: repeat the states
            return self.encode_action(states.expand(actions.shape[0], *states.shape), actions)

        def parameter(tensor: th.Tensor | None) -> th.Tensor | None:
            return tensor if tensor is None or train_parameters else tensor.detach()

        first = layers[0]
        weight = first.weight if train_parameters else first.weight.detach()
        state_part = nn.functional.linear(states, weight[:, : self.state_dim], parameter(first.bias))  # (B, H)
        action_weight = weight[:, self.state_dim :].t().expand(actions.shape[0], -1, -1)  # (K, |A|, H)
        hidden = th.baddbmm(state_part, actions.to(states.dtype), action_weight.to(states.dtype))  # (K, B, H)
        after_linear = True
        for layer in layers[1:]:
            if isinstance(layer, nn.Linear):
                hidden = nn.functional.linear(hidden, parameter(layer.weight), parameter(layer.bias))  # type: ignore[arg-type]
                after_linear = True
                continue
            if any(True for _ in layer.parameters()):
                raise TypeError(f"encode_action_samples supports Linear layers and parameter-free modules, got {layer}")
            # in place after a linear layer, whose backward does not read its output
            hidden = th.relu_(hidden) if type(layer) is nn.ReLU and after_linear else layer(hidden)
            after_linear = False
        return hidden.float()

    def forward(self, states: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """:return: (f(s), g(s, a))"""
        return self.encode_state(states), self.encode_action(states, actions)

    def action_spread_loss(self, states: th.Tensor, n_actions: int = 8, target_std: float = 0.3) -> th.Tensor:
        """
        Anti-collapse term on g (a VICReg-style variance hinge, per state): for each state, the SD of every
        abstract action dimension of g(s, a) over ``n_actions`` uniform actions a in [-1, 1]^|A| is pushed up to
        ``target_std`` and left alone above it: ``mean relu(target_std - sqrt(Var_a g_k(s, a) + 1e-4))``. Scale-free
        losses (the transition and reward models, the abstract critic) can absorb any shrinking of g, so nothing
        else keeps g's image open. The identity map has SD 1/sqrt(3) = 0.577 per dimension; a map that ignores
        some action directions (a true homomorphism of a symmetric task) still meets the target through the others.
        The states are detached: the term shapes g, not the encoder.

        :param states: s, ``(batch, state_dim)``
        :param n_actions: uniform actions per state
        :param target_std: the SD floor
        """
        states = states.detach()
        actions = th.rand((n_actions, states.shape[0], self.action_dim), device=states.device) * 2.0 - 1.0
        abstract_actions = self.encode_action_samples(states, actions)
        std = (abstract_actions.var(dim=0) + 1e-4).sqrt()
        return th.relu(target_std - std).mean()

    def losses(
        self,
        states: th.Tensor,
        actions: th.Tensor,
        rewards: th.Tensor,
        next_states: th.Tensor,
        dones: th.Tensor,
        lax_transition_weight: float | th.Tensor = 0.99,
        lax_distance: str = "paper",
    ) -> HomomorphismLosses:
        """
        Lax bisimulation and homomorphism losses on a batch of 1-step transitions.

        :param states: s_t, ``(batch, state_dim)``; gradients flow into whatever produced it (the encoder)
        :param actions: a_t, ``(batch, action_dim)``
        :param rewards: r_t, ``(batch, 1)``
        :param next_states: s_{t+1}, ``(batch, state_dim)`` (used as a detached target)
        :param dones: 1.0 where t -> t+1 is a termination, ``(batch, 1)``
        :param lax_transition_weight: alpha, the weight of the W2 term in the lax bisimulation target (a float, or
            each sample's weight, ``(batch, 1)``)
        :param lax_distance: ``"paper"`` (L1 distance, vector W2) or ``"authors"``
            (:func:`authors_lax_bisimulation_loss`)
        """
        batch_size = states.shape[0]
        if batch_size < 2:
            raise ValueError("The lax bisimulation loss compares pairs of transitions: the batch needs >= 2 samples")
        abstract_states, abstract_actions = self(states, actions)
        mean, std = self.transition_model(abstract_states, abstract_actions)

        # Lax bisimulation (eq. 30): the right-hand side is a detached target.
        permutation = th.randperm(batch_size, device=states.device)
        if lax_distance == "authors":
            lax_loss = authors_lax_bisimulation_loss(
                abstract_states, rewards, mean, std, lax_transition_weight, permutation
            )
        elif lax_distance == "paper":
            weight = lax_transition_weight
            if isinstance(weight, th.Tensor):
                weight = weight.reshape(-1)
            lax_loss = bisimulation_loss(abstract_states, rewards, mean, std, weight, permutation)  # type: ignore[arg-type]
        else:
            raise ValueError(f"lax_distance must be one of {LAX_DISTANCES}, got {lax_distance!r}")

        # Homomorphism loss (eq. 31), transition term: NLL of f(s_{t+1}) under tau_bar, terminal steps masked.
        with th.no_grad():
            next_abstract_states = self.encode_state(next_states)
        transition_loss = masked_gaussian_nll(mean, std, next_abstract_states, dones)

        # Reward term: R_bar on a sample of the predicted next abstract state.
        predicted_next_abstract_states = mean + std * th.randn_like(std)
        reward_loss = (self.reward_model(predicted_next_abstract_states).float() - rewards).pow(2).mean()
        return HomomorphismLosses(lax_loss, transition_loss, reward_loss, abstract_states, abstract_actions)


# ---------------------------------------------------------------------- diagnostics of the learned map


def action_probe_points(action_dim: int, n_points: int, device: th.device | str = "cpu") -> th.Tensor:
    """
    Fixed probe actions covering [-1, 1]^|A|, ``(n_points, action_dim)``: an even grid (ends included) for a 1-d
    action, the first points of an unscrambled Sobol sequence (corner -1 included) otherwise. Deterministic: it
    draws nothing from torch's global generator, so logging diagnostics never changes a training run.
    """
    if n_points < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points}")
    if action_dim == 1:
        return th.linspace(-1.0, 1.0, n_points, device=device).unsqueeze(1)
    points = th.quasirandom.SobolEngine(action_dim, scramble=False).draw(n_points)
    return (2.0 * points - 1.0).to(device)


def action_image(homomorphism: MDPHomomorphism, states: th.Tensor, probe_actions: th.Tensor) -> th.Tensor:
    """
    g(s, .) on the probe actions for every state: ``(n_points, batch, abstract_action_dim)``, without gradient.

    :param homomorphism: the map (f, g)
    :param states: s, ``(batch, state_dim)``
    :param probe_actions: ``(n_points, action_dim)``, e.g. from :func:`action_probe_points`
    """
    n_points, batch = probe_actions.shape[0], states.shape[0]
    with th.no_grad():
        return homomorphism.encode_action_samples(states, probe_actions.unsqueeze(1).expand(n_points, batch, -1))


def action_image_width(image: th.Tensor) -> th.Tensor:
    """
    Width of g's image per state: max - min of g(s, a) over the probe actions, averaged over the abstract action
    dimensions, ``(batch,)``. 0 for a g that ignores its action; 2 for the identity on [-1, 1].

    :param image: output of :func:`action_image`, ``(n_points, batch, abstract_action_dim)``
    """
    return (image.amax(dim=0) - image.amin(dim=0)).mean(dim=1)


def fraction_outside_image(image: th.Tensor, abstract_actions: th.Tensor) -> float:
    """
    Fraction of abstract actions (e.g. samples of pi_bar(. | f(s))) outside the image of g(s, .), per state,
    the image taken as the per-dimension box [min, max] of g over the probe actions (exact for a 1-d abstract
    action, an outer bound otherwise).

    :param image: output of :func:`action_image`, ``(n_points, batch, abstract_action_dim)``
    :param abstract_actions: ``(n_samples, batch, abstract_action_dim)``
    """
    low, high = image.amin(dim=0), image.amax(dim=0)
    outside = (abstract_actions < low) | (abstract_actions > high)
    return outside.any(dim=-1).float().mean().item()


def action_jacobian_min_singular_value(
    homomorphism: MDPHomomorphism, states: th.Tensor, actions: th.Tensor
) -> th.Tensor:
    """
    Smallest singular value of the Jacobian dg/da at (s, a) for every row, ``(batch,)``: 0 where g is locally
    insensitive to (some direction of) the action, as the deterministic HPG theorem's local bijectivity forbids.
    """

    def g(state: th.Tensor, action: th.Tensor) -> th.Tensor:
        return homomorphism.encode_action(state.unsqueeze(0), action.unsqueeze(0)).squeeze(0)

    with th.no_grad():
        jacobians = th.func.vmap(th.func.jacrev(g, argnums=1))(states.detach(), actions.detach())
        return th.linalg.svdvals(jacobians).amin(dim=-1)


def gradient_norm_ratio(
    loss: th.Tensor, reference_loss: th.Tensor, parameters: list[nn.Parameter]
) -> tuple[float, float]:
    """
    ||d loss / d theta|| / ||d reference_loss / d theta|| and the cosine between the two gradients, over
    ``parameters`` (e.g. the lifting loss against the SAC actor loss, on the acting policy). Keeps the graphs.
    """
    parameters = [p for p in parameters if p.requires_grad]
    grads = th.autograd.grad(loss, parameters, retain_graph=True, allow_unused=True)
    reference = th.autograd.grad(reference_loss, parameters, retain_graph=True, allow_unused=True)
    flat = th.cat(
        [(g if g is not None else th.zeros_like(p)).flatten() for g, p in zip(grads, parameters, strict=True)]
    )
    flat_ref = th.cat(
        [(g if g is not None else th.zeros_like(p)).flatten() for g, p in zip(reference, parameters, strict=True)]
    )
    norm, norm_ref = flat.norm(), flat_ref.norm()
    ratio = (norm / norm_ref.clamp(min=1e-12)).item()
    cosine = (flat @ flat_ref / (norm * norm_ref).clamp(min=1e-12)).item()
    return ratio, cosine
