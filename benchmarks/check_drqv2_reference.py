"""
``sb3_hpg.DrQV2`` against the authors' DrQ-v2 (facebookresearch/drqv2, ``drqv2.py``: ``DrQV2Agent``): both start
from the same weights (ours copied into the reference), take the same batches and the same noise (``torch.manual_seed``
before each update; both draw the target-action noise, then the actor-loss noise, from torch's global RNG), and the
losses of every update and all parameters after 1 and after ``--updates`` (10) updates are compared.

    git clone https://github.com/facebookresearch/drqv2 /work/ref/drqv2   # any checkout; checked at c0c650b
    OMP_NUM_THREADS=1 python benchmarks/check_drqv2_reference.py --drqv2-path /work/ref/drqv2
    python benchmarks/check_drqv2_reference.py --drqv2-path .ref/drqv2 --device cuda --output drqv2_reference_cuda.json

The reference is neither a dependency nor copied here: ``drqv2.py`` and its ``utils.py`` are imported from the
checkout (``hydra`` and ``omegaconf``, imported there but unused by the agent, are stubbed if not installed; the
checkout is not modified). Image augmentation is off on both sides (ours ``augment_images=False``, the reference's
``aug`` replaced by the identity; ``--augment``: on both sides, theirs rounded to integers, as its bilinear shift at
the pixel-centre grid is an integer shift up to float error), so the comparison covers the encoder, actor, critic, target critic, n-step TD
target, clipped noise, the straight-through clamp of DrQ-v2's ``TruncatedNormal``, the optimisers and the Polyak
update. Batches: uint8 images (B, 9, 84, 84), uniform actions, rewards N(0, 1), discount 0.99**3, no termination, one
fresh batch per update from a fixed numpy seed; constant exploration SD 0.2, clip 0.3. fp32, on the CPU by default.

Device (``--device``, default ``cpu``): both agents, the batches and every check run on it (``--device cuda``: the GPU
check, ``benchmarks/gpu/run_gpu_check.sh``); on the CPU the run is the same as without the option. On a CUDA device
the checks run in strict fp32 and deterministic cuDNN (``cudnn.allow_tf32``, ``cuda.matmul.allow_tf32`` and
``cudnn.benchmark`` off, ``cudnn.deterministic`` on; ``--tf32`` leaves torch's defaults): TF32 convolutions round
the inputs to 10 mantissa bits, far beyond the tight tolerances, and so would atomically summed gradients' run-to-run
order. The noise of both updates is drawn on the device from its generator (ours and DrQ-v2 both draw where the
actions are), but our image shifts are drawn from torch's CPU generator on every device and DrQ-v2's
``RandomShiftsAug`` from the device's: off the CPU the augmentation check feeds the reference the images on the CPU
(the same shifts; ours runs on the device, its ``gather`` path), and ``--augment`` runs the reference's augmentation
on the CPU copy of its batch (the same draws as ours; the rest of its update stays on the device).

Four runs share weights, batches and seeds: ours (O); the reference as published (R: two for-loop Adams, encoder and
critic); the reference with one fused Adam over encoder + critic (F: ours' optimiser arithmetic, a pure rounding
change of R: the noise floor); and a reference S put into O's exact state (weights, target, Adam moments and step
counts) before each update, so that every one of the 10 updates is also checked from the same state.

Tolerances and why. Tight (O vs R after 1 update, and O vs S at each of the 10 updates): every weight |dw| <= 1e-6 +
1e-5 |w|; per group ||dw|| <= 1e-2 ||w - w_before||; both losses |dl| <= 1e-6 + 1e-5 |l|. One Adam step is
lr * g / (|g| + eps) (~lr = 1e-4 per weight), insensitive to fp32 rounding of g, so rounding-level differences stay
~1e-7; a real mismatch (a wrong input, target, noise draw, SD, clip, tau, detach) moves whole groups by a sizeable
fraction of lr (update_rel 0.3 to 1 for SD 0.21 vs 0.2, clip 0.25 vs 0.3 or tau 0.02 vs 0.01, already at update 1).
These are the exact checks. Drift (O vs R after 10 free-running updates) is reported with a sanity bound only, per
group ||dw|| <= 0.2 ||w - w_start|| and per update |dl| <= 1e-2 + 5e-2 |l|: free-running fp32 trajectories of this
network are chaotic. A pre-activation near a ReLU kink (or Q1 ~ Q2 in the min) that rounds to the other side changes
a gradient by one sample's share, and Adam's per-weight normalisation turns that into a visible step for the weights
whose gradient is near zero; the difference then grows. F, a pure rounding change of R, drifts from R by 2 to 5 % of
the weight change in 10 updates at |A| = 6 (batch 256), while at |A| = 1 F stays on R and O drifts from both by up to
2 %, although every one of O's updates matches S tightly. So neither max |dw| nor a multiple of F's drift after 10
updates is a valid criterion; the per-update checks from the same state are.

Also checked: the augmentation (ours against ``RandomShiftsAug`` on the same images and RNG state: the same shifts)
and the warm-up actions (DrQ-v2's ``act`` before ``num_expl_steps`` against what our DrQV2 stores before
``learning_starts``: both uniform on [-1, 1], Kolmogorov-Smirnov test).

Layout. Ours gives its encoder the image batch channels-last on the CPU (``_in_convolution_layout``: oneDNN's
convolutions are ~30% faster on it); the same values summed in another order move, at the first Adam steps, the
weights whose gradient is ~0 by up to 2 lr, beyond the tight tolerance. So the reference's encoder is fed the same
layout during the checks (forward hooks on its ``convnet``: ``authors_reference_common.in_our_convolution_layout``; its code
is unchanged).

Speed (``--speed-repeats``, default 10; 0: off): seconds per update of ours and of the reference as published (NCHW),
after the checks, in turn in this process on the same batch and threads (two warm-up updates each, medians), and of
the reference fed our layout (what the layout alone gives). The seconds summed inside the checks
(``seconds_per_update``) are kept for comparison with earlier results, but ours always runs first there after a sync.

Writes ``results/drqv2_reference.json``; exits 1 if any check is beyond its tolerance.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import importlib.util
import sys
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from authors_reference_common import in_our_convolution_layout, samples, time_interleaved
from common import machine, write_json
from torch import nn

#: one update from the same state: |dw| <= atol + rtol |w| for every weight, ||dw|| <= update_rtol ||w - w_before||
#: per group, |dloss| <= loss_atol + loss_rtol |loss|
TIGHT: dict[str, float] = dict(atol=1e-6, rtol=1e-5, update_rtol=1e-2, loss_atol=1e-6, loss_rtol=1e-5)
#: after the free-running updates (a sanity bound against gross errors): per group ||dw|| <= update_rtol ||w - w_start||,
#: per update |dloss| <= loss_atol + loss_rtol |loss|
DRIFT: dict[str, float] = dict(update_rtol=0.2, loss_atol=1e-2, loss_rtol=5e-2)
GAMMA = 0.99
N_STEPS = 3


# --------------------------------------------------------------------------------------------------- reference side
def import_reference(path: Path) -> tuple[types.ModuleType, types.ModuleType]:
    """Import ``drqv2.py`` and ``utils.py`` from the checkout at ``path`` (as ``drqv2_reference`` and its ``utils``)."""
    for name in ("drqv2.py", "utils.py"):
        if not (path / name).is_file():
            raise SystemExit(f"{path / name} not found: --drqv2-path must be a checkout of facebookresearch/drqv2")
    stubs: dict[str, types.ModuleType] = {}
    for name in ("hydra", "omegaconf"):  # imported at the top of drqv2.py / utils.py, unused by the agent
        if importlib.util.find_spec(name) is None:
            stub = types.ModuleType(name)
            if name == "omegaconf":
                stub.OmegaConf = None  # type: ignore[attr-defined]
            stubs[name] = stub
    saved = {name: sys.modules.get(name) for name in (*stubs, "utils")}
    sys.modules.update(stubs)
    try:
        utils_spec = importlib.util.spec_from_file_location("utils", path / "utils.py")
        assert utils_spec is not None and utils_spec.loader is not None
        utils = importlib.util.module_from_spec(utils_spec)
        sys.modules["utils"] = utils  # drqv2.py does ``import utils``
        utils_spec.loader.exec_module(utils)
        agent_spec = importlib.util.spec_from_file_location("drqv2_reference", path / "drqv2.py")
        assert agent_spec is not None and agent_spec.loader is not None
        drqv2 = importlib.util.module_from_spec(agent_spec)
        agent_spec.loader.exec_module(drqv2)
    finally:  # leave sys.modules as it was (the loaded modules keep their references)
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module
    return drqv2, utils


def make_reference(drqv2: types.ModuleType, args: argparse.Namespace) -> Any:
    agent = drqv2.DrQV2Agent(
        obs_shape=(9, 84, 84),
        action_shape=(args.action_dim,),
        device=args.device,
        lr=args.lr,
        feature_dim=args.feature_dim,
        hidden_dim=args.hidden_dim,
        critic_target_tau=args.tau,
        num_expl_steps=0,
        update_every_steps=1,
        stddev_schedule=str(args.stddev),
        stddev_clip=args.stddev_clip,
        use_tb=True,  # the losses are returned in the metrics only with use_tb
    )
    if args.augment:  # their bilinear shift rounded: the exact integer shift up to grid_sample's float error
        aug = agent.aug
        if th.device(args.device).type == "cpu":
            agent.aug = lambda x: aug(x).round()
        else:  # our shifts come from the CPU generator on every device: theirs too (see the module docstring)
            agent.aug = lambda x: aug(x.cpu()).round().to(x.device)
    else:
        agent.aug = nn.Identity()  # augmentation off (ours: augment_images=False)
    return agent


def check_augmentation(drqv2: types.ModuleType, seed: int = 5, device: str = "cpu") -> dict[str, Any]:
    """
    Ours (on ``device``) against DrQ-v2's ``RandomShiftsAug`` on the same images and RNG state: the same shifts.
    The reference runs on the CPU: ours draws its shifts from the CPU generator on every device, DrQ-v2 from the
    generator of the images' device.
    """
    from sb3_hpg.common.augmentation import random_shift

    images = th.randint(0, 256, (64, 9, 84, 84), dtype=th.uint8)
    th.manual_seed(seed)
    reference = drqv2.RandomShiftsAug(pad=4)(images.float())
    th.manual_seed(seed)
    ours = random_shift(images.to(device), 4).float().cpu()
    max_abs = float((reference - ours).abs().max())
    same = bool(th.equal(reference.round(), ours))
    return dict(max_abs_grey_levels=max_abs, same_after_rounding=same, ok=same and max_abs < 0.01)


def check_warmup(drqv2: types.ModuleType, args: argparse.Namespace, n_steps: int = 500) -> dict[str, Any]:
    """
    The warm-up actions: DrQ-v2's ``act`` before ``num_expl_steps`` (uniform on [-1, 1]) against the actions our DrQV2
    stores before ``learning_starts`` (``uniform_warmup=True``): share at the bounds, mean |a| and a two-sample
    Kolmogorov-Smirnov test on the pooled components.
    """
    from scipy.stats import ks_2samp

    from sb3_hpg import DrQV2

    agent = drqv2.DrQV2Agent(
        obs_shape=(9, 84, 84), action_shape=(args.action_dim,), device=args.device, lr=args.lr,
        feature_dim=args.feature_dim,
        hidden_dim=64, critic_target_tau=args.tau, num_expl_steps=10**9, update_every_steps=1,
        stddev_schedule="1.0", stddev_clip=args.stddev_clip, use_tb=False,
    )  # fmt: skip
    obs = np.zeros((9, 84, 84), np.uint8)
    with th.no_grad():
        theirs = np.concatenate([agent.act(obs, step=0, eval_mode=False) for _ in range(n_steps)])
    model = DrQV2(
        "MlpPolicy", StatesEnv(args.action_dim), learning_starts=n_steps, buffer_size=n_steps + 1, seed=0,
        device=args.device,
    )  # fmt: skip
    model.learn(n_steps)
    ours = model.replay_buffer.actions[:n_steps].reshape(-1)
    test = ks_2samp(ours, theirs)
    rows = {
        name: dict(at_bounds=float(np.mean(np.abs(a) > 0.999)), mean_abs=float(np.mean(np.abs(a))))
        for name, a in (("ours", ours), ("reference", theirs))
    }
    ok = rows["ours"]["at_bounds"] < 0.01 and abs(rows["ours"]["mean_abs"] - 0.5) < 0.03 and test.pvalue > 1e-3
    return dict(**rows, ks_statistic=float(test.statistic), ks_pvalue=float(test.pvalue), ok=bool(ok))


def fuse_reference_optimisers(agent: Any) -> None:
    """Noise-floor variant: one fused Adam over encoder + critic, as ours (a float-rounding change only)."""
    lr = agent.critic_opt.param_groups[0]["lr"]
    opt = th.optim.Adam([*agent.encoder.parameters(), *agent.critic.parameters()], lr=lr, fused=True)

    class _Noop:
        def zero_grad(self, set_to_none: bool = True) -> None:
            pass

        def step(self) -> None:
            pass

    agent.critic_opt = opt
    agent.encoder_opt = _Noop()  # critic_opt.zero_grad / step now cover the encoder
    agent.actor_opt = th.optim.Adam(agent.actor.parameters(), lr=lr, fused=True)


def reference_update(agent: Any, batch: dict[str, th.Tensor]) -> dict[str, float]:
    replay_iter = iter([(batch["obs"], batch["action"], batch["reward"], batch["discount"], batch["next_obs"])])
    metrics = agent.update(replay_iter, step=0)
    return dict(critic_loss=float(metrics["critic_loss"]), actor_loss=float(metrics["actor_loss"]))


def reference_groups(agent: Any) -> dict[str, nn.Module]:
    return {
        "encoder": agent.encoder.convnet,
        "actor.trunk": agent.actor.trunk,
        "actor.mu": agent.actor.policy,
        "critic.trunk": agent.critic.trunk,
        "critic.q1": agent.critic.Q1,
        "critic.q2": agent.critic.Q2,
        "critic_target.trunk": agent.critic_target.trunk,
        "critic_target.q1": agent.critic_target.Q1,
        "critic_target.q2": agent.critic_target.Q2,
    }


# --------------------------------------------------------------------------------------------------------- our side
class ImageEnv(gym.Env):
    """Spaces only (9x84x84 uint8 frames, actions in [-1, 1]^d): the model is built on it, never trained on it."""

    def __init__(self, action_dim: int) -> None:
        self.observation_space = gym.spaces.Box(0, 255, (9, 84, 84), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros((9, 84, 84), np.uint8), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros((9, 84, 84), np.uint8), 0.0, False, False, {}


class StatesEnv(gym.Env):
    """A state env of spaces only (the warm-up check: actions only)."""

    def __init__(self, action_dim: int) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return np.zeros(4, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(4, np.float32), 0.0, False, False, {}


def make_ours(args: argparse.Namespace) -> Any:
    from sb3_hpg import DrQV2

    return DrQV2(
        "CnnPolicy",
        ImageEnv(args.action_dim),
        learning_rate=args.lr,
        buffer_size=16,
        replay_buffer_kwargs=dict(frame_stack=3),
        batch_size=args.batch_size,
        tau=args.tau,
        n_steps=N_STEPS,
        gamma=GAMMA,
        policy_delay=1,
        target_update_interval=1,
        target_noise_clip=args.stddev_clip,
        exploration_noise_initial=args.stddev,
        exploration_noise_final=args.stddev,
        augment_images=args.augment,
        target_encoder=False,
        policy_kwargs=dict(
            net_arch=[args.hidden_dim, args.hidden_dim], features_extractor_kwargs=dict(features_dim=args.feature_dim)
        ),
        seed=0,
        device=args.device,
    )


def our_groups(model: Any) -> dict[str, nn.Module]:
    policy = model.policy
    return {
        "encoder": policy.critic.features_extractor.convnet,
        "actor.trunk": policy.actor.trunk,
        "actor.mu": policy.actor.mu,
        "critic.trunk": policy.critic.trunk,
        "critic.q1": policy.critic.q_networks[0],
        "critic.q2": policy.critic.q_networks[1],
        "critic_target.trunk": policy.critic_target.trunk,
        "critic_target.q1": policy.critic_target.q_networks[0],
        "critic_target.q2": policy.critic_target.q_networks[1],
    }


def our_update(model: Any, batch: dict[str, th.Tensor]) -> dict[str, float]:
    losses = model.train_on_samples(samples(batch))
    return dict(critic_loss=float(losses["critic_loss"]), actor_loss=float(losses["actor_loss"]))


# ----------------------------------------------------------------------------------------------------- comparison
def copy_weights(source: dict[str, nn.Module], target: dict[str, nn.Module]) -> None:
    """Copy every parameter of each group of ``source`` into the same group of ``target`` (same order and shapes)."""
    with th.no_grad():
        for group, module in source.items():
            src = list(module.parameters())
            trg = list(target[group].parameters())
            shapes = [tuple(p.shape) for p in src], [tuple(p.shape) for p in trg]
            if shapes[0] != shapes[1]:
                raise SystemExit(f"{group}: parameter shapes differ, ours {shapes[0]} vs reference {shapes[1]}")
            for s, t in zip(src, trg, strict=True):
                t.copy_(s)


def check_coverage(model: Any, groups: dict[str, nn.Module]) -> list[str]:
    """
    Names of our policy's parameters that are in none of the compared groups (should be none), besides the target
    encoder, which ``target_encoder=False`` leaves unused (DrQ-v2 has none).
    """
    covered = {id(p) for module in groups.values() for p in module.parameters()}
    unused = {id(p) for p in model.policy.critic_target.features_extractor.parameters()}
    unused |= {id(p) for p in model.policy.actor_target.parameters()}  # SB3's target actor: unused by DrQ-v2's update
    return [name for name, p in model.policy.named_parameters() if id(p) not in covered | unused]


def compare(
    ours: dict[str, nn.Module],
    ref: dict[str, nn.Module],
    atol: float,
    rtol: float,
    start: dict[str, th.Tensor] | None = None,
) -> dict[str, dict[str, float]]:
    """
    Per group: max |ours - ref|, max |ours - ref| / max |ref|, the worst elementwise |d| / (atol + rtol |ref|), the
    fraction of elements beyond that tolerance and, given the weights at the start, the relative difference of the
    weight change, ||w_ours - w_ref|| / ||w_ref - w_start|| (L2 over the group).
    """
    out: dict[str, dict[str, float]] = {}
    for group in ours:
        a = th.cat([p.detach().flatten() for p in ours[group].parameters()]).double()
        b = th.cat([p.detach().flatten() for p in ref[group].parameters()]).double()
        diff = (a - b).abs()
        ratio = diff / (atol + rtol * b.abs())
        row = dict(
            max_abs=float(diff.max()),
            max_rel=float(diff.max() / b.abs().max().clamp_min(1e-30)),
            tol_ratio=float(ratio.max()),
            frac_beyond=float((ratio > 1).double().mean()),
        )
        if start is not None:
            moved = (b - start[group].double()).norm()
            row["update_rel"] = float(diff.norm() / moved.clamp_min(1e-30))
        out[group] = row
    return out


def snapshot(groups: dict[str, nn.Module]) -> dict[str, th.Tensor]:
    return {g: th.cat([p.detach().flatten() for p in m.parameters()]).clone() for g, m in groups.items()}


def batches(args: argparse.Namespace) -> Iterator[dict[str, th.Tensor]]:
    rng = np.random.default_rng(args.batch_seed)
    shape = (args.batch_size, 9, 84, 84)
    for _ in range(args.updates):
        batch = dict(
            obs=th.as_tensor(rng.integers(0, 256, shape, dtype=np.uint8)),
            action=th.as_tensor(rng.uniform(-1, 1, (args.batch_size, args.action_dim)).astype(np.float32)),
            reward=th.as_tensor(rng.normal(size=(args.batch_size, 1)).astype(np.float32)),
            discount=th.full((args.batch_size, 1), GAMMA**N_STEPS, dtype=th.float32),
            next_obs=th.as_tensor(rng.integers(0, 256, shape, dtype=np.uint8)),
        )
        yield {key: value.to(args.device) for key, value in batch.items()}  # on the CPU: the same tensors


def sync_reference(model: Any, ours: dict[str, nn.Module], agent: Any, ref: dict[str, nn.Module]) -> None:
    """Put the reference agent in our exact state: weights, target weights and every Adam moment and step count."""
    copy_weights(ours, ref)
    our_state = {id(p): st for opt in (model.critic.optimizer, model.actor.optimizer) for p, st in opt.state.items()}
    ref_opts = (agent.encoder_opt, agent.critic_opt, agent.actor_opt)
    owner = {id(p): opt for opt in ref_opts for group in opt.param_groups for p in group["params"]}
    for group in ours:
        if group.startswith("critic_target"):
            continue
        for po, pr in zip(ours[group].parameters(), ref[group].parameters(), strict=True):
            opt, state = owner[id(pr)], our_state.get(id(po))
            if state is None:
                opt.state.pop(pr, None)
            else:
                opt.state[pr] = {k: v.detach().clone() for k, v in state.items()}


def loss_row(k: int, a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    row: dict[str, float] = dict(update=k)
    for name in ("critic_loss", "actor_loss"):
        row[f"{name}_ours"], row[f"{name}_ref"] = a[name], b[name]
        row[f"{name}_abs"] = abs(a[name] - b[name])
        row[f"{name}_rel"] = row[f"{name}_abs"] / max(abs(b[name]), 1e-30)
    return row


def tight_ok(params: dict[str, dict[str, float]], rows: list[dict[str, float]]) -> bool:
    """The tight criterion (one update from the same state): elementwise, on the weight change and on the losses."""
    tol = TIGHT
    return all(p["tol_ratio"] <= 1.0 and p["update_rel"] <= tol["update_rtol"] for p in params.values()) and all(
        r[f"{n}_abs"] <= tol["loss_atol"] + tol["loss_rtol"] * abs(r[f"{n}_ref"])
        for r in rows
        for n in ("critic_loss", "actor_loss")
    )


def run(model: Any, ref: Any, args: argparse.Namespace) -> dict[str, Any]:
    """
    Four runs from the same weights, the same batches and the same seed before each update: ours (O), the reference
    as published (R), the reference with one fused Adam (F: the rounding floor), and a reference S put in O's exact
    state (weights and Adam moments) before each update (one-update checks at every step, free of the drift).
    """
    fused = copy.deepcopy(ref)
    fuse_reference_optimisers(fused)
    synced = copy.deepcopy(ref)
    g_o, g_r, g_f, g_s = our_groups(model), reference_groups(ref), reference_groups(fused), reference_groups(synced)
    start = snapshot(g_r)
    free: dict[str, list[dict[str, float]]] = dict(ours_vs_ref=[], floor_vs_ref=[], ours_vs_floor=[])
    stepwise: list[dict[str, Any]] = []
    checkpoints: dict[str, Any] = {}
    seconds = dict(ours=0.0, reference=0.0)
    for k, batch in enumerate(batches(args), start=1):
        sync_reference(model, g_o, synced, g_s)
        before = snapshot(g_o)
        losses = {}
        for name, update in (
            ("ours", lambda b: our_update(model, b)),
            ("ref", lambda b: reference_update(ref, b)),
            ("floor", lambda b: reference_update(fused, b)),
            ("synced", lambda b: reference_update(synced, b)),
        ):
            th.manual_seed(args.noise_seed + k)
            t0 = time.perf_counter()
            losses[name] = update(batch)
            if name in ("ours", "ref"):
                seconds["ours" if name == "ours" else "reference"] += time.perf_counter() - t0
        free["ours_vs_ref"].append(loss_row(k, losses["ours"], losses["ref"]))
        free["floor_vs_ref"].append(loss_row(k, losses["floor"], losses["ref"]))
        free["ours_vs_floor"].append(loss_row(k, losses["ours"], losses["floor"]))
        step_row = loss_row(k, losses["ours"], losses["synced"])
        params = compare(g_o, g_s, TIGHT["atol"], TIGHT["rtol"], before)
        stepwise.append(dict(losses=step_row, parameters=params, ok=tight_ok(params, [step_row])))
        r = free["ours_vs_ref"][-1]
        print(
            f"  update {k:2d}: critic {r['critic_loss_ours']:.8g} vs {r['critic_loss_ref']:.8g}"
            f" (rel {r['critic_loss_rel']:.1e}), actor {r['actor_loss_ours']:.8g} vs {r['actor_loss_ref']:.8g}"
            f" (rel {r['actor_loss_rel']:.1e}); same-state step: {'OK' if stepwise[-1]['ok'] else 'FAIL'}"
            f" (worst tol_ratio {max(p['tol_ratio'] for p in params.values()):.2e})",
            flush=True,
        )
        if k in (1, args.updates):
            cp: dict[str, Any] = dict(
                ours_vs_ref=compare(g_o, g_r, TIGHT["atol"], TIGHT["rtol"], start),
                floor_vs_ref=compare(g_f, g_r, TIGHT["atol"], TIGHT["rtol"], start),
                ours_vs_floor=compare(g_o, g_f, TIGHT["atol"], TIGHT["rtol"], start),
            )
            if k == 1:
                cp["ok"] = tight_ok(cp["ours_vs_ref"], free["ours_vs_ref"][:1])
            else:  # a sanity bound only (see the module docstring): the stepwise checks are the exact ones
                cp["ok"] = all(p["update_rel"] <= DRIFT["update_rtol"] for p in cp["ours_vs_ref"].values()) and all(
                    r[f"{n}_abs"] <= DRIFT["loss_atol"] + DRIFT["loss_rtol"] * abs(r[f"{n}_ref"])
                    for r in free["ours_vs_ref"]
                    for n in ("critic_loss", "actor_loss")
                )
            checkpoints[str(k)] = cp
    return dict(
        losses=free,
        checkpoints=checkpoints,
        stepwise=stepwise,
        stepwise_ok=all(s["ok"] for s in stepwise),
        seconds_per_update=dict(ours=seconds["ours"] / args.updates, reference=seconds["reference"] / args.updates),
    )


def speed(model: Any, ref: Any, layout_hooks: list[Any], args: argparse.Namespace) -> dict[str, float]:
    """
    Seconds per update on one batch, in turn (medians): ours, the reference as published (its encoder's hooks that
    feed it our layout removed) and the reference fed our layout (``reference_in_our_layout``).
    """
    batch = next(iter(batches(args)))
    in_our_layout = copy.deepcopy(ref)  # keeps the hook
    for hook in layout_hooks:
        hook.remove()
    counter = dict(ours=0, reference=0, reference_in_our_layout=0)

    def side(name: str, update: Any) -> Any:
        def run() -> None:
            counter[name] += 1
            th.manual_seed(args.noise_seed + counter[name])
            update(batch)

        return run

    return time_interleaved(
        side("ours", lambda b: our_update(model, b)),
        side("reference", lambda b: reference_update(ref, b)),
        repeats=args.speed_repeats,
        others=dict(
            reference_in_our_layout=side("reference_in_our_layout", lambda b: reference_update(in_our_layout, b))
        ),
    )


def print_table(title: str, params: dict[str, dict[str, float]], floor: dict[str, dict[str, float]] | None) -> None:
    print(title)
    extra = f" {'floor_upd':>9s}" if floor else ""
    print(
        f"  {'group':20s} {'max_abs':>9s} {'max_rel':>9s} {'tol_ratio':>9s} {'beyond':>9s} {'update_rel':>10s}{extra}"
    )
    for g, p in params.items():
        extra = f" {floor[g]['update_rel']:9.2e}" if floor else ""
        print(
            f"  {g:20s} {p['max_abs']:9.2e} {p['max_rel']:9.2e} {p['tol_ratio']:9.2e} {p['frac_beyond']:9.2e}"
            f" {p['update_rel']:10.2e}{extra}"
        )


def report(result: dict[str, Any], args: argparse.Namespace) -> None:
    first, last = result["checkpoints"]["1"], result["checkpoints"][str(args.updates)]
    print_table(
        f"ours vs reference after 1 update (tight): {'OK' if first['ok'] else 'FAIL'}", first["ours_vs_ref"], None
    )
    worst: dict[str, dict[str, float]] = {}
    for step in result["stepwise"]:
        for g, p in step["parameters"].items():
            w = worst.setdefault(g, dict.fromkeys(p, 0.0))
            for key, value in p.items():
                w[key] = max(w[key], value)
    ok = "OK" if result["stepwise_ok"] else "FAIL"
    print_table(
        f"each of the {args.updates} updates from the same state (tight), worst over updates: {ok}", worst, None
    )
    step_losses = max(max(s["losses"]["critic_loss_rel"], s["losses"]["actor_loss_rel"]) for s in result["stepwise"])
    print(f"  losses: worst relative difference {step_losses:.2e}")
    if args.updates > 1:
        ok = "OK" if last["ok"] else "FAIL"
        print_table(
            f"ours vs reference after {args.updates} free-running updates (drift; floor_upd: fused-Adam reference vs"
            f" reference): {ok}",
            last["ours_vs_ref"],
            last["floor_vs_ref"],
        )
        for key in ("ours_vs_ref", "floor_vs_ref", "ours_vs_floor"):
            rows = result["losses"][key]
            print(
                f"  losses {key}: worst |d| critic {max(r['critic_loss_abs'] for r in rows):.2e},"
                f" actor {max(r['actor_loss_abs'] for r in rows):.2e}"
            )


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--drqv2-path", type=Path, required=True, help="checkout of facebookresearch/drqv2")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--action-dim", type=int, default=6)
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--tau", type=float, default=0.01)
    parser.add_argument("--hidden-dim", type=int, default=1024)
    parser.add_argument("--feature-dim", type=int, default=50)
    parser.add_argument("--stddev", type=float, default=0.2, help="constant exploration SD (stddev_schedule)")
    parser.add_argument("--stddev-clip", type=float, default=0.3)
    parser.add_argument("--batch-seed", type=int, default=0)
    parser.add_argument(
        "--noise-seed", type=int, default=1000, help="torch.manual_seed(noise_seed + k) before update k"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu", help="torch device of both agents and the batches (cpu, cuda)")
    parser.add_argument(
        "--tf32", action="store_true", help="on CUDA: leave TF32 and cuDNN autotuning at torch's defaults (loose)"
    )
    parser.add_argument(
        "--augment", action="store_true", help="with DrQ-v2's augmentation on both sides (theirs rounded to integers)"
    )
    parser.add_argument(
        "--speed-repeats", type=int, default=10, help="interleaved timed updates after the checks (0: no timing)"
    )
    parser.add_argument("--output", default="drqv2_reference.json", help="file name under benchmarks/results")
    args = parser.parse_args()
    if args.updates < 1:
        parser.error("--updates must be >= 1")
    if args.speed_repeats < 0:
        parser.error("--speed-repeats must be >= 0")
    th.set_num_threads(args.threads)
    device = th.device(args.device)
    if device.type == "cuda":
        if not th.cuda.is_available():
            raise SystemExit(f"--device {args.device}: CUDA is not available (torch {th.__version__})")
        if not args.tf32:  # strict fp32 and a deterministic order of every sum (see the module docstring)
            th.backends.cuda.matmul.allow_tf32 = False
            th.backends.cudnn.allow_tf32 = False
            th.backends.cudnn.benchmark = False
            th.backends.cudnn.deterministic = True

    drqv2, _ = import_reference(args.drqv2_path.resolve())
    th.manual_seed(0)
    model = make_ours(args)
    ref = make_reference(drqv2, args)
    ours_g, ref_g = our_groups(model), reference_groups(ref)
    uncovered = check_coverage(model, ours_g)
    if uncovered:
        raise SystemExit(f"parameters of our policy in no compared group: {uncovered}")
    copy_weights(ours_g, ref_g)
    unequal = [g for g, w in snapshot(ours_g).items() if not th.equal(w, snapshot(ref_g)[g])]
    assert not unequal, f"weights differ before the first update: {unequal}"
    layout_hooks = in_our_convolution_layout(model, ref.encoder.convnet)  # the checks in one layout (see speed)

    print(
        f"DrQV2 (ours) vs DrQ-v2 reference: batch {args.batch_size}, |A| {args.action_dim}, {args.updates} updates,"
        f" device {args.device}"
    )
    augmentation = check_augmentation(drqv2, device=args.device)
    print(f"augmentation (same images, same RNG state): {augmentation}")
    warmup = check_warmup(drqv2, args)
    print(f"warm-up actions: {warmup}")
    result = run(model, ref, args)
    report(result, args)
    ok = result["checkpoints"]["1"]["ok"] and result["stepwise_ok"] and result["checkpoints"][str(args.updates)]["ok"]
    ok = ok and augmentation["ok"] and warmup["ok"]
    result.update(augmentation=augmentation, warmup=warmup)
    if args.speed_repeats:
        result["speed"] = timing = speed(model, ref, layout_hooks, args)
        print(
            f"speed (interleaved, {args.speed_repeats} repeats, {args.threads} thread(s), fp32): ours"
            f" {timing['ours']:.3f} s, reference {timing['reference']:.3f} s per update (ratio {timing['ratio']:.3f});"
            f" the reference fed our layout {timing['reference_in_our_layout']:.3f} s"
        )
    data: dict[str, Any] = dict(
        command=" ".join(["python", "benchmarks/check_drqv2_reference.py", *sys.argv[1:]]),
        settings={k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        tolerances=dict(tight=TIGHT, drift=DRIFT),
        reference=dict(
            path=str(args.drqv2_path),
            drqv2_py_sha256=sha256(args.drqv2_path / "drqv2.py"),
            utils_py_sha256=sha256(args.drqv2_path / "utils.py"),
        ),
        optimisers=dict(
            ours_critic={k: str(v) for k, v in model.critic.optimizer.defaults.items()},
            ours_actor={k: str(v) for k, v in model.actor.optimizer.defaults.items()},
            reference={k: str(v) for k, v in ref.critic_opt.defaults.items()},
        ),
        result=result,
        ok=ok,
        machine=machine(),
    )
    if device.type == "cuda":
        data["cuda_backends"] = dict(
            device_name=th.cuda.get_device_name(device),
            matmul_allow_tf32=th.backends.cuda.matmul.allow_tf32,
            cudnn_allow_tf32=th.backends.cudnn.allow_tf32,
            cudnn_benchmark=th.backends.cudnn.benchmark,
            cudnn_deterministic=th.backends.cudnn.deterministic,
        )
    path = write_json(args.output, data)
    print(f"{'OK' if ok else 'FAIL'}: wrote {path}")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
