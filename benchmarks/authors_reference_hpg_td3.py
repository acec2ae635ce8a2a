"""
``HomomorphicTD3(defaults="authors")`` against the authors' deterministic DHPG (sahandrez/homomorphic_policy_gradient,
``agents/hpg.py``: ``HPGAgent`` with ``cfgs/agent/hpg.yaml``), update for update.

    OMP_NUM_THREADS=1 python benchmarks/check_authors_reference.py --hpg-path /work/ref/hpg --algo hpg_td3

The reference is imported from the checkout (never copied; ``hydra`` / ``omegaconf`` stubbed where not installed).
Both sides start from our weights (copied into theirs, target actor, target critics and tau_bar's two heads included),
take the same batches, and draw the same random numbers: ``torch.manual_seed`` before each update; the lax loss's
permutation, drawn by the reference from NumPy, is drawn from torch (``torch.randperm``) as ours does (the harness
replaces ``np.random.permutation`` in the reference module only); the draws then come in the same order on both sides
(the permutation, tau_bar's reward sample, the target-action noise, the abstract target noise; with augmentation the
shifts of o_t and o_{t+n} first, their ``RandomShiftsAug`` rounded to integers so that both sides take identical
images: ``authors_reference_common.RoundedShift``). Before each update the reference is put in our exact state
(weights, targets, every Adam moment and step count), so that every update is checked from the same state
(``stepwise``); the free-running pair of every configuration (no re-sync, the stepwise check's 10 batches) is
reported with a sanity bound only (``drift``: chaotic fp32 trajectories, ``check_drqv2_reference.py``). The state
configurations also run ``--free-updates`` (20) free updates against the reference's own rounding drift
(``free_running``: per compared group, ours' median |dw| within ``FREE["factor"]`` times the largest of its
rounding-only copies', fused Adam and one-ulp perturbations; max |dw| reported beside it; a copy with a 1% larger
learning rate must fail it: ``authors_reference_common``'s docstring). The authors' actor and targets step when
``step % 2 == 0``: update k is their training's step 2000 + k - 1 (``AUTHORS_FIRST_STEP``; even at k = 1, 3, ...),
as ours (``delayed_updates_at_first_step``) steps them at updates 1, 3, ...

Terminal rows (``terminal``, states, |A| 1 and 6): 25% of each batch's rows end in a termination; ours reads them as
such (no bootstrap), theirs is fed discount 0 there (their ``r + discount Q'`` with dm_env's discount at a
termination; their wrapper stores 1, so their training bootstraps: noted as ``their_stored_discount``). Gated: what
the terminal rows reach through the TD target (the critic, its target, the reward model, the critic loss); reported
only: what the homomorphism losses treat differently by design (:data:`TERMINAL_BY_DESIGN`).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from authors_reference_common import (
    AUTHORS_FIRST_STEP,
    FREE,
    FREE_COPIES,
    RoundedShift,
    check_rounded_shift,
    config_batches,
    difference_statistics,
    in_our_convolution_layout,
    loss_dicts_close,
    perturb_copies,
    reference_batch,
    report_free_running,
    samples,
    seconds_per_update,
    with_terminal_rows,
)
from torch import nn

#: one update from the same state: |dw| <= atol + rtol |w| for every weight, and ||dw|| <= update_rtol ||w - w_before||
#: per group; losses |dl| <= loss_atol + loss_rtol |l| (as ``check_drqv2_reference.py``)
#: (at most ``frac_beyond`` of a group's weights beyond the elementwise bound: at the first Adam step from an empty
#: state, lr g / (|g| + eps), the weights whose gradient is ~eps -- dead ReLUs of the encoder at initialisation --
#: move by a fraction of lr that fp32 rounding of g decides; seen: 2 to 3 times the bound, update_rel 3e-5)
TIGHT: dict[str, float] = dict(atol=1e-6, rtol=1e-5, update_rtol=1e-2, loss_atol=1e-6, loss_rtol=1e-5, frac_beyond=1e-3)
DRIFT: dict[str, float] = dict(update_rtol=0.2, loss_atol=1e-2, loss_rtol=5e-2)
SD, CLIP, LR, TAU = 0.2, 0.3, 1e-4, 0.01
LOSSES = ("critic_loss", "abstract_critic_loss", "actor_loss")
#: the terminal configurations: what ours and theirs (fed discount 0 at the terminal rows) treat differently by design,
#: reported and not gated. The lax bisimulation target's W2 weight is ours gamma^n and theirs the 0 discount at a
#: terminal row, our transition NLL leaves terminal rows out where theirs averages over every row: f, g and tau_bar
#: differ, and with them (the stepped f and g) the abstract critic and, through the actor loss's abstract term
#: (``hpg_update_type: double_add``), the actor, with their targets and losses.
TERMINAL_BY_DESIGN: dict[str, str] = {
    **dict.fromkeys(("f", "g", "tau_bar.trunk", "tau_bar.heads"), "the lax W2 weight and the masked NLL"),
    **dict.fromkeys(("abstract_critic", "abstract_critic_target"), "reads the stepped f and g"),
    **dict.fromkeys(("actor", "actor_target"), "the actor loss's abstract term reads g and Q_bar"),
    **dict.fromkeys(("abstract_critic_loss", "actor_loss"), "losses of the parameters above"),
}


# ------------------------------------------------------------------------------------------------ the reference
def import_authors(path: Path) -> types.ModuleType:
    """``agents.hpg`` of the checkout at ``path`` (sys.path and sys.modules restored afterwards)."""
    if not (path / "agents" / "hpg.py").is_file():
        raise SystemExit(f"{path}/agents/hpg.py not found: --hpg-path must be a checkout of the authors' code")
    stubs: dict[str, types.ModuleType] = {}
    for name in ("hydra", "omegaconf"):
        if importlib.util.find_spec(name) is None:
            stub = types.ModuleType(name)
            stub.OmegaConf = None  # type: ignore[attr-defined]
            stubs[name] = stub
    names = ("agents", "models", "utils")
    saved = {name: module for name, module in sys.modules.items() if name.split(".")[0] in (*names, *stubs)}
    for name in saved:
        del sys.modules[name]
    sys.modules.update(stubs)
    sys.path.insert(0, str(path))
    try:
        hpg = importlib.import_module("agents.hpg")
    finally:
        sys.path.remove(str(path))
        for name in [name for name in sys.modules if name.split(".")[0] in (*names, *stubs)]:
            del sys.modules[name]
        sys.modules.update(saved)
    # the lax loss's permutation from torch's RNG, as ours (the reference draws it from NumPy's global RNG)
    shim = types.SimpleNamespace(random=types.SimpleNamespace(permutation=lambda n: th.randperm(n).numpy()))
    hpg.np = shim  # type: ignore[attr-defined]
    return hpg


def make_reference(hpg: types.ModuleType, config: dict[str, Any]) -> Any:
    return hpg.HPGAgent(
        obs_shape=config["obs_shape"],
        action_shape=(config["action_dim"],),
        device="cpu",
        lr=LR,
        feature_dim=50,
        abstraction_type="base",
        hpg_update_type="double_add",
        transition_model_type="probabilistic",
        pixel_obs=config["pixels"],
        hidden_dim=256,
        linear_approx=False,
        matching_dims=False,
        critic_target_tau=TAU,
        num_expl_steps=0,
        update_every_steps=2,
        stddev_schedule=str(SD),
        stddev_clip=CLIP,
        clipped_noise=True,
        use_aug=config["augment"],
        homomorphic_coef=1.0,
    )


def reference_update(agent: Any, batch: dict[str, th.Tensor], k: int, stored: bool = False) -> dict[str, float]:
    """Their update at step 2000 + k - 1 (even at k = 1, 3, ...: actor and targets); the discount 0 at terminal rows
    (``stored``: as their wrapper stores a termination, gamma^n)."""
    metrics = agent.update(reference_batch(batch, stored), step=AUTHORS_FIRST_STEP + k - 1)
    out = dict(critic_loss=metrics["critic_loss"], abstract_critic_loss=metrics["abs_critic_loss"])
    if "actor_loss" in metrics:
        out["actor_loss"] = metrics["actor_loss"]
    return out


# ------------------------------------------------------------------------------------------------------ our side
class SpacesEnv(gym.Env):
    """Spaces only: the model is built on it, never trained on it."""

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int) -> None:
        image = len(obs_shape) == 3
        self.observation_space = (
            gym.spaces.Box(0, 255, obs_shape, np.uint8) if image else gym.spaces.Box(-10, 10, obs_shape, np.float32)
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample() * 0, {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self.observation_space.sample() * 0, 0.0, False, False, {}


def make_ours(config: dict[str, Any], mixed_precision: str | None = None) -> Any:
    from sb3_hpg import HomomorphicTD3

    kwargs: dict[str, Any] = {}
    if config["pixels"]:
        kwargs["replay_buffer_kwargs"] = dict(frame_stack=3)
    return HomomorphicTD3(
        "CnnPolicy" if config["pixels"] else "MlpPolicy",
        SpacesEnv(config["obs_shape"], config["action_dim"]),
        defaults="authors",
        augment_images=config["augment"],
        buffer_size=16,
        batch_size=config["batch_size"],
        exploration_noise_initial=SD,
        exploration_noise_final=SD,
        mixed_precision=mixed_precision,
        diagnostics_interval=0,
        seed=0,
        device="cpu",
        **kwargs,
    )


def our_update(model: Any, batch: dict[str, th.Tensor]) -> dict[str, float]:
    losses = model.train_on_samples(samples(batch))
    return {name: losses[name] for name in LOSSES if name in losses}


# ---------------------------------------------------------------------------------------------- the pairing
def _linear_params(modules: list[nn.Module]) -> list[th.Tensor]:
    return [p for module in modules for p in module.parameters()]


def pairs(model: Any, agent: Any) -> dict[str, tuple[list[th.Tensor], list[th.Tensor]]]:
    """Our parameters and the reference's, group by group, in the same order and shapes (tau_bar's last layer apart)."""
    policy, h = model.policy, model.policy.homomorphism
    groups = {
        "actor": (list(policy.actor.mu.parameters()), list(agent.actor.parameters())),
        "actor_target": (list(policy.actor_target.mu.parameters()), list(agent.actor_target.parameters())),
        "critic": (list(policy.critic.q_networks[0].parameters()), list(agent.critic.parameters())),
        "critic_target": (
            list(policy.critic_target.q_networks[0].parameters()),
            list(agent.critic_target.parameters()),
        ),
        "abstract_critic": (list(model.abstract_critic.parameters()), list(agent.abstract_critic.parameters())),
        "abstract_critic_target": (
            list(model.abstract_critic_target.parameters()),
            list(agent.abstract_critic_target.parameters()),
        ),
        "f": (list(h.state_encoder.parameters()), list(agent.state_encoder.parameters())),
        "g": (list(h.action_encoder.parameters()), list(agent.action_encoder.parameters())),
        "tau_bar.trunk": (list(h.transition_model.net.parameters())[:-2], list(agent.transition_model.fc.parameters())),
        "R_bar": (list(h.reward_model.parameters()), list(agent.reward_predictor.parameters())),
    }
    if any(True for _ in model.policy.actor.trunk.parameters()):
        raise SystemExit("the authors' layout has no actor trunk (separate_trunks must be False)")
    if agent.pixel_obs:
        groups["encoder"] = (
            list(policy.critic.features_extractor.parameters()),
            list(agent.pixel_encoder.parameters()),
        )
    return groups


def tau_heads(model: Any, agent: Any) -> tuple[list[th.Tensor], list[th.Tensor]]:
    """tau_bar's last layer: ours one Linear (mean rows, then SD rows), theirs ``fc_mu`` and ``fc_sigma``."""
    weight, bias = list(model.policy.homomorphism.transition_model.net.parameters())[-2:]
    model_ = agent.transition_model
    return [weight, bias], [model_.fc_mu.weight, model_.fc_mu.bias, model_.fc_sigma.weight, model_.fc_sigma.bias]


def split_heads(ours: list[th.Tensor]) -> list[th.Tensor]:
    """Our [W, b] of tau_bar's last layer as theirs [W_mu, b_mu, W_sigma, b_sigma]."""
    (w_mu, w_sigma), (b_mu, b_sigma) = ours[0].chunk(2, dim=0), ours[1].chunk(2, dim=0)
    return [w_mu, b_mu, w_sigma, b_sigma]


def flat_groups(model: Any, agent: Any) -> dict[str, tuple[th.Tensor, th.Tensor]]:
    """Every compared group flattened, ours and theirs."""
    out = {
        name: (th.cat([p.detach().flatten() for p in a]), th.cat([p.detach().flatten() for p in b]))
        for name, (a, b) in pairs(model, agent).items()
    }
    ours, theirs = tau_heads(model, agent)
    out["tau_bar.heads"] = (
        th.cat([p.detach().flatten() for p in split_heads(ours)]),
        th.cat([p.detach().flatten() for p in theirs]),
    )
    return out


def reference_optimizers(agent: Any) -> list[th.optim.Optimizer]:
    names = [
        "actor_optimizer",
        "critic_optimizer",
        "abstract_critic_optimizer",
        "action_encoder_optimizer",
        "state_encoder_optimizer",
        "reward_predictor_optimizer",
        "transition_model_optimizer",
        "pixel_encoder_optimizer",
    ]
    return [getattr(agent, name) for name in names if hasattr(agent, name)]


def our_optimizers(model: Any) -> list[th.optim.Optimizer]:
    return [
        model.actor.optimizer,
        model.critic.optimizer,
        model.homomorphism.optimizer,
        model.abstract_critic.optimizer,
    ]


def sync(model: Any, agent: Any) -> None:
    """Put the reference in our exact state: weights, targets, Adam moments and step counts."""
    state = {id(p): st for opt in our_optimizers(model) for p, st in opt.state.items()}
    owner = {id(p): opt for opt in reference_optimizers(agent) for group in opt.param_groups for p in group["params"]}

    def put(ours: th.Tensor, theirs: th.Tensor, moments: dict[str, th.Tensor] | None) -> None:
        with th.no_grad():
            theirs.copy_(ours)
        opt = owner.get(id(theirs))
        if opt is None:  # a target network: no optimiser
            return
        if moments is None:
            opt.state.pop(theirs, None)
        else:
            opt.state[theirs] = {k: v.detach().clone() for k, v in moments.items()}

    for a, b in pairs(model, agent).values():
        for po, pr in zip(a, b, strict=True):
            put(po, pr, state.get(id(po)))
    ours, theirs = tau_heads(model, agent)
    for index, po in enumerate(ours):  # W then b, each split into the mean and SD heads
        moments = state.get(id(po))
        halves = po.detach().chunk(2, dim=0)
        split = (
            [None, None]
            if moments is None
            else [
                {k: (v.chunk(2, dim=0)[i] if v.dim() > 0 else v).clone() for k, v in moments.items()} for i in range(2)
            ]
        )
        for head in range(2):
            put(halves[head], theirs[2 * head + index], split[head])


def compare(
    model: Any, agent: Any, before: dict[str, tuple[th.Tensor, th.Tensor]] | None
) -> dict[str, dict[str, float]]:
    out = {}
    for name, (a, b) in flat_groups(model, agent).items():
        a, b = a.double(), b.double()
        diff = (a - b).abs()
        ratio = diff / (TIGHT["atol"] + TIGHT["rtol"] * b.abs())
        row = dict(
            max_abs=float(diff.max()), tol_ratio=float(ratio.max()), frac_beyond=float((ratio > 1).double().mean())
        )
        if before is not None:
            moved = (b - before[name][1].double()).norm()
            row["update_rel"] = float(diff.norm() / moved.clamp_min(1e-30)) if moved > 0 else float(diff.norm() > 0)
        out[name] = row
    return out


def reference_parameters(model: Any, agent: Any) -> list[th.Tensor]:
    """Every compared parameter of the reference (targets included)."""
    return [p for _, theirs in pairs(model, agent).values() for p in theirs] + tau_heads(model, agent)[1]


def free_running_config(
    hpg: types.ModuleType, config: dict[str, Any], updates: int, noise_seed: int = 1000, batch_seed: int = 1
) -> dict[str, Any]:
    """
    ``updates`` updates of ours and of the reference from our initial state with no re-sync, against the reference's
    drift from its copies (``authors_reference_common.perturb_copies``: fused Adam, one ulp, two seeds; and the 1%
    learning-rate copy the criterion must flag), every compared weight (``flat_groups``).
    """
    model = make_ours(config)
    references = {label: make_reference(hpg, config) for label in ("reference", *FREE_COPIES)}
    for agent in references.values():
        sync(model, agent)
    reference = references.pop("reference")
    perturb_copies(
        {
            label: (reference_parameters(model, agent), reference_optimizers(agent))
            for label, agent in references.items()
        }
    )

    def statistics(a: Any, b: Any | None = None) -> dict[str, Any]:
        """ours against ``a`` (``b`` None) or ``a``'s parameters against ``b``'s, every flattened group."""
        groups = flat_groups(model, a)
        if b is None:
            return difference_statistics(list(groups), [g[0] for g in groups.values()], [g[1] for g in groups.values()])
        other = flat_groups(model, b)
        return difference_statistics(list(groups), [g[1] for g in groups.values()], [other[n][1] for n in groups])

    trajectory = []
    for k, batch in enumerate(config_batches(config, updates, seed=batch_seed), start=1):
        th.manual_seed(noise_seed + k)
        our_update(model, batch)
        for agent in (reference, *references.values()):
            th.manual_seed(noise_seed + k)
            reference_update(agent, batch, k)
        ours, fused = statistics(reference), statistics(references["fused_adam"], reference)
        trajectory.append(
            dict(
                update=k,
                ours_max_abs=ours["max_abs"],
                ours_median_abs=ours["median_abs"],
                fused_max_abs=fused["max_abs"],
            )
        )
    drift = {label: statistics(agent, reference) for label, agent in references.items()}
    name = f"hpg_td3_states_a{config['action_dim']}"
    return report_free_running(name, updates, statistics(reference), drift, trajectory)


def check_config(hpg: types.ModuleType, config: dict[str, Any], updates: int, terminal: bool = False) -> dict[str, Any]:
    """Stepwise (same state) and free-running comparisons of one configuration (``terminal``: 25% terminal rows)."""
    model = make_ours(config)
    free, synced = make_reference(hpg, config), make_reference(hpg, config)
    by_design = TERMINAL_BY_DESIGN if terminal else {}
    augmentation = None
    if config["augment"]:
        augmentation = check_rounded_shift(free.aug)
        print(f"  augmentation: {augmentation}", flush=True)
        for agent in (free, synced):
            agent.aug = RoundedShift(agent.aug)
    if config["pixels"]:  # the checks in one convolution layout (see in_our_convolution_layout)
        for agent in (free, synced):
            in_our_convolution_layout(model, agent.pixel_encoder.convnet)
    sync(model, free)
    stepwise, drift = [], []
    seconds = dict(ours=0.0, reference=0.0)
    batches = config_batches(config, updates, seed=1)
    note = None
    for k, batch in enumerate(with_terminal_rows(batches, seed=2) if terminal else batches, start=1):
        sync(model, synced)
        before = flat_groups(model, synced)
        if terminal and k == 1:  # their update on the discount their wrapper stores (1 at a termination: gamma^n)
            stored = make_reference(hpg, config)
            sync(model, stored)
            th.manual_seed(1000 + k)
            note = dict(critic_loss_theirs_as_stored=reference_update(stored, batch, k, stored=True)["critic_loss"])
        losses: dict[str, dict[str, float]] = {}
        updates_: list[tuple[str, Callable[[dict[str, th.Tensor], int], dict[str, float]]]] = [
            ("ours", lambda b, _: our_update(model, b)),
            ("synced", lambda b, k: reference_update(synced, b, k)),
            ("free", lambda b, k: reference_update(free, b, k)),
        ]
        for name, update in updates_:
            th.manual_seed(1000 + k)
            start = time.perf_counter()
            losses[name] = update(batch, k)
            if name != "free":
                seconds["ours" if name == "ours" else "reference"] += time.perf_counter() - start
        params = compare(model, synced, before)
        gated = {name: row for name, row in params.items() if name not in by_design}

        def kept(values: dict[str, float]) -> dict[str, float]:
            return {name: value for name, value in values.items() if name not in by_design}

        ok = loss_dicts_close(
            kept(losses["ours"]), kept(losses["synced"]), TIGHT["loss_atol"], TIGHT["loss_rtol"]
        ) and all(
            p["frac_beyond"] <= TIGHT["frac_beyond"] and p["update_rel"] <= TIGHT["update_rtol"] for p in gated.values()
        )
        stepwise.append(dict(update=k, losses_ours=losses["ours"], losses_ref=losses["synced"], params=params, ok=ok))
        drift.append(dict(update=k, losses_ours=losses["ours"], losses_ref=losses["free"]))
        worst = max(gated.items(), key=lambda item: item[1]["tol_ratio"])
        line = (
            f"  update {k:2d}: "
            + ", ".join(f"{n} {losses['ours'][n]:.7g}/{losses['synced'][n]:.7g}" for n in losses["synced"])
            + f"; same state {'OK' if ok else 'FAIL'} (worst {worst[0]} tol_ratio {worst[1]['tol_ratio']:.2e})"
        )
        if by_design:
            reported = max(
                ((name, row) for name, row in params.items() if name in by_design), key=lambda i: i[1]["update_rel"]
            )
            line += f"; reported only: worst update_rel {reported[1]['update_rel']:.2e} at {reported[0]}"
        print(line, flush=True)
    drift_ok = all(
        loss_dicts_close(r["losses_ours"], r["losses_ref"], DRIFT["loss_atol"], DRIFT["loss_rtol"]) for r in drift
    )
    if note is not None:
        note["critic_loss_ours"] = stepwise[0]["losses_ours"]["critic_loss"]
        note["critic_loss_theirs_discount_0"] = stepwise[0]["losses_ref"]["critic_loss"]
        print(
            f"  their stored discount: first update's critic loss ours {note['critic_loss_ours']:.7g}, theirs fed"
            f" discount 0 at the terminal rows {note['critic_loss_theirs_discount_0']:.7g}, theirs on the discount"
            f" their wrapper stores (gamma^n: bootstrapping) {note['critic_loss_theirs_as_stored']:.7g}",
            flush=True,
        )
    return dict(
        config={k: (list(v) if isinstance(v, tuple) else v) for k, v in config.items()},
        terminal_rows=terminal,
        reported_only=by_design,
        their_stored_discount=note,
        augmentation=augmentation,
        stepwise=stepwise,
        stepwise_ok=all(s["ok"] for s in stepwise) and (augmentation is None or augmentation["ok"]),
        drift=drift,
        drift_ok=drift_ok,
        seconds_per_update=dict(ours=seconds["ours"] / updates, reference=seconds["reference"] / updates),
    )


def configs(batch_size_pixels: int) -> list[dict[str, Any]]:
    out = []
    for action_dim in (1, 6):
        out.append(dict(pixels=False, augment=False, obs_shape=(7,), action_dim=action_dim, batch_size=256))
        out.append(
            dict(pixels=True, augment=False, obs_shape=(9, 84, 84), action_dim=action_dim, batch_size=batch_size_pixels)
        )
    out.append(dict(pixels=True, augment=True, obs_shape=(9, 84, 84), action_dim=6, batch_size=batch_size_pixels))
    return out


def time_updates(
    hpg: types.ModuleType, batch_size: int, repeats: int, action_dim: int = 6, pixels: bool = True
) -> dict[str, float]:
    """Seconds per update, pixels (batch_size x 9x84x84) or states (7-d, batch 256), interleaved: reference, ours fp32,
    ours bf16."""
    config = (
        dict(pixels=True, augment=False, obs_shape=(9, 84, 84), action_dim=action_dim, batch_size=batch_size)
        if pixels
        else dict(pixels=False, augment=False, obs_shape=(7,), action_dim=action_dim, batch_size=256)
    )
    from sb3_hpg.common.precision import CPU_BF16_FLAGS, cpu_flags

    sides: dict[str, tuple[Callable[[dict[str, th.Tensor], int], Any], Any]] = {}
    agent = make_reference(hpg, config)
    sides["reference"] = (lambda b, k: reference_update(agent, b, k), agent)
    ours = make_ours(config)
    sides["ours_fp32"] = (lambda b, k: our_update(ours, b), ours)
    if cpu_flags() & set(CPU_BF16_FLAGS):
        ours_bf16 = make_ours(config, mixed_precision="bf16")
        sides["ours_bf16"] = (lambda b, k: our_update(ours_bf16, b), ours_bf16)
    repeats = -(-repeats // 2) * 2  # whole cycles of the delayed actor (seconds_per_update)
    times: dict[str, list[float]] = {name: [] for name in sides}
    for k, batch in enumerate(config_batches(config, repeats + 1, seed=2), start=1):
        for name, (update, _) in sides.items():
            th.manual_seed(k)
            start = time.perf_counter()
            update(batch, k)
            if k > 1:  # the first update warms up
                times[name].append(time.perf_counter() - start)
    return {name: seconds_per_update(values) for name, values in times.items()}


def state_configs() -> list[dict[str, Any]]:
    return [c for c in configs(0) if not c["pixels"]]


def run(args: argparse.Namespace) -> dict[str, Any]:
    hpg = import_authors(Path(args.hpg_path))
    results: dict[str, Any] = dict(configs=[], free_running=[])
    for config in configs(args.pixel_batch_size):
        print(f"hpg_td3 {config}", flush=True)
        results["configs"].append(check_config(hpg, config, args.updates))
    for config in state_configs():
        print(f"hpg_td3 {config}, 25% terminal rows (theirs: discount 0 there)", flush=True)
        results["configs"].append(check_config(hpg, config, args.updates, terminal=True))
    free_updates = getattr(args, "free_updates", FREE["updates"])
    if free_updates > 0:
        for config in state_configs():
            print(f"hpg_td3 {config}: {free_updates} free-running updates, no re-sync", flush=True)
            results["free_running"].append(free_running_config(hpg, config, free_updates))
    results["ok"] = all(c["stepwise_ok"] and c["drift_ok"] for c in results["configs"]) and all(
        f["ok"] for f in results["free_running"]
    )
    if args.time_repeats > 0:
        results["seconds_per_update"] = time_updates(hpg, args.time_batch_size, args.time_repeats)
        print(f"hpg_td3 seconds per update: {results['seconds_per_update']}", flush=True)
        repeats = max(args.time_repeats, getattr(args, "state_time_repeats", 0))
        results["states_seconds_per_update"] = time_updates(hpg, 256, repeats, pixels=False)
        print(f"hpg_td3 seconds per update, states: {results['states_seconds_per_update']}", flush=True)
    return results


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of this check (``check_authors_reference.py`` adds them when ``hpg_td3`` is run)."""
    if not any(action.dest == "hpg_path" for action in parser._actions):
        parser.add_argument("--hpg-path", required=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hpg-path", required=True)
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--free-updates", type=int, default=int(FREE["updates"]))
    parser.add_argument("--pixel-batch-size", type=int, default=64)
    parser.add_argument("--time-batch-size", type=int, default=256)
    parser.add_argument("--time-repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    cli = parser.parse_args()
    th.set_num_threads(1)
    result = run(cli)
    if cli.out:
        import json

        Path(cli.out).write_text(json.dumps(result, indent=1))
    print("OK" if result["ok"] else "FAIL")
    sys.exit(0 if result["ok"] else 1)
