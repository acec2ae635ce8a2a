"""
The CUDA correctness check (issue 47, item 4): does every algorithm train, save and load on a GPU?

For each of HomomorphicTD3, HomomorphicSAC, DrQV2, DrQ, DBC, DeepMDP and SACAE, on ``DEVICE`` (env var, default
``cuda``; ``--device`` overrides it), once in fp32 and once with ``mixed_precision="bf16"``:

* ``trains``: ``learn(--steps)`` pixel steps (``CnnPolicy``, the tests' tiny sizes: ``tests/algo_helpers.py``
  ``make_model``'s for the DHPG agents, ``tests/test_drq_drqv2.py``'s for DrQ / DrQV2, ``tests/test_baselines.py``'s
  for DBC / DeepMDP / SACAE) on the tests' 16x16 frame-stacked image env (``tests/toy_envs.py`` ``PointImageEnv``;
  ``--env`` takes a gymnasium id instead, e.g. ``DMC-cartpole-swingup-pixels-v0``), with at least one gradient step
  and every policy weight on the device;
* ``losses_finite``: every logged loss of the last ``train()`` call finite;
* ``weights_moved``: the actor's and the critic's weights changed;
* ``load_cpu``: saved on the device, loaded with ``device="cpu"``: the same state-dict keys, every value equal to the
  saved one, and no tensor of the loaded model (policy, attributes, optimiser states) left off the CPU (a bf16 model
  loads with ``custom_objects={"mixed_precision": None}`` where the CPU has no bf16 instructions);
* ``resume_cpu``: the loaded model trains a few steps on the CPU (its optimiser states moved with it), losses finite;
* ``predict_cpu`` (fp32 only): ``predict(obs, deterministic=True)`` of the loaded model on the CPU against the model on
  the device, on 8 observations, max |da| <= 1e-5. On CUDA this comparison runs in strict fp32 (TF32 off); the
  difference under torch's defaults (TF32 convolutions) is reported beside it (``info_tf32_default``), not checked.

bf16 runs only where :func:`sb3_hpg.common.precision.check_mixed_precision` accepts the device (CUDA: compute
capability >= 8.0; CPU: AVX512-BF16 / AMX-BF16 and oneDNN); otherwise its checks are SKIP with the reason printed.

Then ``drqv2_reference``: ``benchmarks/check_drqv2_reference.py --device DEVICE`` (our DrQV2 against the authors'
DrQ-v2, both on the device, in strict fp32: see its docstring) in a subprocess, from the checkout given by
``--drqv2-path`` (default: env ``DRQV2_PATH``, else ``.ref/drqv2`` at the repository root, else ``/work/ref/drqv2``).
On the GPU machine only the working tree travels: ``bash benchmarks/gpu/run_gpu_check.sh prepare`` copies the
checkout's ``drqv2.py`` and ``utils.py`` here into the git-ignored ``.ref/drqv2``, which the run carries
(``carry=[".whl", ".ref"]``; see ``benchmarks/gpu/README.md``). A missing checkout is a FAIL (``--skip-reference``:
SKIP).

One line per check, ``PASS`` / ``FAIL`` / ``SKIP``; writes ``results/gpu_check_<device>.json`` (``--smoke``:
``gpu_check_<device>_smoke.json``, git-ignored) and a copy under ``$OUT`` when it is set; exits 1 on any FAIL.

    DEVICE=cuda python benchmarks/check_cuda.py                   # on the GPU machine (run_gpu_check.sh)
    DEVICE=cpu OMP_NUM_THREADS=1 python benchmarks/check_cuda.py --smoke --drqv2-path /work/ref/drqv2   # here
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
for _path in (BENCHMARKS, ROOT / "tests", ROOT / "envs", ROOT):
    if str(_path) not in sys.path:
        sys.path.append(str(_path))

from common import RESULTS, machine  # noqa: E402

ALGOS = ("HomomorphicTD3", "HomomorphicSAC", "DrQV2", "DrQ", "DBC", "DeepMDP", "SACAE")
PRECISIONS = ("fp32", "bf16")
#: the tests' tiny policies: tests/algo_helpers.py (DHPG), tests/test_drq_drqv2.py, tests/test_baselines.py
POLICY_KWARGS: dict[str, dict[str, Any]] = {
    "dhpg": dict(net_arch=[32, 32], homomorphism_net_arch=[32], abstract_state_dim=8),
    "drq": dict(net_arch=[32, 32]),
    "representation": dict(net_arch=[32, 32], representation_net_arch=[16]),
}
FAMILY = dict(
    HomomorphicTD3="dhpg", HomomorphicSAC="dhpg", DrQV2="drq", DrQ="drq", DBC="representation",
    DeepMDP="representation", SACAE="representation",
)  # fmt: skip
#: the tests' replay and step settings per family (tests' batch 8 / buffer 300 for the representation baselines)
ALGO_KWARGS: dict[str, dict[str, Any]] = {
    "dhpg": dict(n_steps=3, batch_size=16, buffer_size=500),
    "drq": dict(n_steps=3, batch_size=16, buffer_size=500),
    "representation": dict(batch_size=8, buffer_size=300),
}
PREDICT_ATOL = 1e-5
#: the reference check's sizes: its defaults on a GPU; tiny for a CPU smoke run
REFERENCE_SIZES = dict(
    full=["--updates", "10", "--speed-repeats", "10"],
    smoke=["--batch-size", "16", "--hidden-dim", "64", "--updates", "2", "--speed-repeats", "0"],
)


# ------------------------------------------------------------------------------------------------------ helpers
def check(name: str, status: str, detail: str = "", **data: Any) -> dict[str, Any]:
    return dict(check=name, status=status, detail=detail, **data)


def passed(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def make_env(env_id: str) -> Any:
    if env_id == "toy":
        from toy_envs import PointImageEnv

        return PointImageEnv(size=16, max_steps=20)
    import gymnasium as gym

    import hpg_envs  # noqa: F401  (registers the DMC-* ids)

    return gym.make(env_id)


def make_algo(name: str, env: Any, device: str, precision: str, learning_starts: int, seed: int = 0) -> Any:
    """One algorithm at the tests' tiny sizes (``CnnPolicy``, features_dim 16) on ``device``."""
    import sb3_hpg

    family = FAMILY[name]
    policy_kwargs = dict(POLICY_KWARGS[family], features_extractor_kwargs=dict(features_dim=16))
    return getattr(sb3_hpg, name)(
        "CnnPolicy",
        env,
        learning_starts=learning_starts,
        policy_kwargs=policy_kwargs,
        mixed_precision=None if precision == "fp32" else precision,
        device=device,
        seed=seed,
        **ALGO_KWARGS[family],
    )


def bf16_unsupported(device: str) -> str | None:
    """Why ``mixed_precision="bf16"`` is refused on ``device`` (None: supported)."""
    from sb3_hpg.common.precision import check_mixed_precision

    try:
        check_mixed_precision("bf16", th.device(device))
    except ValueError as error:
        return str(error)
    return None


def online_parameters(model: Any) -> dict[str, list[th.Tensor]]:
    return {part: [p.detach().clone() for p in getattr(model, part).parameters()] for part in ("actor", "critic")}


def finite_losses(model: Any) -> tuple[bool, dict[str, float]]:
    logs = getattr(model, "last_train_logs", {}) or {}
    losses = {key: float(value) for key, value in logs.items() if "loss" in key}
    return bool(losses) and all(math.isfinite(v) for v in losses.values()), losses


def tensors_off_cpu(model: Any) -> list[str]:
    """Names of the tensors of ``model`` (policy state, tensor attributes, optimiser states) not on the CPU."""
    found = [f"policy.{k}" for k, v in model.policy.state_dict().items() if v.device.type != "cpu"]
    found += [key for key, value in vars(model).items() if _off_cpu(value)]
    optimizers = {f"{key}.state": v for key, v in vars(model).items() if isinstance(v, th.optim.Optimizer)}
    for module_name, module in model.policy.named_modules():
        optimizer = getattr(module, "optimizer", None)
        if isinstance(optimizer, th.optim.Optimizer):
            optimizers[f"policy.{module_name or 'policy'}.optimizer.state"] = optimizer
    for key, optimizer in optimizers.items():
        if any(_off_cpu(t) for state in optimizer.state.values() for t in state.values()):
            found.append(key)
    return sorted(set(found))


def _off_cpu(value: Any) -> bool:
    return isinstance(value, th.Tensor) and value.device.type != "cpu"


def observations(env_id: str, n: int = 8, seed: int = 123) -> np.ndarray:
    """``n`` observations of the env along a random walk (a batch for ``predict``)."""
    env = make_env(env_id)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    batch = []
    for _ in range(n):
        batch.append(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    return np.stack(batch)


@contextlib.contextmanager
def strict_fp32(device: str, strict: bool = True) -> Iterator[None]:
    """
    On CUDA with ``strict``, TF32 off for matmuls and convolutions inside; otherwise (and off CUDA) nothing changed:
    torch's defaults, which this script sets nowhere else (TF32 convolutions, fp32 matmuls).
    """
    if th.device(device).type != "cuda" or not strict:
        yield
        return
    saved = th.backends.cuda.matmul.allow_tf32, th.backends.cudnn.allow_tf32
    th.backends.cuda.matmul.allow_tf32 = th.backends.cudnn.allow_tf32 = False
    try:
        yield
    finally:
        th.backends.cuda.matmul.allow_tf32, th.backends.cudnn.allow_tf32 = saved


# ----------------------------------------------------------------------------------------------- one algorithm
def check_algorithm(
    name: str,
    device: str | None = None,
    precision: str = "fp32",
    steps: int = 300,
    learning_starts: int = 100,
    env_id: str = "toy",
    workdir: Path | None = None,
    resume_steps: int = 10,
) -> list[dict[str, Any]]:
    """
    The checks of one algorithm in one precision on ``device`` (see the module docstring): a list of
    ``dict(check, status, detail, ...)`` with status PASS, FAIL or SKIP, each named ``<algo> <precision> <check>``.
    ``device``: default env ``DEVICE``, else ``cuda``.
    """
    device = device or os.environ.get("DEVICE", "cuda")
    label = f"{name} {precision}"
    if precision == "bf16":
        reason = bf16_unsupported(device)
        if reason is not None:
            return [check(f"{label} all", "SKIP", f"bf16 unsupported on {device}: {reason}")]
    import sb3_hpg

    algo_class = getattr(sb3_hpg, name)
    out: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    try:
        model = make_algo(name, make_env(env_id), device, precision, learning_starts)
        before = online_parameters(model)
        model.learn(steps)
    except Exception as error:  # a crash is this check's answer
        return [check(f"{label} trains", "FAIL", f"{type(error).__name__}: {error}")]
    seconds = time.perf_counter() - t0
    off_device = [k for k, v in model.policy.state_dict().items() if v.device.type != th.device(device).type]
    updates = int(getattr(model, "_n_updates", 0))
    ok = updates > 0 and not off_device
    detail = f"{steps} steps, {updates} gradient steps, {seconds:.1f} s" + (
        f"; off {device}: {off_device}" * bool(off_device)
    )
    out.append(check(f"{label} trains", passed(ok), detail, seconds=seconds, gradient_steps=updates))
    ok, losses = finite_losses(model)
    out.append(
        check(f"{label} losses_finite", passed(ok), ", ".join(f"{k}={v:.4g}" for k, v in losses.items()), losses=losses)
    )
    after = online_parameters(model)
    moved = {part: sum(not th.equal(b, a) for b, a in zip(before[part], after[part], strict=True)) for part in before}
    totals = {part: len(before[part]) for part in before}
    ok = all(moved[part] > 0 for part in moved)
    out.append(
        check(
            f"{label} weights_moved",
            passed(ok),
            ", ".join(f"{part} {moved[part]}/{totals[part]} tensors changed" for part in moved),
            moved=moved,
            totals=totals,
        )
    )

    with contextlib.ExitStack() as stack:
        folder = workdir or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        path = Path(folder) / f"{name}_{precision}_{th.device(device).type}.zip"
        try:
            model.save(path)
            custom_objects = {}
            if precision == "bf16" and bf16_unsupported("cpu") is not None:
                custom_objects = {"mixed_precision": None}
            loaded = algo_class.load(path, env=make_env(env_id), device="cpu", custom_objects=custom_objects)
        except Exception as error:
            out.append(check(f"{label} load_cpu", "FAIL", f"{type(error).__name__}: {error}"))
            return out
    saved = {k: v.detach().cpu() for k, v in model.policy.state_dict().items()}
    restored = loaded.policy.state_dict()
    unequal = sorted(k for k in saved if k not in restored or not th.equal(saved[k], restored[k].cpu()))
    missing = sorted(set(restored) ^ set(saved))
    off_cpu = tensors_off_cpu(loaded)
    ok = not unequal and not missing and not off_cpu and loaded.device.type == "cpu"
    detail = (
        f"{len(saved)} tensors equal, on cpu" if ok else f"unequal {unequal}, key mismatch {missing}, off cpu {off_cpu}"
    )
    if custom_objects:
        detail += " (loaded in fp32: this CPU has no bf16)"
    out.append(check(f"{label} load_cpu", passed(ok), detail, unequal=unequal, off_cpu=off_cpu))

    obs = observations(env_id)
    with strict_fp32(device):
        on_device, _ = model.predict(obs, deterministic=True)
    on_cpu, _ = loaded.predict(obs, deterministic=True)
    diff = float(np.max(np.abs(on_device - on_cpu)))
    extra: dict[str, Any] = dict(max_abs=diff)
    if th.device(device).type == "cuda":
        with strict_fp32(device, strict=False):
            default, _ = model.predict(obs, deterministic=True)
        extra["info_tf32_default"] = float(np.max(np.abs(default - on_cpu)))
    if precision == "fp32":
        detail = f"max |a_{device} - a_cpu| = {diff:.2e} (<= {PREDICT_ATOL:g}) on {len(obs)} observations"
        if "info_tf32_default" in extra:
            detail += f"; under torch's TF32 defaults {extra['info_tf32_default']:.2e} (info)"
        out.append(check(f"{label} predict_cpu", passed(diff <= PREDICT_ATOL), detail, **extra))
    else:  # the bf16 model's predict against its fp32-loaded copy: reported, not checked
        out.append(
            check(f"{label} predict_cpu", "SKIP", f"checked in fp32 only; max |da| = {diff:.2e} (info)", **extra)
        )

    try:  # after predict: this trains the loaded copy (a fresh buffer: warm-up first)
        updates_before = int(loaded._n_updates)
        loaded.learn(loaded.learning_starts + resume_steps)
        ok, losses = finite_losses(loaded)
        updates = int(loaded._n_updates) - updates_before
        out.append(
            check(
                f"{label} resume_cpu",
                passed(ok and updates > 0),
                f"{updates} gradient steps on cpu, losses finite: {ok}",
            )
        )
    except Exception as error:
        out.append(check(f"{label} resume_cpu", "FAIL", f"{type(error).__name__}: {error}"))
    return out


# ------------------------------------------------------------------------------------------- the reference check
def find_drqv2_checkout(path: str | None) -> Path | None:
    candidates = [path] if path else [os.environ.get("DRQV2_PATH"), str(ROOT / ".ref" / "drqv2"), "/work/ref/drqv2"]
    for candidate in candidates:
        if candidate and (Path(candidate) / "drqv2.py").is_file():
            return Path(candidate).resolve()
    return None


def check_drqv2_reference(device: str, path: Path | None, size: str, output: str, timeout: float) -> dict[str, Any]:
    """``check_drqv2_reference.py --device device`` in a subprocess: its exit status and JSON's ``ok``."""
    name = "DrQV2 drqv2_reference"
    if path is None:
        return check(
            name, "FAIL", "no DrQ-v2 checkout: --drqv2-path, DRQV2_PATH or .ref/drqv2 (run_gpu_check.sh prepare)"
        )
    command = [
        sys.executable, str(BENCHMARKS / "check_drqv2_reference.py"), "--drqv2-path", str(path), "--device", device,
        "--output", output, *REFERENCE_SIZES[size],
    ]  # fmt: skip
    result_path = RESULTS / output
    result_path.unlink(missing_ok=True)  # a stale file never answers for this run
    t0 = time.perf_counter()
    try:
        run = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return check(name, "FAIL", f"timed out after {timeout:.0f} s", command=" ".join(command))
    seconds = time.perf_counter() - t0
    ok_json = json.loads(result_path.read_text()).get("ok") if result_path.is_file() else None
    lines = [line for line in (run.stdout + run.stderr).strip().splitlines() if line.strip()]
    ok = run.returncode == 0 and ok_json is True
    detail = f"exit {run.returncode}, {seconds:.0f} s, json ok={ok_json}: {lines[-1] if lines else ''}"
    return check(name, passed(ok), detail, command=" ".join(command), output=str(result_path), tail=lines[-40:])


# ------------------------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default=os.environ.get("DEVICE", "cuda"), help="default: env DEVICE, else cuda")
    parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    parser.add_argument("--precisions", nargs="+", default=list(PRECISIONS), choices=PRECISIONS)
    parser.add_argument("--steps", type=int, default=300, help="environment steps of learn() per algorithm")
    parser.add_argument("--learning-starts", type=int, default=100)
    parser.add_argument("--env", default="toy", help="toy (16x16 PointImageEnv of the tests) or a gymnasium id")
    parser.add_argument("--smoke", action="store_true", help="tiny reference check, *_smoke.json result names")
    parser.add_argument("--drqv2-path", default=None, help="DrQ-v2 checkout (default: DRQV2_PATH, .ref/drqv2, ...)")
    parser.add_argument("--skip-reference", action="store_true", help="no DrQ-v2 reference check (SKIP)")
    parser.add_argument("--reference-timeout", type=float, default=240.0, help="seconds for the reference check")
    args = parser.parse_args(argv)

    device = th.device(args.device)
    if device.type == "cpu":
        th.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    tag = device.type + ("_smoke" if args.smoke else "")
    print(f"check_cuda: device {args.device}, torch {th.__version__}, {machine()['cuda'] or 'no cuda'}", flush=True)
    checks: list[dict[str, Any]] = []
    command = " ".join(["python", "benchmarks/check_cuda.py", *(argv if argv is not None else sys.argv[1:])])
    path = RESULTS / f"gpu_check_{tag}.json"
    out = Path(os.environ["OUT"]) if os.environ.get("OUT") else None
    copy_out = out is not None and out.is_dir() and out.resolve() != RESULTS.resolve()

    def save(done: bool) -> dict[str, int]:
        """The JSON so far (after every algorithm: a run stopped at its time limit keeps what it checked)."""
        counts = {status: sum(row["status"] == status for row in checks) for status in ("PASS", "FAIL", "SKIP")}
        data = dict(
            command=command,
            settings=vars(args),
            finished=done,
            counts=counts,
            ok=done and counts["FAIL"] == 0 and counts["PASS"] > 0,
            checks=checks,
            machine=machine(),
        )
        RESULTS.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2, default=str))
        if copy_out:
            shutil.copy(path, out / path.name)
        return counts

    def report(new: list[dict[str, Any]]) -> None:
        for row in new:
            print(f"{row['status']} {row['check']}: {row['detail']}", flush=True)
        checks.extend(new)
        save(done=False)

    if device.type == "cuda" and not th.cuda.is_available():
        report([check("cuda available", "FAIL", f"torch {th.__version__}: th.cuda.is_available() is False")])
    else:
        for name in args.algos:
            for precision in args.precisions:
                report(check_algorithm(name, args.device, precision, args.steps, args.learning_starts, args.env))
        if args.skip_reference:
            report([check("DrQV2 drqv2_reference", "SKIP", "--skip-reference")])
        else:
            size = "smoke" if args.smoke else "full"
            output = f"drqv2_reference_{tag}.json"
            drqv2 = find_drqv2_checkout(args.drqv2_path)
            report([check_drqv2_reference(args.device, drqv2, size, output, args.reference_timeout)])
            if copy_out and (RESULTS / output).is_file():
                shutil.copy(RESULTS / output, out / output)

    counts = save(done=True)
    ok = counts["FAIL"] == 0 and counts["PASS"] > 0
    written = [path] + ([out / path.name] if copy_out else [])
    summary = f"{counts['PASS']} passed, {counts['FAIL']} failed, {counts['SKIP']} skipped"
    print(f"{'PASS' if ok else 'FAIL'} all ({summary}): wrote {', '.join(map(str, written))}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
