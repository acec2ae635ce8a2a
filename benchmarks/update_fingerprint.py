"""
Fingerprints of the updates: sha256 of every policy weight after 200 env steps (136 gradient steps) of tiny models,
fixed seed, one torch thread. A refactor that must keep an algorithm's update bit for bit keeps its fingerprint;
``--compare`` names the cases that moved and, from the weights kept beside each file (``<stem>.weights.pt``), by how
much (the largest |dw| and its parameter).

    OMP_NUM_THREADS=1 python benchmarks/update_fingerprint.py --out results/update_fingerprints_<name>.json [--only ...]

Recorded (RESULTS.md, issue 21): ``results/update_fingerprints_397bd63.json`` (before the DrQV2 / DrQ cores) and
``results/update_fingerprints_after_cores.json``; the SAC family's are equal, HomomorphicTD3's changed on purpose.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import torch as th

from sb3_hpg import DBC, SACAE, DeepMDP, DrQ, HomomorphicSAC, HomomorphicTD3

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from algo_helpers import make_model
from toy_envs import PointImageEnv


def digest(model) -> str:
    sha = hashlib.sha256()
    for name, value in sorted(model.policy.state_dict().items()):
        sha.update(name.encode())
        sha.update(value.detach().cpu().float().numpy().tobytes())
    return sha.hexdigest()[:16]


def representation(algo_class, pixels: bool):
    env = PointImageEnv(size=16, max_steps=20) if pixels else gym.make("Pendulum-v1")
    policy_kwargs = dict(net_arch=[32, 32], representation_net_arch=[32])
    if pixels:
        policy_kwargs["features_extractor_kwargs"] = dict(features_dim=16)
    return algo_class(
        "CnnPolicy" if pixels else "MlpPolicy",
        env,
        n_steps=3,
        learning_starts=64,
        batch_size=16,
        buffer_size=500,
        policy_kwargs=policy_kwargs,
        seed=0,
    )


CASES: dict[str, Callable] = {
    "hsac_mlp_sep": lambda: make_model(HomomorphicSAC, pixels=False, defaults="paper"),
    "hsac_mlp_push": lambda: make_model(HomomorphicSAC, pixels=False, abstract_policy="pushforward", defaults="paper"),
    "hsac_cnn_sep": lambda: make_model(HomomorphicSAC, pixels=True),
    "htd3_mlp": lambda: make_model(HomomorphicTD3, pixels=False, defaults="paper"),
    "htd3_cnn": lambda: make_model(HomomorphicTD3, pixels=True),
    "dbc_cnn": lambda: representation(DBC, True),
    "deepmdp_mlp": lambda: representation(DeepMDP, False),
    "sacae_cnn": lambda: representation(SACAE, True),
    # the authors' tables (pinned in tests/test_sac_authors.py: CI cannot run the reference check)
    "drq_authors_mlp": lambda: DrQ(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        defaults="authors",
        n_steps=3,
        learning_starts=64,
        batch_size=16,
        buffer_size=500,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=0,
    ),
    "hsac_authors_mlp": lambda: make_model(HomomorphicSAC, pixels=False, defaults="authors", lifting_samples=8),
    "hsac_authors_cnn_aug": lambda: make_model(
        HomomorphicSAC, pixels=True, defaults="authors", augment_images=True, lifting_samples=8
    ),
    "hsac_authors_ablation_mlp": lambda: make_model(
        HomomorphicSAC, pixels=False, defaults="authors", lifting_samples=8, abstract_side=False
    ),
    "htd3_authors_mlp": lambda: make_model(HomomorphicTD3, pixels=False, defaults="authors"),
    "htd3_authors_ablation_mlp": lambda: make_model(
        HomomorphicTD3, pixels=False, defaults="authors", abstract_side=False
    ),
    "htd3_authors_cnn_aug": lambda: make_model(HomomorphicTD3, pixels=True, defaults="authors", augment_images=True),
    # the package's state tables
    "hsac_states_mlp": lambda: make_model(HomomorphicSAC, pixels=False, defaults="states"),
    "htd3_states_mlp": lambda: make_model(HomomorphicTD3, pixels=False, defaults="states"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--only", nargs="+", choices=list(CASES), default=list(CASES))
    parser.add_argument("--compare", type=Path, help="a fingerprint file to compare with")
    args = parser.parse_args()
    th.set_num_threads(1)
    out, weights = {}, {}
    for name in args.only:
        model = CASES[name]()
        model.learn(200)
        out[name] = digest(model)
        weights[name] = {key: value.detach().cpu().float().clone() for key, value in model.policy.state_dict().items()}
        print(name, out[name], flush=True)
    args.out.write_text(json.dumps(out, indent=1))
    th.save(weights, weights_path(args.out))  # for --compare's max |dw| (not committed: a few MB)
    if args.compare:
        reference = json.loads(args.compare.read_text())
        reference_weights = th.load(weights_path(args.compare)) if weights_path(args.compare).exists() else {}
        for name, value in out.items():
            if name not in reference:
                print(f"{name}: not in {args.compare}")
                continue
            line = f"{name}: {'same' if reference[name] == value else 'DIFFERENT'}"
            if reference[name] != value and name in reference_weights:
                worst = max(
                    ((weights[name][key] - ref).abs().max().item(), key) for key, ref in reference_weights[name].items()
                )
                line += f" (max |dw| {worst[0]:.3g} at {worst[1]})"
            print(line)


def weights_path(fingerprints: Path) -> Path:
    """Where the weights behind a fingerprint file are kept (``<stem>.weights.pt`` beside it)."""
    return fingerprints.with_name(fingerprints.stem + ".weights.pt")


if __name__ == "__main__":
    main()
