"""
``DBC(defaults="authors")`` against the authors' DBC (sahandrez/homomorphic_policy_gradient, ``agents/dbc.py``:
``DBCAgent`` with ``cfgs/agent/dbc_aug.yaml``), update for update; the shared machinery of the three representation
baselines' checks (``authors_reference_deepmdp.py``, ``authors_reference_sac_ae.py`` use it with their own agent).

    OMP_NUM_THREADS=1 python benchmarks/authors_reference_dbc.py --hpg-path /work/ref/hpg [--out FILE]
    (or: python benchmarks/check_authors_reference.py --hpg-path /work/ref/hpg --algo dbc)

The reference is imported from the checkout (never copied; ``hydra`` / ``omegaconf`` stubbed where not installed).
Both sides start from our weights (copied into theirs: encoder, actor (mean and log-SD rows of their one last layer),
critic, target critic, temperature, P_hat (its mean and SD heads), R_hat, decoder), take the same batches and draw
the same random numbers (``torch.manual_seed`` before each update). What the harness changes on their side, and why:

- the augmentation: their ``RandomShiftsAug`` (``grid_sample``) equals our ``random_shift`` on the same draws, the
  same axes, up to bilinear rounding (<= 3.7e-3 of a grey level seen), which also moves floor(o / 8) of the 5-bit
  reconstruction target across bins; so their ``aug`` is rounded to integers (``authors_reference_common.RoundedShift``,
  as the other augmented checks): their draws, in their order (o_t, then o_{t+n}), our images exactly (checked on the
  same draws and recorded as ``augmentation_check``, which the check requires);
- DBC's permutation, drawn by them from NumPy, is drawn from torch (``np.random.permutation`` replaced in their
  module only by ``torch.randperm``), as ours;
- the model-optimiser defect (SPEC section 6): their ``transition_reward_opt.zero_grad()`` after the backward
  (``dbc.py:201``, ``deepmdp.py:167``) becomes a ``step()``, as ours steps it (deliberately not reproduced);
- states: their agents run on pixels only, so for state observations their ``PixelEncoder`` is replaced by a copy of
  our ``StateEncoder`` (DeepMDP: no decoder on states, as our table; SAC-AE: pixels only on both sides).

Before each update the reference is put in our exact state (weights, target, every Adam moment and step count), so
that every update is checked from the same state (``stepwise``, tight tolerances as ``check_drqv2_reference.py``);
the free-running pair (no re-sync) is reported with a sanity bound only (chaotic fp32 trajectories). Their actor and
critic target step when ``step % 2 == 0`` (step = 2000 + k, or 2000 + k - 1 where ours steps them at the first update).
"""

from __future__ import annotations

import argparse
import copy
import importlib
import importlib.util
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
    RoundedShift,
    check_rounded_shift,
    config_batches,
    in_our_convolution_layout,
    loss_dicts_close,
    samples,
    seconds_per_update,
)
from torch import nn

#: one update from the same state: per group ||dw|| <= update_rtol ||w - w_before|| and at most frac_beyond of the
#: weights beyond |dw| <= atol + rtol |w|; losses |dl| <= loss_atol + loss_rtol |l|. The elementwise bound of
#: ``check_drqv2_reference.py`` (frac_beyond 0) is loosened here: a weight whose gradient is of the order of Adam's
#: eps (1e-8; encoder and decoder weights fed by few pixels, a few per 1e5 at batch 16-32) takes a step
#: lr g / (|g| + eps) that amplifies the rounding of g (different summation orders of the same sums), up to
#: tol_ratio ~20 on single weights, with update_rel < 1e-4; a real mismatch moves whole groups (update_rel >= 0.3)
TIGHT: dict[str, float] = dict(atol=1e-6, rtol=1e-5, update_rtol=1e-2, loss_atol=1e-6, loss_rtol=1e-5, frac_beyond=1e-3)
DRIFT: dict[str, float] = dict(update_rtol=0.2, loss_atol=1e-2, loss_rtol=5e-2)
LR = 1e-4
AGENTS = {"dbc": ("agents.dbc", "DBCAgent"), "deepmdp": ("agents.deepmdp", "DeepMDPAgent"),
          "sac_ae": ("agents.sacae", "SACAEAgent")}  # fmt: skip


# ------------------------------------------------------------------------------------------------ reference side
def import_authors(path: Path, algo: str) -> types.ModuleType:
    """The agent module of the checkout at ``path`` (sys.path and sys.modules restored afterwards)."""
    module_name, _ = AGENTS[algo]
    if not (path / (module_name.replace(".", "/") + ".py")).is_file():
        raise SystemExit(f"{path}/{module_name} not found: --hpg-path must be a checkout of the authors' code")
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
        module = importlib.import_module(module_name)
        drqv2 = importlib.import_module("agents.drqv2")
    finally:
        sys.path.remove(str(path))
        for name in [name for name in sys.modules if name.split(".")[0] in (*names, *stubs)]:
            del sys.modules[name]
        sys.modules.update(saved)
    module.np = types.SimpleNamespace(  # type: ignore[attr-defined]
        random=types.SimpleNamespace(permutation=lambda n: th.randperm(n).numpy()), prod=np.prod, log=np.log,
        pi=np.pi, uniform=np.random.uniform,
    )  # fmt: skip
    module._RandomShiftsAug = drqv2.RandomShiftsAug  # type: ignore[attr-defined]
    return module


def augmentation_check(module: types.ModuleType) -> dict[str, Any]:
    """Their RandomShiftsAug rounded against our random_shift on the same draws (``check_rounded_shift``)."""
    return check_rounded_shift(module._RandomShiftsAug(4))


def make_reference(
    module: types.ModuleType, algo: str, config: dict[str, Any], model: Any, rounded_shift: bool = True
) -> Any:
    """Their agent for ``config`` (``rounded_shift=False``: their augmentation as published, for the timing)."""
    originals = module.__dict__.setdefault("_originals", (module.PixelEncoder, getattr(module, "PixelDecoder", None)))
    module.PixelEncoder = originals[0]  # type: ignore[attr-defined]
    if originals[1] is not None:
        module.PixelDecoder = originals[1]  # type: ignore[attr-defined]
    if not config["pixels"]:  # their agents are pixel-only: our state encoder in place of their PixelEncoder
        encoder = model.policy.critic.features_extractor
        module.PixelEncoder = lambda obs_shape, feature_dim: copy.deepcopy(encoder)  # type: ignore[attr-defined]
        # DeepMDP builds its (pixel) decoder unconditionally: a stand-in, never stepped (no decoder on states)
        module.PixelDecoder = lambda obs_shape, feature_dim: nn.Linear(1, 1)  # type: ignore[attr-defined]
    common = dict(
        obs_shape=config["obs_shape"], action_shape=(config["action_dim"],), device="cpu", lr=LR, beta=0.9,
        feature_dim=50, hidden_dim=256, linear_approx=False, init_temperature=0.01, alpha_lr=0.1, alpha_beta=0.5,
        actor_log_std_min=-10, actor_log_std_max=2, actor_update_freq=2, critic_target_tau=0.01,
        critic_target_update_freq=2, encoder_tau=0.05, num_expl_steps=0, use_aug=config["augment"],
    )  # fmt: skip
    if algo == "dbc":
        agent = module.DBCAgent(transition_model_type="probabilistic", weight_lambda=1e-7, bisim_coef=0.5, **common)
    elif algo == "deepmdp":
        agent = module.DeepMDPAgent(
            transition_model_type="probabilistic", weight_lambda=1e-7, decoder_weight_lambda=1e-7,
            decoder_update_freq=1 if config["pixels"] else 10**9, **common,
        )  # fmt: skip
    else:
        agent = module.SACAEAgent(
            decoder_update_freq=1, decoder_latent_lambda=1e-6, decoder_weight_lambda=1e-7, **common
        )
    if config["augment"] and rounded_shift:  # identical images on both sides: their bilinear shift rounded
        agent.aug = RoundedShift(agent.aug)
    if hasattr(agent, "transition_reward_opt"):  # the defect fixed: the zero_grad() after the backward steps
        opt = agent.transition_reward_opt
        real_zero_grad = opt.zero_grad

        def zero_grad(set_to_none: bool | None = None) -> None:
            if set_to_none is None:
                opt.step()
            else:
                real_zero_grad(set_to_none=set_to_none)

        opt.zero_grad = zero_grad
    return agent


def reference_update(agent: Any, batch: dict[str, th.Tensor], step: int) -> dict[str, float]:
    item = (batch["obs"], batch["action"], batch["reward"], batch["discount"], batch["next_obs"], batch["reward"])
    metrics = agent.update(iter([item]), step=step)
    names = dict(critic_loss="critic_loss", actor_loss="actor_loss", alpha_loss="ent_coef_loss",
                 transition_loss="transition_loss", reward_loss="reward_loss", bisim_loss="bisimulation_loss",
                 ae_loss="ae_loss")  # fmt: skip
    return {ours: float(metrics[theirs]) for theirs, ours in names.items() if theirs in metrics}


# ------------------------------------------------------------------------------------------------------ our side
class SpacesEnv(gym.Env):
    """Spaces only: the model is built on it, never trained on it."""

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int) -> None:
        pixels = len(obs_shape) == 3
        self.observation_space = (
            gym.spaces.Box(0, 255, obs_shape, np.uint8) if pixels else gym.spaces.Box(-np.inf, np.inf, obs_shape)
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self.observation_space.sample(), 0.0, False, False, {}


def algorithm_class(algo: str) -> Any:
    from sb3_hpg import DBC, SACAE, DeepMDP

    return {"dbc": DBC, "deepmdp": DeepMDP, "sac_ae": SACAE}[algo]


def make_ours(algo: str, config: dict[str, Any], mixed_precision: str | None = None) -> Any:
    th.manual_seed(0)
    return algorithm_class(algo)(
        "CnnPolicy" if config["pixels"] else "MlpPolicy",
        SpacesEnv(config["obs_shape"], config["action_dim"]),
        defaults="authors",
        buffer_size=16,
        batch_size=config["batch_size"],
        augment_images=config["augment"] if config["pixels"] else None,
        mixed_precision=mixed_precision,
        seed=0,
        device="cpu",
    )


def our_update(model: Any, batch: dict[str, th.Tensor]) -> dict[str, float]:
    losses = model.train_on_samples(samples(batch))
    out = {k: v for k, v in losses.items() if k in ("critic_loss", "actor_loss", "ent_coef_loss", "transition_loss",
                                                    "reward_loss", "bisimulation_loss")}  # fmt: skip
    if "reconstruction_loss" in losses:
        out["ae_loss"] = losses["reconstruction_loss"] + model.__dict__.get("decoder_latent_coef", 0.0) * losses.get(
            "latent_loss", 0.0
        )
    return out


# ---------------------------------------------------------------------------------------------------- the pairing
def _linears(module: nn.Module) -> list[nn.Module]:
    return [m for m in module.modules() if isinstance(m, (nn.Linear, nn.Conv2d, nn.ConvTranspose2d, nn.LayerNorm))]


def _params(modules: list[nn.Module]) -> list[th.Tensor]:
    return [p for m in modules for p in (m.weight, m.bias)]


def pairs(model: Any, agent: Any) -> dict[str, list[tuple[th.Tensor, list[th.Tensor]]]]:
    """
    Per group, (our parameter, [their parameters]): one of theirs, or the rows of ours split between two of theirs
    (actor's last layer: mean, log-SD; P_hat's last layer: fc_mu, fc_sigma).
    """
    policy = model.policy
    out: dict[str, list[tuple[th.Tensor, list[th.Tensor]]]] = {}

    def one_to_one(name: str, ours: list[th.Tensor], theirs: list[th.Tensor]) -> None:
        assert [p.shape for p in ours] == [p.shape for p in theirs], (name, [p.shape for p in ours])
        out[name] = [(a, [b]) for a, b in zip(ours, theirs, strict=True)]

    encoder = policy.critic.features_extractor
    one_to_one("encoder", list(encoder.parameters()), list(agent.pixel_encoder.parameters()))
    actor_layers = _linears(policy.actor.latent_pi)
    their_actor = _linears(agent.actor.policy)
    one_to_one("actor.trunk", _params(actor_layers), _params(their_actor[:-1]))
    last = their_actor[-1]
    out["actor.heads"] = [
        (policy.actor.mu.weight, [last.weight]), (policy.actor.log_std.weight, [last.weight]),
        (policy.actor.mu.bias, [last.bias]), (policy.actor.log_std.bias, [last.bias]),
    ]  # fmt: skip
    for which, ours_critic, theirs_critic in (
        ("critic", policy.critic, agent.critic),
        ("critic_target", policy.critic_target, agent.critic_target),
    ):
        for j, their_q in enumerate((theirs_critic.Q1_net, theirs_critic.Q2_net)):
            one_to_one(f"{which}.q{j + 1}", _params(_linears(ours_critic.q_networks[j])), _params(_linears(their_q)))
    out["log_alpha"] = [(model.log_ent_coef, [agent.log_alpha])]
    representation = policy.representation
    if hasattr(agent, "transition_model"):
        ours_tm = _linears(representation.transition_model.net)
        theirs_tm = agent.transition_model
        one_to_one("transition.trunk", _params(ours_tm[:-1]), _params(_linears(theirs_tm.fc)))
        out["transition.heads"] = [
            (ours_tm[-1].weight, [theirs_tm.fc_mu.weight, theirs_tm.fc_sigma.weight]),
            (ours_tm[-1].bias, [theirs_tm.fc_mu.bias, theirs_tm.fc_sigma.bias]),
        ]
        one_to_one("reward", _params(_linears(representation.reward_model)), _params(_linears(agent.reward_predictor)))
    decoder = getattr(representation, "decoder", None) if hasattr(agent, "transition_model") else representation
    if decoder is not None and hasattr(agent, "pixel_decoder"):
        theirs_dec = agent.pixel_decoder
        one_to_one(
            "decoder", _params([decoder.fc, *_linears(decoder.deconvs)]),
            _params([theirs_dec.trunk[0], *_linears(theirs_dec.deconvnet)]),
        )  # fmt: skip
    return out


def _pieces(name: str, value: th.Tensor, n_theirs: int, index_in_group: int) -> list[th.Tensor]:
    """Our tensor as their tensors (split rows for two heads; the actor's mean/log-SD are handled by the caller)."""
    if n_theirs == 2:
        return list(value.chunk(2, dim=0))
    return [value.reshape(()) if name == "log_alpha" else value]


def our_optimizers(model: Any) -> list[th.optim.Optimizer]:
    opts = [model.critic.optimizer, model.actor.optimizer, model.representation.optimizer]
    if model.ent_coef_optimizer is not None:
        opts.append(model.ent_coef_optimizer)
    decoder = getattr(model.representation, "decoder", None)
    if decoder is not None and hasattr(decoder, "optimizer"):
        opts.append(decoder.optimizer)
    return opts


def reference_optimizers(agent: Any) -> list[th.optim.Optimizer]:
    names = ("pixel_encoder_opt", "actor_opt", "critic_opt", "log_alpha_opt", "transition_reward_opt",
             "pixel_decoder_opt")  # fmt: skip
    return [getattr(agent, n) for n in names if hasattr(agent, n)]


def _actor_rows(model: Any) -> int:
    return model.policy.actor.mu.weight.shape[0]


def sync(model: Any, agent: Any) -> None:
    """Put the reference in our exact state: weights, targets, Adam moments and step counts."""
    state = {id(p): st for opt in our_optimizers(model) for p, st in opt.state.items()}
    owner = {id(p): opt for opt in reference_optimizers(agent) for group in opt.param_groups for p in group["params"]}
    n = _actor_rows(model)
    with th.no_grad():
        for name, rows in pairs(model, agent).items():
            for index, (ours, theirs) in enumerate(rows):
                if name == "actor.heads":  # mu rows then log_std rows of their one last layer
                    part = slice(0, n) if index in (0, 2) else slice(n, 2 * n)
                    theirs[0][part].copy_(ours)
                    moments = state.get(id(ours))
                    opt = owner[id(theirs[0])]
                    full = opt.state.setdefault(theirs[0], {})
                    if moments is not None:
                        for key, value in moments.items():
                            if value.dim() == 0:
                                full[key] = value.detach().clone()
                            else:
                                full.setdefault(key, th.zeros_like(theirs[0]))[part] = value
                    continue
                values = _pieces(name, ours.detach(), len(theirs), index)
                moments = state.get(id(ours))
                split = (
                    [None] * len(theirs)
                    if moments is None
                    else [
                        {k: (_pieces(name, v, len(theirs), index)[i] if v.dim() > 0 else v).clone()
                         for k, v in moments.items()} for i in range(len(theirs))
                    ]
                )  # fmt: skip
                for t, v, m in zip(theirs, values, split, strict=True):
                    t.copy_(v)
                    if m is not None:  # their log_alpha is float64 (torch.tensor(np.log(...))): moments in its dtype
                        m = {key: (x.to(t.dtype) if x.shape == t.shape else x) for key, x in m.items()}
                    opt = owner.get(id(t))
                    if opt is None:
                        continue
                    if m is None:
                        opt.state.pop(t, None)
                    else:
                        opt.state[t] = m


def flat_groups(model: Any, agent: Any) -> dict[str, tuple[th.Tensor, th.Tensor]]:
    out = {}
    n = _actor_rows(model)
    for name, rows in pairs(model, agent).items():
        ours, theirs = [], []
        for index, (a, b) in enumerate(rows):
            ours.append(a.detach().flatten())
            if name == "actor.heads":
                part = slice(0, n) if index in (0, 2) else slice(n, 2 * n)
                theirs.append(b[0].detach()[part].flatten())
            else:
                theirs.append(th.cat([t.detach().flatten() for t in b]))
        out[name] = (th.cat(ours).clone(), th.cat(theirs).clone())
    return out


def compare(model: Any, agent: Any, before: dict[str, tuple[th.Tensor, th.Tensor]]) -> dict[str, dict[str, float]]:
    out = {}
    for name, (a, b) in flat_groups(model, agent).items():
        a, b = a.double(), b.double()
        diff = (a - b).abs()
        ratio = diff / (TIGHT["atol"] + TIGHT["rtol"] * b.abs())
        moved = (b - before[name][1].double()).norm()
        update_rel = float(diff.norm() / moved) if moved > 0 else float(diff.norm() > 0)
        out[name] = dict(
            max_abs=float(diff.max()),
            tol_ratio=float(ratio.max()),
            frac_beyond=float((ratio > 1).double().mean()),
            update_rel=update_rel,
        )
    return out


def reference_step(model: Any, k: int) -> int:
    """Their step counter at our update k: actor and target when even, where ours steps them."""
    first = bool(getattr(model, "delayed_updates_at_first_step", False))
    return 2000 + k - (1 if first else 0)


def check_config(module: types.ModuleType, algo: str, config: dict[str, Any], updates: int) -> dict[str, Any]:
    """Stepwise (same state) and free-running comparisons of one configuration."""
    model = make_ours(algo, config)
    free, synced = make_reference(module, algo, config, model), make_reference(module, algo, config, model)
    if config["pixels"]:  # the checks in one convolution layout (see in_our_convolution_layout)
        for agent in (free, synced):
            in_our_convolution_layout(model, agent.pixel_encoder.convnet)
    sync(model, free)
    stepwise, drift = [], []
    seconds = dict(ours=0.0, reference=0.0)
    for k, batch in enumerate(config_batches(config, updates, seed=1), start=1):
        sync(model, synced)
        before = flat_groups(model, synced)
        step = reference_step(model, k)
        losses: dict[str, dict[str, float]] = {}
        runs: list[tuple[str, Callable[[], dict[str, float]]]] = [
            ("ours", lambda batch=batch: our_update(model, batch)),
            ("synced", lambda batch=batch, step=step: reference_update(synced, batch, step)),
            ("free", lambda batch=batch, step=step: reference_update(free, batch, step)),
        ]
        for name, update in runs:
            th.manual_seed(1000 + k)
            start = time.perf_counter()
            losses[name] = update()
            if name != "free":
                seconds["ours" if name == "ours" else "reference"] += time.perf_counter() - start
        params = compare(model, synced, before)
        ok = loss_dicts_close(losses["ours"], losses["synced"], TIGHT["loss_atol"], TIGHT["loss_rtol"]) and all(
            p["frac_beyond"] <= TIGHT["frac_beyond"] and p["update_rel"] <= TIGHT["update_rtol"]
            for p in params.values()
        )
        stepwise.append(dict(update=k, losses_ours=losses["ours"], losses_ref=losses["synced"], params=params, ok=ok))
        drift.append(dict(update=k, losses_ours=losses["ours"], losses_ref=losses["free"]))
        worst = max(params.items(), key=lambda item: item[1]["tol_ratio"])
        print(
            f"  update {k:2d}: "
            + ", ".join(f"{n} {losses['ours'].get(n, float('nan')):.7g}/{v:.7g}" for n, v in losses["synced"].items())
            + f"; same state {'OK' if ok else 'FAIL'} (worst {worst[0]} tol_ratio {worst[1]['tol_ratio']:.2e})",
            flush=True,
        )
    drift_ok = all(
        loss_dicts_close(r["losses_ours"], r["losses_ref"], DRIFT["loss_atol"], DRIFT["loss_rtol"]) for r in drift
    )
    return dict(
        config={k: (list(v) if isinstance(v, tuple) else v) for k, v in config.items()},
        stepwise=stepwise,
        stepwise_ok=all(s["ok"] for s in stepwise),
        drift=drift,
        drift_ok=drift_ok,
        seconds_per_update=dict(ours=seconds["ours"] / updates, reference=seconds["reference"] / updates),
    )


def configs(algo: str, batch_size_pixels: int) -> list[dict[str, Any]]:
    out = []
    for action_dim in (1, 6):
        if algo != "sac_ae":  # SAC-AE reconstructs images: no state variant on either side
            out.append(dict(pixels=False, augment=False, obs_shape=(7,), action_dim=action_dim, batch_size=256))
        out.append(
            dict(pixels=True, augment=True, obs_shape=(9, 84, 84), action_dim=action_dim, batch_size=batch_size_pixels)
        )
    return out


def time_updates(
    module: types.ModuleType, algo: str, batch_size: int, repeats: int, pixels: bool = True
) -> dict[str, float]:
    """Seconds per update, |A| = 6, pixels (batch_size x 9x84x84, augmented) or states (7-d, batch 256), interleaved:
    theirs, ours fp32 / bf16."""
    from sb3_hpg.common.precision import CPU_BF16_FLAGS, cpu_flags

    config = (
        dict(pixels=True, augment=True, obs_shape=(9, 84, 84), action_dim=6, batch_size=batch_size)
        if pixels
        else dict(pixels=False, augment=False, obs_shape=(7,), action_dim=6, batch_size=256)
    )
    ours = make_ours(algo, config)
    agent = make_reference(module, algo, config, ours, rounded_shift=False)  # their augmentation as published
    sides: dict[str, Callable[[dict[str, th.Tensor], int], Any]] = {
        "reference": lambda b, k: reference_update(agent, b, reference_step(ours, k)),
        "ours_fp32": lambda b, k: our_update(ours, b),
    }
    if cpu_flags() & set(CPU_BF16_FLAGS):
        ours_bf16 = make_ours(algo, config, mixed_precision="bf16")
        sides["ours_bf16"] = lambda b, k: our_update(ours_bf16, b)
    repeats = -(-repeats // 2) * 2  # whole cycles of the delayed actor (seconds_per_update)
    times: dict[str, list[float]] = {name: [] for name in sides}
    for k, batch in enumerate(config_batches(config, repeats + 1, seed=2), start=1):
        for name, update in sides.items():
            th.manual_seed(k)
            start = time.perf_counter()
            update(batch, k)
            if k > 1:  # the first update warms up
                times[name].append(time.perf_counter() - start)
    return {name: seconds_per_update(values) for name, values in times.items()}


def run_algo(algo: str, args: argparse.Namespace) -> dict[str, Any]:
    module = import_authors(Path(args.hpg_path), algo)
    results: dict[str, Any] = dict(augmentation_check=augmentation_check(module), configs=[])
    for config in configs(algo, args.pixel_batch_size):
        print(f"{algo} {config}", flush=True)
        results["configs"].append(check_config(module, algo, config, args.updates))
    results["ok"] = results["augmentation_check"]["ok"] and all(
        c["stepwise_ok"] and c["drift_ok"] for c in results["configs"]
    )
    if args.time_repeats > 0:
        results["seconds_per_update"] = time_updates(module, algo, args.time_batch_size, args.time_repeats)
        print(f"{algo} seconds per update: {results['seconds_per_update']}", flush=True)
        if algo != "sac_ae":  # SAC-AE reconstructs images: no state variant on either side
            repeats = max(args.time_repeats, getattr(args, "state_time_repeats", 0))
            results["states_seconds_per_update"] = time_updates(module, algo, 256, repeats, pixels=False)
            print(f"{algo} seconds per update, states: {results['states_seconds_per_update']}", flush=True)
    return results


def run(args: argparse.Namespace) -> dict[str, Any]:
    return run_algo("dbc", args)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of this check (``check_authors_reference.py`` adds them when it runs it)."""
    if not any(action.dest == "hpg_path" for action in parser._actions):
        parser.add_argument("--hpg-path", required=True)


def main(algo: str) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hpg-path", required=True)
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--pixel-batch-size", type=int, default=32)
    parser.add_argument("--time-batch-size", type=int, default=256)
    parser.add_argument("--time-repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    cli = parser.parse_args()
    th.set_num_threads(1)
    result = run_algo(algo, cli)
    if cli.out:
        import json

        Path(cli.out).write_text(json.dumps(result, indent=1))
    print("OK" if result["ok"] else "FAIL")
    sys.exit(0 if result["ok"] else 1)


if __name__ == "__main__":
    main("dbc")
