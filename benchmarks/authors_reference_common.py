"""
Shared machinery of ``benchmarks/check_authors_reference.py``: our ``defaults="authors"`` models against the DHPG
authors' agents (github.com/sahandrez/homomorphic_policy_gradient, any checkout; checked at bf24c87), imported from
``--hpg-path`` (not a dependency, not copied; ``hydra`` and ``omegaconf``, imported there but unused by the agents'
updates, are stubbed if not installed; the checkout is not modified).

What an algorithm's module (``benchmarks/authors_reference_<algo>.py``) uses:

- :func:`import_authors`: the authors' modules (``agents.sac``, ``agents.stochastic_hpg``, ``models.core``, ...).
- :class:`Pair` / :func:`linear_pairs`: one reference parameter and the parameter(s) of ours it equals (several of
  ours concatenated along dim 0 where they split one of theirs: SB3's ``mu`` and ``log_std`` heads are the halves
  of their actor's last layer, our transition model's one output layer is their ``fc_mu`` and ``fc_sigma``).
- :func:`copy_to_reference` / :func:`sync_optimisers`: put the reference in our exact state before each update:
  weights, targets and every Adam moment and step count (the log-temperature too).
- :func:`compare_pairs` / :func:`loss_rows` / :func:`step_ok`: the checks of one update from the same state.
- :func:`state_batches` / :func:`pixel_batches`, :func:`samples`: the same batches for both sides.
- :func:`reference_draws`: the reference's one draw that is not torch's: ``np.random.permutation`` (the lax
  bisimulation pairs) replaced by ``torch.randperm`` (ours), so that both sides take the same draws from
  ``torch.manual_seed``.
- :func:`with_terminal_rows` / :func:`reference_discount`: batches with terminal rows (~25%), ours reading them as
  terminations (``dones`` 1, no bootstrap) and the reference with discount 0 there (see below).
- :func:`free_running` (:class:`Case` based) / :func:`free_running_verdict`: ``--free-updates`` (20) updates with no
  re-sync, against the reference's own rounding (see below).
- :func:`orthogonality` / :func:`initialisation_check`: the structure of the two sides' initial weights.
- :class:`RoundedShift` / :func:`check_rounded_shift`: the reference's ``RandomShiftsAug`` rounded to integers, so
  that every augmented check feeds both sides identical images (its bilinear ``grid_sample`` is our integer shift
  only up to fp32 rounding, up to 3.7e-3 of a grey level seen, which reaches every weight downstream of the encoder),
  and the check that the rounded shift is ours exactly, from the same draws.

Tolerances (:data:`TIGHT`), as ``check_drqv2_reference.py``: one update from the same state moves every weight by
~lr per Adam step, insensitive to fp32 rounding of the gradients, so rounding-level differences stay ~1e-7 while a
real mismatch (an input, target, noise draw, SD bound, weight, detach) moves whole groups by a sizeable fraction of
their change. Per parameter: every element |dw| <= atol + rtol |w| and ||dw|| <= update_rtol ||w - w_before||;
losses |dl| <= loss_atol + loss_rtol |l|. One exception, at a parameter's first Adam step only: the step is
lr g / (|g| + 1e-8), so an element whose gradient is at the rounding floor (|g| ~ 1e-9, a cancellation; typically a
zero-initialised bias of a hidden layer) moves by a rounding-dependent fraction of lr on either side: there the
elementwise bound is ``first_step_atol`` (0.25 lr) + rtol |w|, and the parameter's weight-change bound is over the
elements that the reference's first step moved by >= 0.5 lr (|g| >~ eps; a mismatch of the update still moves
those): on a 2-core AMD EPYC with AVX2 only (Zen 3), the stochastic DHPG's zero-initialised ``transition.fc.1.bias``
(256 elements, many at the rounding floor) differed by 1.09e-2 of its change over all elements, 0.95e-2 on AVX-512,
at the code before and after the channels-last change alike.

Terminal rows. The authors' dm_env wrapper stores ``discount = time_step.discount or 1.0`` (``utils/dmc.py`` :202):
a termination's discount 0 becomes 1, their n-step discount stays gamma^n and they bootstrap past a termination
(no DMC suite task but LQR terminates). Ours does not bootstrap at a termination (``dones`` 1: the theory's). The
terminal cases (:func:`with_terminal_rows`, 25% of the rows) feed the reference discount 0 at those rows (their
``r + discount V`` with the discount a termination has in dm_env: what an equivalent of ours computes,
:func:`reference_discount`) and compare everything that the terminal rows reach through the TD targets at
:data:`TIGHT`. Ours and theirs also treat terminal rows differently by design in the homomorphism losses (the lax
bisimulation's W2 weight is ours gamma^n where theirs is then the 0 discount; our transition NLL leaves terminal rows
out, theirs averages over every row): the parameters these reach (f, g, the transition model, the abstract critic
and actor, and HomomorphicTD3's actor through its abstract term) are reported there, not gated (``Case.reported_only``).
A note beside each terminal case gives the critic loss of their update on the discount as their wrapper stores it.

Free running (:func:`free_running`). Stepwise, every update starts from our state; free running, each side runs
``--free-updates`` (20) updates from the same initial state with no re-sync, so that state carried from update to
update (Adam moments and step counts, targets, the delayed-update phase, the temperature) is compared too. fp32
trajectories drift apart from rounding, so the bound is the reference's own drift under rounding-only perturbations
(:data:`FREE`, :func:`perturb_copies`): the reference against copies of itself run with fused Adam (ours runs fused
Adam, their agent PyTorch's for-loop Adam; foreach is bit for bit the for-loop on the CPU, so it is no perturbation)
and with every parameter moved by one ulp (one rounding of each weight; two seeds). The max |dw| over all weights
is printed beside the copies' but not gated: it is decided by rare rounding-floor events (a weight whose gradient
is at fp32's noise level, e.g. a zero-initialised bias whose gradient cancels, takes Adam steps of up to lr with a
rounding-decided sign): over 30 runs (the state cases of hpg_td3, hpg_sac and drq, |A| 1 and 6, the check's seeds
and 4 others each; ``results/authors_reference_free_running_seeds.json``) the rounding-only copies' max ranged from
1.5e-8 to 1.1e-3, and ours' max exceeded 10 times the largest of the three copies' once (HomomorphicTD3, |A| = 6:
2.8e-5 against 1.4e-6, its median |dw| 0): a max criterion would fail a correct update by chance. Gated
(:func:`free_running_verdict`): per compared parameter, the median |dw|, which those events do not move, within
``factor`` (10) times the largest copy's (floored at one fp32 rounding of the parameter's median |w|): ours' is
mostly 0 (most weights stay bit for bit equal to theirs), the copies' ~1 ulp; the worst ratio over the 30 runs was
1.9, so 10 leaves room for a rounding cascade that reaches a whole parameter in ours and in no copy. The check also
requires (``detects_mismatch``) that a copy of the reference with a 1% larger learning rate fails the same
criterion: its worst ratio was >= 699 (HomomorphicTD3's groups) and >= 8.4e4 (the SAC family's tensors).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib
import importlib.util
import sys
import time
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from torch import nn

#: one update from the same state (see the module docstring)
TIGHT: dict[str, float] = dict(
    atol=1e-6, rtol=1e-5, update_rtol=1e-2, loss_atol=1e-6, loss_rtol=1e-5, first_step_atol=2.5e-5
)
GAMMA = 0.99
N_STEPS = 3
#: the authors' first update: their training calls ``agent.update(replay_iter, step)`` once ``global_step`` reaches
#: ``num_seed_frames // action_repeat`` = 4000 // 2 (``train.py`` :149--151, :209--210, ``cfgs/config.yaml``): the
#: k-th update of a check is their step ``AUTHORS_FIRST_STEP + k - 1``
AUTHORS_FIRST_STEP = 2000
#: the share of terminal rows of a terminal case's batches (:func:`with_terminal_rows`)
TERMINAL_FRACTION = 0.25
#: the free-running comparison (:func:`free_running`; the module docstring): ``updates`` free updates, ours' median
#: |dw| of every parameter within ``factor`` times the largest of the reference's rounding-only copies'; the mismatch
#: copy's learning rate is ``mismatch_lr`` times theirs
FREE: dict[str, float] = dict(updates=20, factor=10.0, mismatch_lr=1.01)


# ------------------------------------------------------------------------------------------------ the reference
def import_authors(path: Path, modules: list[str]) -> dict[str, types.ModuleType]:
    """
    Import ``modules`` (e.g. ``["agents.sac", "agents.stochastic_hpg"]``) from the authors' checkout at ``path``;
    ``hydra`` and ``omegaconf`` are stubbed when not installed. ``sys.path`` and the stubs are restored afterwards
    (the loaded modules stay in ``sys.modules`` under their names: ``agents``, ``models``, ``utils``).
    """
    if not (path / "agents" / "stochastic_hpg.py").is_file():
        raise SystemExit(
            f"{path}/agents/stochastic_hpg.py not found: --hpg-path must be a checkout of the authors' code"
        )
    stubs: dict[str, types.ModuleType] = {}
    for name in ("hydra", "omegaconf"):
        if importlib.util.find_spec(name) is None:
            stub = types.ModuleType(name)
            if name == "omegaconf":
                stub.OmegaConf = None  # type: ignore[attr-defined]
            stubs[name] = stub
    for name in ("agents", "models", "utils"):  # names of the checkout's packages: nothing else may hold them
        module = sys.modules.get(name)
        if module is not None and not str(getattr(module, "__file__", "") or "").startswith(str(path)):
            raise SystemExit(
                f"a module named {name!r} is already imported from elsewhere ({module}): run in a fresh process"
            )
    saved = {name: sys.modules.get(name) for name in stubs}
    sys.modules.update(stubs)
    sys.path.insert(0, str(path))
    try:
        return {name: importlib.import_module(name) for name in modules}
    finally:
        sys.path.remove(str(path))
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


@contextlib.contextmanager
def reference_draws() -> Iterator[None]:
    """
    While the reference updates, ``np.random.permutation(n)`` is ``torch.randperm(n)``: ours draws the lax
    bisimulation pairs from torch, theirs from numpy; with this both take the same draw of the same generator in
    the same order (the computation is the reference's). ``RandomShiftsAug``'s shifts need no replacement draw: its
    ``torch.randint(0, 2 pad + 1, (n, 1, 1, 2))`` draws the same numbers as our ``torch.randint(-pad, pad + 1, (n, 2))``
    (plus pad) and applies them to the same axes; its images are rounded (:class:`RoundedShift`).
    """
    permutation = np.random.permutation

    def torch_permutation(n: Any) -> np.ndarray:
        if not isinstance(n, (int, np.integer)):
            return permutation(n)
        return th.randperm(int(n)).numpy()

    np.random.permutation = torch_permutation  # type: ignore[assignment]
    try:
        yield
    finally:
        np.random.permutation = permutation  # type: ignore[assignment]


# ------------------------------------------------------------------------------------------------ augmentation
class RoundedShift(nn.Module):
    """
    The reference's ``RandomShiftsAug`` (``agents/drqv2.py``, used by every augmenting agent of the checkout) with
    its output rounded to integers. Its bilinear ``grid_sample`` on a grid at the pixel centres of the padded image is
    an integer shift up to fp32 rounding of the grid (up to 3.7e-3 of a grey level seen on a 2-core AMD EPYC, Zen 3,
    AVX2), ours (``sb3_hpg.common.augmentation.random_shift``) the exact shift from the same ``torch.randint`` draw:
    rounded, both sides take identical images (:func:`check_rounded_shift`; ``tests/test_reference_rounded_shift.py``).
    Unrounded, that difference reaches the encoder's gradient and, through the features, every weight stepped with
    them (the action encoder, the critics, the actor), beyond :data:`TIGHT`. The draws and the computation stay the
    reference's: only its output's rounding error is removed.
    """

    def __init__(self, aug: nn.Module) -> None:
        super().__init__()
        self.aug = aug

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.aug(x).round()


def check_rounded_shift(aug: nn.Module, seed: int = 5, pad: int = 4) -> dict[str, Any]:
    """
    The reference's shift ``aug`` (unwrapped) against ours on the same images (64 x 9x84x84, uint8) and RNG state:
    ``max_abs_grey_levels`` of the unrounded difference, ``same_after_rounding`` (:class:`RoundedShift` equals ours
    exactly), ``same_draws`` (both leave torch's RNG in the same state: the later draws of an update stay paired).
    """
    from sb3_hpg.common.augmentation import random_shift

    if isinstance(aug, RoundedShift):
        aug = aug.aug
    images = th.randint(0, 256, (64, 9, 84, 84), dtype=th.uint8, generator=th.Generator().manual_seed(seed))
    saved = th.get_rng_state()
    try:
        th.manual_seed(seed)
        theirs = aug(images.float())
        their_state = th.get_rng_state()
        th.manual_seed(seed)
        ours = random_shift(images, pad).float()
        our_state = th.get_rng_state()
    finally:
        th.set_rng_state(saved)
    max_abs = float((theirs - ours).abs().max())
    same = bool(th.equal(theirs.round(), ours))
    same_draws = bool(th.equal(their_state, our_state))
    return dict(
        max_abs_grey_levels=max_abs,
        same_after_rounding=same,
        same_draws=same_draws,
        ok=same and same_draws and max_abs < 0.01,
    )


# ------------------------------------------------------------------------------------------------ parameter pairs
@dataclasses.dataclass
class Pair:
    """One reference parameter (or tensor) and the parameter(s) of ours that equal it, concatenated along dim 0."""

    name: str
    ours: list[th.Tensor]
    theirs: th.Tensor
    #: rows [start, stop) of ours (concatenated) where one of ours is several of theirs
    rows: tuple[int, int] | None = None

    def join(self, values: list[th.Tensor]) -> th.Tensor:
        value = values[0] if len(values) == 1 else th.cat(values, dim=0)
        if self.rows is not None:
            value = value[self.rows[0] : self.rows[1]]
        return value.reshape(self.theirs.shape)

    def our_value(self) -> th.Tensor:
        return self.join([p.detach() for p in self.ours])


def linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def module_pairs(name: str, ours: nn.Module, theirs: nn.Module) -> list[Pair]:
    """Every parameter of two modules of the same layout, in order."""
    ours_p, theirs_p = list(ours.parameters()), list(theirs.parameters())
    shapes = [tuple(p.shape) for p in ours_p], [tuple(p.shape) for p in theirs_p]
    if shapes[0] != shapes[1]:
        raise SystemExit(f"{name}: parameter shapes differ, ours {shapes[0]} vs reference {shapes[1]}")
    return [Pair(f"{name}.{i}", [o], t) for i, (o, t) in enumerate(zip(ours_p, theirs_p, strict=True))]


def linear_pairs(name: str, ours: list[nn.Linear | list[nn.Linear]], theirs: list[nn.Linear]) -> list[Pair]:
    """Linear layers in order; an entry of ours that is a list of layers is their concatenation (output rows)."""
    if len(ours) != len(theirs):
        raise SystemExit(f"{name}: {len(ours)} layers of ours vs {len(theirs)} of the reference")
    pairs = []
    for i, (o, t) in enumerate(zip(ours, theirs, strict=True)):
        group = o if isinstance(o, list) else [o]
        for attr in ("weight", "bias"):
            pair = Pair(f"{name}.{i}.{attr}", [getattr(layer, attr) for layer in group], getattr(t, attr))
            if sum(p.numel() for p in pair.ours) != pair.theirs.numel():
                raise SystemExit(f"{pair.name}: shapes differ")
            pairs.append(pair)
    return pairs


def actor_pairs(name: str, ours: Any, theirs: Any) -> list[Pair]:
    """SB3's SAC actor (latent_pi, mu, log_std) against the authors' ``StochasticActor`` (one MLP to 2 |A|)."""
    return linear_pairs(name, [*linears(ours.latent_pi), [ours.mu, ours.log_std]], linears(theirs.policy))


def critic_pairs(name: str, q_networks: Any, theirs: Any) -> list[Pair]:
    """Twin Q networks against the authors' ``Critic`` (``Q1_net``, ``Q2_net``)."""
    return [
        *linear_pairs(f"{name}.q1", linears(q_networks[0]), linears(theirs.Q1_net)),
        *linear_pairs(f"{name}.q2", linears(q_networks[1]), linears(theirs.Q2_net)),
    ]


def copy_to_reference(pairs: list[Pair]) -> None:
    with th.no_grad():
        for pair in pairs:
            pair.theirs.copy_(pair.our_value().to(pair.theirs.dtype))


def sync_optimisers(pairs: list[Pair], ours: list[th.optim.Optimizer], theirs: list[th.optim.Optimizer]) -> set[str]:
    """
    Each reference parameter's Adam state (moments and step) becomes ours (concatenated as the values); returns the
    names of the optimised pairs without any state yet (their next step is their first).
    """
    first: set[str] = set()
    our_state = {id(p): st for opt in ours for p, st in opt.state.items()}
    owner = {id(p): opt for opt in theirs for group in opt.param_groups for p in group["params"]}
    for pair in pairs:
        opt = owner.get(id(pair.theirs))
        if opt is None:  # a target network: no optimiser
            continue
        states = [our_state.get(id(p)) for p in pair.ours]
        if any(state is None for state in states):
            if not all(state is None for state in states):
                raise SystemExit(f"{pair.name}: Adam state for some of our parameters only")
            opt.state.pop(pair.theirs, None)
            first.add(pair.name)
            continue
        steps = {float(state["step"]) for state in states}  # type: ignore[index]
        if len(steps) != 1:
            raise SystemExit(f"{pair.name}: our parameters have different Adam step counts {steps}")
        new: dict[str, th.Tensor] = {"step": th.tensor(steps.pop(), dtype=th.float32)}
        for key in ("exp_avg", "exp_avg_sq"):
            values = [state[key].detach() for state in states]  # type: ignore[index]
            new[key] = pair.join(values).to(pair.theirs.dtype).clone()
        opt.state[pair.theirs] = new
    return first


def snapshot(pairs: list[Pair]) -> dict[str, th.Tensor]:
    return {pair.name: pair.our_value().double().clone() for pair in pairs}


def compare_pairs(
    pairs: list[Pair],
    before: dict[str, th.Tensor],
    first_step: set[str] = frozenset(),  # type: ignore[assignment]
) -> dict[str, Any]:
    """
    Per parameter: max |ours - ref|, the worst elementwise |d| / (atol + rtol |ref|) (``first_step_atol`` for the
    names in ``first_step``, see the module docstring) and ||ours - ref|| / ||ref - before|| (0 where neither moved);
    the worst parameter of each and whether all are within the tolerance.
    """
    rows: dict[str, dict[str, float]] = {}
    tol = TIGHT
    for pair in pairs:
        a, b = pair.our_value().double(), pair.theirs.detach().double()
        diff = (a - b).abs()
        moved = (b - before[pair.name]).norm()
        if pair.name in first_step:
            atol = tol["first_step_atol"]
            # the group bound over the elements Adam moved by >= 0.5 lr (|g| >~ eps); those it moved less, at the
            # rounding floor, are bounded elementwise (first_step_atol) only: see the module docstring
            stepped = (b - before[pair.name]).abs() >= 2 * atol
            moved = (b - before[pair.name])[stepped].norm()
            dnorm = diff[stepped].norm()
        else:
            atol = tol["atol"]
            dnorm = diff.norm()
        rows[pair.name] = dict(
            max_abs=float(diff.max()),
            tol_ratio=float((diff / (atol + tol["rtol"] * b.abs())).max()),
            update_rel=0.0 if float(dnorm) == 0.0 else float(dnorm / moved.clamp_min(1e-30)),
            moved=float(moved),
        )
    worst_tol = max(rows, key=lambda k: rows[k]["tol_ratio"])
    worst_upd = max(rows, key=lambda k: rows[k]["update_rel"] if rows[k]["moved"] > 0 else 0.0)
    ok = all(
        r["tol_ratio"] <= 1.0 and (r["moved"] == 0.0 or r["update_rel"] <= tol["update_rtol"]) for r in rows.values()
    )
    return dict(
        ok=ok,
        worst_tol_ratio=rows[worst_tol]["tol_ratio"],
        worst_tol_parameter=worst_tol,
        worst_update_rel=rows[worst_upd]["update_rel"],
        worst_update_parameter=worst_upd,
        parameters=rows,
    )


def loss_rows(ours: dict[str, float], theirs: dict[str, float], names: dict[str, str]) -> dict[str, dict[str, float]]:
    """``names``: our log key -> their metrics key; the losses both report this update."""
    rows = {}
    for our_key, their_key in names.items():
        if our_key in ours and their_key in theirs:
            a, b = float(ours[our_key]), float(theirs[their_key])
            rows[our_key] = dict(ours=a, ref=b, abs=abs(a - b), rel=abs(a - b) / max(abs(b), 1e-30))
    return rows


def losses_ok(rows: dict[str, dict[str, float]], tol: dict[str, float] = TIGHT) -> bool:
    return all(r["abs"] <= tol["loss_atol"] + tol["loss_rtol"] * abs(r["ref"]) for r in rows.values())


# ------------------------------------------------------------------------------------------------ batches
def state_batches(
    seed: int, updates: int, batch_size: int, obs_dim: int, action_dim: int
) -> Iterator[dict[str, th.Tensor]]:
    rng = np.random.default_rng(seed)
    for _ in range(updates):
        yield dict(
            obs=th.as_tensor(rng.normal(size=(batch_size, obs_dim)).astype(np.float32)),
            action=th.as_tensor(rng.uniform(-1, 1, (batch_size, action_dim)).astype(np.float32)),
            reward=th.as_tensor(rng.normal(size=(batch_size, 1)).astype(np.float32)),
            discount=th.full((batch_size, 1), GAMMA**N_STEPS, dtype=th.float32),
            next_obs=th.as_tensor(rng.normal(size=(batch_size, obs_dim)).astype(np.float32)),
        )


def pixel_batches(
    seed: int, updates: int, batch_size: int, action_dim: int, shape: tuple[int, int, int] = (9, 84, 84)
) -> Iterator[dict[str, th.Tensor]]:
    rng = np.random.default_rng(seed)
    for _ in range(updates):
        yield dict(
            obs=th.as_tensor(rng.integers(0, 256, (batch_size, *shape), dtype=np.uint8)),
            action=th.as_tensor(rng.uniform(-1, 1, (batch_size, action_dim)).astype(np.float32)),
            reward=th.as_tensor(rng.normal(size=(batch_size, 1)).astype(np.float32)),
            discount=th.full((batch_size, 1), GAMMA**N_STEPS, dtype=th.float32),
            next_obs=th.as_tensor(rng.integers(0, 256, (batch_size, *shape), dtype=np.uint8)),
        )


def loss_dicts_close(a: dict[str, float], b: dict[str, float], atol: float, rtol: float) -> bool:
    """The same losses on both sides, each within ``atol + rtol |b|`` (the standalone TD3 and baseline checks)."""
    return set(a) == set(b) and all(abs(a[n] - b[n]) <= atol + rtol * abs(b[n]) for n in b)


def config_batches(config: dict[str, Any], n: int, seed: int) -> Iterator[dict[str, th.Tensor]]:
    """``n`` batches of a standalone check's ``config`` (``batch_size``, ``obs_shape``, ``pixels``, ``action_dim``)."""
    rng = np.random.default_rng(seed)
    b, shape = config["batch_size"], (config["batch_size"], *config["obs_shape"])
    for _ in range(n):
        if config["pixels"]:
            obs, next_obs = (th.as_tensor(rng.integers(0, 256, shape, dtype=np.uint8)) for _ in range(2))
        else:
            obs, next_obs = (th.as_tensor(rng.normal(size=shape).astype(np.float32)) for _ in range(2))
        yield dict(
            obs=obs,
            action=th.as_tensor(rng.uniform(-1, 1, (b, config["action_dim"])).astype(np.float32)),
            reward=th.as_tensor(rng.normal(size=(b, 1)).astype(np.float32)),
            discount=th.full((b, 1), GAMMA**N_STEPS, dtype=th.float32),
            next_obs=next_obs,
        )


def with_terminal_rows(
    batches: Iterator[dict[str, th.Tensor]], seed: int, fraction: float = TERMINAL_FRACTION
) -> Iterator[dict[str, th.Tensor]]:
    """
    The batches with a ``done`` field, 1.0 at a random ``fraction`` of the rows (at least one, not all): the
    n-step window ends in a termination (at its last step; o_{t+n} is the terminal observation). The rows come from
    their own generator, so the batches' other fields are those of the batches without terminal rows.
    """
    rng = np.random.default_rng(seed)
    for batch in batches:
        n = batch["reward"].shape[0]
        rows = rng.permutation(n)[: min(max(1, round(fraction * n)), n - 1)]
        done = th.zeros_like(batch["reward"])
        done[th.as_tensor(rows)] = 1.0
        yield dict(batch, done=done)


def reference_discount(batch: dict[str, th.Tensor]) -> th.Tensor:
    """
    The reference's discount of a batch: gamma^n, 0 at the terminal rows (``done``): their update's
    ``r + discount V`` with the discount a termination has in dm_env (their wrapper stores 1 instead, ``utils/dmc.py``
    :202: the module docstring), which is ours (``r + gamma^n (1 - done) V``).
    """
    if "done" not in batch:
        return batch["discount"]
    return batch["discount"] * (1.0 - batch["done"])


def samples(batch: dict[str, th.Tensor]) -> Any:
    """
    Our replay sample of a batch: the n-step fields (the authors' agents read no 1-step field); ``dones`` from the
    batch's ``done`` (:func:`with_terminal_rows`: a termination at the window's last step, so none within its first
    step, ``one_step_dones`` 0), else no termination.
    """
    from sb3_hpg.common.type_aliases import HomomorphicReplayBufferSamples

    zeros = th.zeros_like(batch["reward"])
    return HomomorphicReplayBufferSamples(
        observations=batch["obs"],
        actions=batch["action"],
        next_observations=batch["next_obs"],
        dones=batch.get("done", zeros),
        rewards=batch["reward"],
        discounts=batch["discount"],
        one_step_next_observations=batch["next_obs"],
        one_step_rewards=batch["reward"],
        one_step_dones=zeros,
    )


def reference_batch(batch: dict[str, th.Tensor], stored: bool = False) -> Iterator[tuple[th.Tensor, ...]]:
    """
    The reference's replay iterator of one batch: (obs, action, reward, discount, next_obs, next_discount); the
    discount :func:`reference_discount` (``stored``: gamma^n at every row, as their wrapper stores a termination).
    """
    discount = batch["discount"] if stored else reference_discount(batch)
    return iter([(batch["obs"], batch["action"], batch["reward"], discount, batch["next_obs"], discount)])


def in_our_convolution_layout(model: Any, convnet: nn.Module) -> list[th.utils.hooks.RemovableHandle]:
    """
    Run the reference's convolution stack (its encoder's ``convnet``) in the memory layout that ours gives its
    encoder (``_in_convolution_layout``: channels-last on the CPU), by forward hooks (the input converted, the output
    made NCHW-contiguous again for the reference's ``view``): its code is unchanged. The layout changes no value, but
    oneDNN sums a convolution in another order per layout, and at a parameter's first Adam steps (lr g / (|g| + eps))
    rounding-level differences of gradients that are ~0 move a weight by up to 2 lr: beyond :data:`TIGHT` although
    both updates are the same arithmetic. So the checks run both sides in one layout; the speed is timed with the
    reference as published (NCHW). Remove the returned handles to undo.
    """
    return [
        convnet.register_forward_pre_hook(lambda module, args: (model._in_convolution_layout(args[0]), *args[1:])),
        convnet.register_forward_hook(lambda module, args, output: output.contiguous()),
    ]


# ------------------------------------------------------------------------------------------------ the run
@dataclasses.dataclass
class Case:
    """
    One comparison: our model and the reference, their parameter pairs and optimisers, and one update of each.

    :param sync: called before each update, puts the reference in our state (weights, Adam states, temperature)
    :param ours_update: ``(batch, k) -> our logged losses``
    :param reference_update: ``(batch, k) -> the reference's metrics``
    :param loss_names: our log key -> their metrics key
    """

    name: str
    pairs: list[Pair]
    sync: Callable[[], set[str]]
    ours_update: Callable[[dict[str, th.Tensor], int], dict[str, float]]
    reference_update: Callable[[dict[str, th.Tensor], int], dict[str, float]]
    loss_names: dict[str, str]
    batches: Callable[[], Iterator[dict[str, th.Tensor]]]
    settings: dict[str, Any]
    #: checks of the setup, each a dict with ``ok`` (e.g. ``augmentation``: :func:`check_rounded_shift`); the case
    #: fails if one fails
    checks: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    #: the reference's optimisers (:func:`free_running` runs a copy with fused Adam)
    reference_optimizers: list[th.optim.Optimizer] = dataclasses.field(default_factory=list)
    #: parameter-name prefixes (and our loss names) compared and reported but not gated, each with the reason (the
    #: terminal cases: what ours and theirs treat differently by design, the module docstring)
    reported_only: dict[str, str] = dataclasses.field(default_factory=dict)
    #: what the case shows beside its checks (printed and recorded, not gated)
    notes: dict[str, Any] = dataclasses.field(default_factory=dict)

    def is_reported_only(self, name: str) -> bool:
        return any(name == prefix or name.startswith(prefix + ".") for prefix in self.reported_only)


def run_case(case: Case, noise_seed: int) -> dict[str, Any]:
    """
    For each batch k: sync the reference to our state, seed, update ours, seed, update the reference (its draws
    through :func:`reference_draws`), compare every parameter and the losses (tight; the case's ``reported_only``
    parameters and losses are compared and reported, not gated). Timing of each update too. The case fails if one of
    its setup ``checks`` fails.
    """
    for name, check in case.checks.items():
        print(f"  {case.name} {name}: {'OK' if check['ok'] else 'FAIL'} {check.get('summary', check)}", flush=True)
    for name, note in case.notes.items():
        print(f"  {case.name} {name}: {note.get('summary', note) if isinstance(note, dict) else note}", flush=True)
    gated = [pair for pair in case.pairs if not case.is_reported_only(pair.name)]
    reported = [pair for pair in case.pairs if case.is_reported_only(pair.name)]
    gated_losses = {k: v for k, v in case.loss_names.items() if k not in case.reported_only}
    reported_losses = {k: v for k, v in case.loss_names.items() if k in case.reported_only}
    steps = []
    seconds = dict(ours=[], reference=[])
    for k, batch in enumerate(case.batches(), start=1):
        first_step = case.sync()
        before = snapshot(case.pairs)
        th.manual_seed(noise_seed + k)
        t0 = time.perf_counter()
        ours = case.ours_update(batch, k)
        seconds["ours"].append(time.perf_counter() - t0)
        th.manual_seed(noise_seed + k)
        with reference_draws():
            t0 = time.perf_counter()
            theirs = case.reference_update(batch, k)
            seconds["reference"].append(time.perf_counter() - t0)
        params = compare_pairs(gated, before, first_step)
        losses = loss_rows(ours, theirs, gated_losses)
        ok = params["ok"] and losses_ok(losses)
        worst_loss = max((r["rel"] for r in losses.values()), default=0.0)
        line = (
            f"  {case.name} update {k:2d}: {'OK' if ok else 'FAIL'} (worst tol_ratio {params['worst_tol_ratio']:.2e}"
            f" at {params['worst_tol_parameter']}, worst update_rel {params['worst_update_rel']:.2e} at"
            f" {params['worst_update_parameter']}, losses {len(losses)} worst rel {worst_loss:.1e})"
        )
        params_summary = {key: value for key, value in params.items() if key != "parameters"}
        step = dict(update=k, ok=ok, parameters=params_summary, losses=losses)
        if reported:  # the parameters and losses that differ by design: how far, for the record
            by_design = compare_pairs(reported, before, first_step)
            step["reported_only"] = dict(
                parameters={key: value for key, value in by_design.items() if key != "parameters"},
                losses=loss_rows(ours, theirs, reported_losses),
            )
            line += (
                f"; reported only: worst update_rel {by_design['worst_update_rel']:.2e} at"
                f" {by_design['worst_update_parameter']}"
            )
        print(line, flush=True)
        steps.append(step)
    return dict(
        name=case.name,
        settings=case.settings,
        checks=case.checks,
        notes=case.notes,
        reported_only=case.reported_only,
        ok=all(step["ok"] for step in steps) and all(check["ok"] for check in case.checks.values()),
        n_losses_compared=min(len(step["losses"]) for step in steps),
        worst_tol_ratio=max(step["parameters"]["worst_tol_ratio"] for step in steps),
        worst_update_rel=max(step["parameters"]["worst_update_rel"] for step in steps),
        worst_loss_rel=max((r["rel"] for step in steps for r in step["losses"].values()), default=0.0),
        steps=steps,
        seconds_per_update_in_check=dict(
            ours=float(np.median(seconds["ours"])), reference=float(np.median(seconds["reference"]))
        ),
    )


# ------------------------------------------------------------------------------------------------ free running
def use_fused_adam(optimizers: list[th.optim.Optimizer]) -> None:
    """The optimisers (PyTorch's Adam, empty state) run the fused kernel from their next step: the same update, another
    rounding (ours runs fused Adam; PyTorch's default on the CPU is the for-loop, which foreach equals bit for bit)."""
    for optimizer in optimizers:
        if not isinstance(optimizer, th.optim.Adam):
            raise SystemExit(f"{type(optimizer).__name__}: the fused baseline needs Adam")
        if optimizer.state:
            raise SystemExit("use_fused_adam: the optimiser has stepped already (its step counts are not fused ones)")
        for group in optimizer.param_groups:
            group["fused"], group["foreach"] = True, False


def move_by_one_ulp(tensors: list[th.Tensor], seed: int) -> None:
    """Every element one ulp up or down (at random, seeded): one rounding error per weight."""
    generator = th.Generator().manual_seed(seed)
    with th.no_grad():
        for tensor in tensors:
            up = th.rand(tensor.shape, generator=generator) < 0.5
            tensor.copy_(th.nextafter(tensor, th.where(up, th.inf, -th.inf).to(tensor.dtype)))


def scale_learning_rates(optimizers: list[th.optim.Optimizer], factor: float) -> None:
    for optimizer in optimizers:
        for group in optimizer.param_groups:
            group["lr"] = group["lr"] * factor


def difference_statistics(names: list[str], ours: list[th.Tensor], theirs: list[th.Tensor]) -> dict[str, Any]:
    """
    |a - b| over the paired tensors: over every element, the max (and its parameter) and the median; per parameter
    (``names``), the median (``medians``) and the median |b| (``scales``, for :func:`free_running_verdict`'s floor).
    """
    diffs = [(a.detach().double() - b.detach().double()).abs().flatten() for a, b in zip(ours, theirs, strict=True)]
    worst = max(range(len(diffs)), key=lambda i: float(diffs[i].max()) if diffs[i].numel() else 0.0)
    flat = th.cat(diffs)
    return dict(
        max_abs=float(flat.max()),
        max_parameter=names[worst],
        median_abs=float(flat.median()),
        elements=flat.numel(),
        medians={name: float(d.median()) for name, d in zip(names, diffs, strict=True)},
        scales={name: float(b.detach().double().abs().median()) for name, b in zip(names, theirs, strict=True)},
    )


def free_running_verdict(
    ours: dict[str, Any], baselines: dict[str, dict[str, Any]], mismatch: dict[str, Any], factor: float = FREE["factor"]
) -> dict[str, Any]:
    """
    Per parameter, ``ours``'s median |dw| (ours against the reference after the free updates) within ``factor``
    times the largest median of the rounding-only ``baselines`` (the reference against its copies), floored at one
    fp32 rounding of the parameter's median |w| (``within``); ``detects_mismatch``: the same criterion fails the
    ``mismatch`` copy (a real difference), so that it would fail such a difference of ours. ``ok`` needs both. The
    max |dw| over every weight is reported beside it (``max_ratio``: ours' against the largest copy's), not gated: it
    is decided by rare rounding-floor events (the module docstring).
    """
    eps = float(th.finfo(th.float32).eps)
    bound = {
        name: max(max(b["medians"][name] for b in baselines.values()), eps * ours["scales"][name], 1e-30)
        for name in ours["medians"]
    }
    ratios = {name: ours["medians"][name] / bound[name] for name in bound}
    mismatch_ratios = {name: mismatch["medians"][name] / bound[name] for name in bound}
    worst, worst_mismatch = max(ratios, key=ratios.get), max(mismatch_ratios, key=mismatch_ratios.get)
    largest_max = max(b["max_abs"] for b in baselines.values())
    within = ratios[worst] <= factor
    detects = mismatch_ratios[worst_mismatch] > factor
    return dict(
        ok=within and detects,
        within=within,
        detects_mismatch=detects,
        factor=factor,
        worst_median_ratio=ratios[worst],
        worst_median_parameter=worst,
        mismatch_worst_median_ratio=mismatch_ratios[worst_mismatch],
        mismatch_worst_median_parameter=worst_mismatch,
        baseline_max_abs=largest_max,
        max_ratio=ours["max_abs"] / largest_max if largest_max > 0 else float("inf"),
        median_ratios=ratios,
    )


#: the copies of the reference in a free-running comparison: three rounding-only, one with a real difference
FREE_COPIES = ("fused_adam", "ulp_1", "ulp_2", "mismatch_lr")


def perturb_copies(copies: dict[str, tuple[list[th.Tensor], list[th.optim.Optimizer]]]) -> None:
    """
    The copies of the reference (label -> its parameters and optimisers, each in the reference's state), perturbed:
    ``fused_adam`` runs fused Adam, ``ulp_1`` / ``ulp_2`` have every parameter one ulp off (seeds 1, 2),
    ``mismatch_lr`` has its learning rates ``FREE["mismatch_lr"]`` times theirs.
    """
    use_fused_adam(copies["fused_adam"][1])
    for seed, label in enumerate(("ulp_1", "ulp_2"), start=1):
        move_by_one_ulp(list({id(p): p for p in copies[label][0]}.values()), seed)
    scale_learning_rates(copies["mismatch_lr"][1], FREE["mismatch_lr"])


def report_free_running(
    name: str,
    updates: int,
    ours: dict[str, Any],
    drift: dict[str, dict[str, Any]],
    trajectory: list[dict[str, Any]],
    factor: float = FREE["factor"],
) -> dict[str, Any]:
    """The verdict (:func:`free_running_verdict`) of ours and the copies' drift (``drift``, label -> statistics)."""
    drift = dict(drift)
    mismatch = drift.pop("mismatch_lr")
    verdict = free_running_verdict(ours, drift, mismatch, factor)
    print(
        f"  {name} free running, {updates} updates: {'OK' if verdict['ok'] else 'FAIL'}: ours max |dw|"
        f" {ours['max_abs']:.2e} (at {ours['max_parameter']}), median {ours['median_abs']:.2e}; the reference against"
        " its rounding-only copies: "
        + ", ".join(f"{label} max {d['max_abs']:.2e} median {d['median_abs']:.2e}" for label, d in drift.items())
        + f"; ours' max / the largest copy's {verdict['max_ratio']:.2g} (reported); per-parameter median / the"
        f" largest copy's: worst {verdict['worst_median_ratio']:.2g} at {verdict['worst_median_parameter']}"
        f" (bound {factor:g}); lr x{FREE['mismatch_lr']:g} copy: max {mismatch['max_abs']:.2e} median"
        f" {mismatch['median_abs']:.2e}, worst median ratio {verdict['mismatch_worst_median_ratio']:.3g}"
        f" ({'flagged' if verdict['detects_mismatch'] else 'NOT flagged'})",
        flush=True,
    )
    return dict(
        name=name,
        updates=updates,
        ok=verdict["ok"],
        ours=ours,
        rounding_baselines=drift,
        mismatch=dict(label=f"learning rates x{FREE['mismatch_lr']:g}", **mismatch),
        verdict=verdict,
        trajectory=trajectory,
    )


def free_running(
    name: str, make_case: Callable[[], Case], updates: int, noise_seed: int, factor: float = FREE["factor"]
) -> dict[str, Any]:
    """
    ``updates`` updates of ours and of the reference from one initial state with no re-sync (the batches and draws of
    the stepwise check: ``torch.manual_seed(noise_seed + k)`` before each update of each side), against the
    reference's drift from copies of itself under rounding-only perturbations (:func:`perturb_copies`: fused Adam,
    every parameter one ulp off, two seeds) and a copy with a real difference (1% larger learning rates) that the
    criterion must flag (:func:`free_running_verdict`). ``make_case()`` builds one case (ours and a reference in our
    initial state) with at least ``updates`` batches; each copy is one more case built alike, whose reference equals
    the first's exactly before its perturbation (checked).
    """
    case = make_case()
    copies = {label: make_case() for label in FREE_COPIES}
    for label, copy in copies.items():
        if [p.name for p in copy.pairs] != [p.name for p in case.pairs] or not all(
            th.equal(a.theirs, b.theirs) for a, b in zip(copy.pairs, case.pairs, strict=True)
        ):
            raise SystemExit(f"{name}: the {label} copy of the reference does not start from the reference's state")
    perturb_copies({label: ([p.theirs for p in c.pairs], c.reference_optimizers) for label, c in copies.items()})
    names = [pair.name for pair in case.pairs]

    def theirs_of(c: Case) -> list[th.Tensor]:
        return [pair.theirs for pair in c.pairs]

    trajectory = []
    for k, batch in enumerate(case.batches(), start=1):
        if k > updates:
            break
        th.manual_seed(noise_seed + k)
        case.ours_update(batch, k)
        for c in (case, *copies.values()):
            th.manual_seed(noise_seed + k)
            with reference_draws():
                c.reference_update(batch, k)
        ours = difference_statistics(names, [pair.our_value() for pair in case.pairs], theirs_of(case))
        fused = difference_statistics(names, theirs_of(copies["fused_adam"]), theirs_of(case))
        trajectory.append(
            dict(
                update=k,
                ours_max_abs=ours["max_abs"],
                ours_median_abs=ours["median_abs"],
                fused_max_abs=fused["max_abs"],
            )
        )
    if len(trajectory) != updates:
        raise SystemExit(f"{name}: {len(trajectory)} batches for {updates} free updates")
    ours = difference_statistics(names, [pair.our_value() for pair in case.pairs], theirs_of(case))
    drift = {label: difference_statistics(names, theirs_of(c), theirs_of(case)) for label, c in copies.items()}
    return report_free_running(name, updates, ours, drift, trajectory, factor)


# ------------------------------------------------------------------------------------------------ initialisation
def orthogonality(weight: th.Tensor) -> float:
    """max |W W^T - I| over the smaller side of W (rows orthonormal where out <= in, else columns)."""
    w = weight.detach().double().reshape(weight.shape[0], -1)
    gram = w @ w.T if w.shape[0] <= w.shape[1] else w.T @ w
    return float((gram - th.eye(gram.shape[0], dtype=gram.dtype)).abs().max())


def head_cross_block(weight: th.Tensor, split: int) -> float:
    """max |<w_i, w_j>| between the rows of a last layer above ``split`` (mean) and below it (log SD)."""
    w = weight.detach().double()
    return float((w[:split] @ w[split:].T).abs().max())


def initialisation_check(
    ours: dict[str, list[nn.Linear | list[nn.Linear]]],
    theirs: dict[str, list[nn.Linear]],
    heads: dict[str, int],
    separate_heads: dict[str, float] | None = None,
    tol: float = 1e-5,
) -> dict[str, Any]:
    """
    The structure of the initial weights of both sides (each drawn from its own construction after the same seed;
    the update checks copy ours into theirs, so this is the one place their initialisation is compared): per network
    (``ours[name]``: our Linear layers in order, a list of layers where ours splits one of theirs, e.g. an actor's
    mean and log-SD heads), the layer shapes must match, every weight be orthogonal (:func:`orthogonality` <= ``tol``,
    fp32 QR) and every bias zero, on both sides; for the networks in ``heads`` (name -> |A|) the last layer's mean rows
    orthogonal to its log-SD rows (:func:`head_cross_block` <= ``tol``: their ``Linear(H, 2|A|)`` is orthogonal as one
    matrix). ``separate_heads``: the cross block of ours with ``joint_orthogonal_head=False`` (for the record).
    """
    rows: dict[str, dict[str, Any]] = {}
    ok = True
    for name, layers in ours.items():
        mine = [
            th.cat([part.weight for part in layer]) if isinstance(layer, list) else layer.weight for layer in layers
        ]
        my_bias = [th.cat([part.bias for part in layer]) if isinstance(layer, list) else layer.bias for layer in layers]
        their = [layer.weight for layer in theirs[name]]
        shapes_ok = [tuple(a.shape) for a in mine] == [tuple(b.shape) for b in their]
        row: dict[str, Any] = dict(
            shapes_equal=shapes_ok,
            ours_orthogonality=max(orthogonality(w) for w in mine),
            theirs_orthogonality=max(orthogonality(w) for w in their),
            ours_max_abs_bias=max(float(b.detach().abs().max()) for b in my_bias),
            theirs_max_abs_bias=max(float(layer.bias.detach().abs().max()) for layer in theirs[name]),
        )
        row_ok = (
            shapes_ok
            and row["ours_orthogonality"] <= tol
            and row["theirs_orthogonality"] <= tol
            and row["ours_max_abs_bias"] == 0.0
            and row["theirs_max_abs_bias"] == 0.0
        )
        if name in heads:
            row["ours_head_cross"] = head_cross_block(mine[-1], heads[name])
            row["theirs_head_cross"] = head_cross_block(their[-1], heads[name])
            row_ok = row_ok and row["ours_head_cross"] <= tol and row["theirs_head_cross"] <= tol
            if separate_heads and name in separate_heads:
                row["ours_separate_heads_cross"] = separate_heads[name]
        row["ok"] = row_ok
        rows[name] = row
        ok = ok and row_ok
    worst = {side: max(row[f"{side}_orthogonality"] for row in rows.values()) for side in ("ours", "theirs")}
    cross = {
        side: max((row[f"{side}_head_cross"] for row in rows.values() if f"{side}_head_cross" in row), default=0.0)
        for side in ("ours", "theirs")
    }
    separate = max((row.get("ours_separate_heads_cross", 0.0) for row in rows.values()), default=0.0)
    shapes = "equal" if all(r["shapes_equal"] for r in rows.values()) else "DIFFER"
    zero = all(r["ours_max_abs_bias"] == 0 and r["theirs_max_abs_bias"] == 0 for r in rows.values())
    summary = (
        f"{len(rows)} networks ({', '.join(rows)}): shapes {shapes}, worst |W W^T - I| ours {worst['ours']:.1e}"
        f" theirs {worst['theirs']:.1e}, biases {'zero on both sides' if zero else 'NOT all zero'}; actor heads'"
        f" mean-to-log-SD inner products ours {cross['ours']:.1e} theirs {cross['theirs']:.1e}"
        + (f" (ours with separate heads: {separate:.3f})" if separate else "")
    )
    return dict(ok=ok, tol=tol, networks=rows, summary=summary)


def seconds_per_update(times: list[float], cycle: int = 2) -> float:
    """
    Seconds per update from consecutive update times: the median over blocks of ``cycle`` consecutive updates of their
    mean. The delayed actor (and target) steps every second update, so single update times alternate between two
    levels (HomomorphicSAC states: ~27 and ~100 ms ours, ~33 and ~550 ms theirs) and a median of them is either level,
    whichever parity the timed updates happen to favour; every block holds one update of each phase.
    """
    blocks = [sum(times[i : i + cycle]) / cycle for i in range(0, len(times) - cycle + 1, cycle)]
    if not blocks:
        raise ValueError(f"need at least {cycle} timed updates, got {len(times)}")
    return float(np.median(blocks))


def time_interleaved(
    ours: Callable[[], Any],
    reference: Callable[[], Any],
    repeats: int,
    warmup: int = 2,
    others: dict[str, Callable[[], Any]] | None = None,
    cycle: int = 2,
) -> dict[str, float]:
    """
    Seconds per update, ours, the reference (and ``others``) in turn (same threads, same process): ``repeats``
    (rounded up to a multiple of ``cycle``) timed updates each after ``warmup``, :func:`seconds_per_update`.
    """
    sides = {"ours": ours, "reference": reference, **(others or {})}
    for _ in range(warmup):
        for fn in sides.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in sides}
    for _ in range(-(-repeats // cycle) * cycle):
        for name, fn in sides.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    out = {name: seconds_per_update(values, cycle) for name, values in times.items()}
    out["ratio"] = out["ours"] / out["reference"]
    return out
