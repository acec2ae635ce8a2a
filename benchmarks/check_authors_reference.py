"""
Our ``defaults="authors"`` models against the DHPG authors' agents as released, update for update: the authors'
agent imported from a checkout (not a dependency, not copied), ours with the same weights (copied into theirs), the
same batches and the same random draws (``torch.manual_seed`` before each update on both sides; augmentation shifts
and the lax bisimulation permutation included), each of ``--updates`` (10) updates compared from the same state
(the reference put into our exact state before each update: weights, targets, the target actor, Adam moments and
step counts, the temperature) at tight tolerances (``authors_reference_common.TIGHT``); pixels (9x84x84) and
states, |A| = 1 and |A| > 1. Pixel checks run both sides' convolutions in one memory layout
(``authors_reference_common.in_our_convolution_layout``). Then (``--speed``) seconds per update, ours against the
reference as published, in turn in this process with the same threads, fp32 and bf16 (where the CPU has it):
``--speed-repeats`` timed updates per pixel pair, at least ``--state-speed-repeats`` (300) per state pair, each
figure the median of two-update means (``authors_reference_common.seconds_per_update``: the delayed actor).

Beside the stepwise updates (``authors_reference_common``'s docstring has the details): the reference runs at their
training's step numbering (update k is their step 2000 + k - 1: their actor, temperature and targets step at the first
update); a free-running comparison per state case (``--free-updates`` (20) updates with no re-sync: per parameter,
ours' median |dw| from the reference within ``FREE["factor"]`` (10) times the reference's drift from rounding-only
copies of itself, fused Adam and one-ulp perturbations, max |dw| reported beside it, and the criterion must flag a
copy with a 1% larger learning rate);
terminal cases (states, 25% of the rows terminal: ours does not bootstrap there, theirs is fed discount 0 there, as
their ``r + discount V`` would with dm_env's discount at a termination; their wrapper stores 1 instead, noted beside
each case; what the two sides' homomorphism losses treat differently at terminal rows by design is reported, not
gated); the two sides' initialisations (the SAC family: orthogonal layers, each actor's mean and log-SD rows
mutually orthogonal).

    git clone https://github.com/sahandrez/homomorphic_policy_gradient /work/ref/hpg   # checked at bf24c87
    OMP_NUM_THREADS=1 python benchmarks/check_authors_reference.py --hpg-path /work/ref/hpg [--algo hpg_sac drq]

Each algorithm is a module ``benchmarks/authors_reference_<module>.py`` with ``ALGOS`` (``--algo`` name -> a function
of the arguments returning its ``Case`` list) and optionally ``SPEED`` (see ``authors_reference_sac.py``);
``MODULES`` below says which module holds which algorithm; a module's ``FREE_RUNNING`` (``--algo`` name -> a function
of the arguments returning free-running results, ``authors_reference_common.free_running``) is run after its cases.
Writes ``results/authors_reference.json`` (or
``--output``) and prints a RESULTS table; exits 1 if any check is beyond its tolerance (or a requested algorithm's
module is missing).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from typing import Any

import torch as th
from authors_reference_common import FREE, TIGHT, file_sha256, run_case, time_interleaved
from common import machine, write_json

#: --algo name -> the module (benchmarks/authors_reference_<module>.py) that defines it in its ALGOS
MODULES: dict[str, str] = {
    "hpg_td3": "authors_reference_hpg_td3",
    "hpg_sac": "authors_reference_sac",
    "drq": "authors_reference_sac",
    "dbc": "authors_reference_dbc",
    "deepmdp": "authors_reference_deepmdp",
    "sac_ae": "authors_reference_sac_ae",
}


def algo_module(algo: str) -> Any | None:
    try:
        module = importlib.import_module(MODULES[algo])
    except ModuleNotFoundError as error:
        if error.name == MODULES[algo]:
            return None
        raise
    if algo in getattr(module, "ALGOS", {}) or callable(getattr(module, "run", None)):
        return module
    return None


def run_standalone(module: Any, algo: str, args: argparse.Namespace) -> dict[str, Any]:
    """
    An algorithm whose module runs its own comparison (``run(args)``, the form of ``authors_reference_hpg_td3.py``
    and ``authors_reference_{dbc,deepmdp,sac_ae}.py``: the same method, its own result layout): called with this
    script's settings; its result is kept whole under ``standalone``.
    """
    settings = argparse.Namespace(
        hpg_path=str(args.hpg_path),
        updates=args.updates,
        free_updates=args.free_updates,
        pixel_batch_size=args.pixel_batch_size,
        time_batch_size=args.pixel_batch_size,
        time_repeats=args.speed_repeats if args.speed else 0,
        state_time_repeats=args.state_speed_repeats,
    )
    runner = module.run_algo if hasattr(module, "run_algo") else None
    result = runner(algo, settings) if runner is not None and algo not in ("hpg_td3",) else module.run(settings)
    return dict(algo=algo, module=module.__name__, ok=bool(result.get("ok")), result=result)


def speed(module: Any, algo: str, args: argparse.Namespace) -> list[dict[str, Any]]:
    """Seconds per update of ours and of the reference, interleaved, fp32 and (where supported) bf16."""
    from sb3_hpg.common.precision import check_mixed_precision

    rows = []
    builder = getattr(module, "SPEED", {}).get(algo)
    if builder is None:
        return rows
    for pixels in args.observations:
        for action_dim in args.action_dims:
            for precision in ("fp32", "bf16"):
                mp = None if precision == "fp32" else "bf16"
                if mp is not None:
                    try:
                        check_mixed_precision(mp, th.device("cpu"))
                    except (ValueError, RuntimeError) as error:
                        rows.append(
                            dict(
                                algo=algo, pixels=pixels, action_dim=action_dim, precision=precision, skipped=str(error)
                            )
                        )
                        continue
                case = builder(args, pixels, action_dim, mp)
                batch = next(iter(case.batches()))
                counter = {"ours": 0, "reference": 0}

                def ours(case: Any = case, batch: Any = batch, counter: dict = counter) -> None:
                    counter["ours"] += 1
                    case.ours_update(batch, counter["ours"])

                def reference(case: Any = case, batch: Any = batch, counter: dict = counter, mp: Any = mp) -> None:
                    counter["reference"] += 1
                    if mp is None:
                        case.reference_update(batch, counter["reference"])
                    else:
                        with th.autocast("cpu", dtype=th.bfloat16):
                            case.reference_update(batch, counter["reference"])

                repeats = args.speed_repeats if pixels else max(args.speed_repeats, args.state_speed_repeats)
                timing = time_interleaved(ours, reference, repeats=repeats)
                row = dict(algo=algo, pixels=pixels, action_dim=action_dim, precision=precision, **timing)
                print(
                    f"  speed {algo} {'pixels' if pixels else 'states'} |A|={action_dim} {precision}:"
                    f" ours {timing['ours'] * 1e3:.1f} ms, reference {timing['reference'] * 1e3:.1f} ms,"
                    f" ratio {timing['ratio']:.2f}",
                    flush=True,
                )
                rows.append(row)
    return rows


def print_table(
    results: list[dict[str, Any]], speeds: list[dict[str, Any]], free: list[dict[str, Any]] | None = None
) -> None:
    print(
        "\n| case | updates | result | worst elementwise / tol | worst weight-change rel. diff | losses compared | worst loss rel. diff |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in results:
        print(
            f"| {r['name']} | {len(r['steps'])} | {'OK' if r['ok'] else 'FAIL'} | {r['worst_tol_ratio']:.2e} |"
            f" {r['worst_update_rel']:.2e} | {r['n_losses_compared']} | {r['worst_loss_rel']:.1e} |"
        )
    if free:
        print(
            "\n| free running | updates | result | ours max \\|dw\\| | fused Adam copy max | largest copy max |"
            " worst per-parameter median / copies' (gated, <= 10) | lr x1.01 copy: worst median ratio |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for f in free:
            v, b = f["verdict"], f["rounding_baselines"]
            print(
                f"| {f['name']} | {f['updates']} | {'OK' if f['ok'] else 'FAIL'} | {f['ours']['max_abs']:.2e} |"
                f" {b['fused_adam']['max_abs']:.2e} | {v['baseline_max_abs']:.2e} | {v['worst_median_ratio']:.2g}"
                f" ({v['worst_median_parameter']}) | {v['mismatch_worst_median_ratio']:.3g} |"
            )
    if speeds:
        print("\n| algo | obs | \\|A\\| | precision | ours (ms) | reference (ms) | ours / reference |")
        print("|---|---|---|---|---|---|---|")
        for s in speeds:
            obs = "pixels" if s["pixels"] else "states"
            if "skipped" in s:
                print(f"| {s['algo']} | {obs} | {s['action_dim']} | {s['precision']} | skipped: {s['skipped']} | | |")
                continue
            print(
                f"| {s['algo']} | {obs} | {s['action_dim']} | {s['precision']} | {s['ours'] * 1e3:.1f} |"
                f" {s['reference'] * 1e3:.1f} | {s['ratio']:.2f} |"
            )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--hpg-path", type=Path, required=True, help="checkout of the authors' code")
    parser.add_argument("--algo", nargs="+", choices=list(MODULES), default=list(MODULES))
    parser.add_argument("--updates", type=int, default=10)
    parser.add_argument(
        "--free-updates",
        type=int,
        default=int(FREE["updates"]),
        help="updates of the free-running comparison (states; 0: none)",
    )
    parser.add_argument("--batch-size", type=int, default=256, help="batch of the state cases")
    parser.add_argument("--pixel-batch-size", type=int, default=256, help="batch of the pixel cases")
    parser.add_argument("--obs-dim", type=int, default=17, help="state dimension of the state cases")
    parser.add_argument("--action-dims", type=int, nargs="+", default=[1, 6])
    parser.add_argument("--observations", nargs="+", choices=["states", "pixels"], default=["states", "pixels"])
    parser.add_argument("--batch-seed", type=int, default=0)
    parser.add_argument(
        "--noise-seed", type=int, default=1000, help="torch.manual_seed(noise_seed + k) before update k"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--speed", action="store_true", help="also time the updates (interleaved, fp32 and bf16)")
    parser.add_argument("--speed-repeats", type=int, default=10)
    parser.add_argument(
        "--state-speed-repeats",
        type=int,
        default=300,
        help="timed updates of the state cases at least (a state update takes milliseconds: few repeats are noise)",
    )
    parser.add_argument("--output", default="authors_reference.json", help="file name under benchmarks/results")
    args = parser.parse_args()
    if args.updates < 1:
        parser.error("--updates must be >= 1")
    args.hpg_path = args.hpg_path.resolve()
    args.observations = [o == "pixels" for o in args.observations]
    th.set_num_threads(args.threads)

    results: list[dict[str, Any]] = []
    speeds: list[dict[str, Any]] = []
    missing: list[str] = []
    standalone: list[dict[str, Any]] = []
    free: list[dict[str, Any]] = []
    explicit = "--algo" in sys.argv
    for algo in args.algo:
        module = algo_module(algo)
        if module is None:
            missing.append(algo)
            print(f"{algo}: no module benchmarks/{MODULES[algo]}.py defining it (not checked)", flush=True)
            continue
        print(f"{algo}: {args.updates} updates per case, each from the same state", flush=True)
        if algo not in getattr(module, "ALGOS", {}):
            standalone.append(run_standalone(module, algo, args))
            print(f"{algo}: {'OK' if standalone[-1]['ok'] else 'FAIL'}", flush=True)
            continue
        for case in module.ALGOS[algo](args):
            results.append(run_case(case, args.noise_seed))
        free_runner = getattr(module, "FREE_RUNNING", {}).get(algo)
        if free_runner is not None and args.free_updates > 0:
            print(f"{algo}: {args.free_updates} free-running updates per state case, no re-sync", flush=True)
            free.extend(free_runner(args))
        if args.speed:
            speeds.extend(speed(module, algo, args))
    print_table(results, speeds, free + [f for one in standalone for f in one["result"].get("free_running", [])])
    ok = (
        all(r["ok"] for r in results)
        and all(r["ok"] for r in standalone)
        and all(f["ok"] for f in free)
        and not (explicit and missing)
    )
    data = dict(
        command=" ".join(["python", "benchmarks/check_authors_reference.py", *sys.argv[1:]]),
        settings={k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        tolerances=dict(tight=TIGHT, free_running=FREE),
        reference=dict(
            path=str(args.hpg_path),
            files={
                name: file_sha256(args.hpg_path / name)
                for name in (
                    "agents/sac.py",
                    "agents/stochastic_hpg.py",
                    "models/core.py",
                    "models/transition_model.py",
                    "models/cnn.py",
                    "utils/utils.py",
                )
                if (args.hpg_path / name).is_file()
            },
        ),
        results=results,
        standalone=standalone,
        free_running=free,
        speed=speeds,
        not_checked=missing,
        ok=ok,
        machine=machine(),
    )
    path = write_json(args.output, data)
    print(f"{'OK' if ok else 'FAIL'}: wrote {path}")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
