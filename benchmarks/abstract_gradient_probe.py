"""
What the abstract side's gradient on the acting policy is made of, in trained DHPG models (state observations).

The training logs record ``train/actor_grad_cosine``: the cosine, over the acting policy's parameters, between the
gradient of the abstract side's loss (HomomorphicSAC: the lifting loss, or ``-Q_bar(f(s), g(s, a))`` with the
pushforward; HomomorphicTD3: the HPG loss) and that of the model-free actor loss. For SAC that loss is
``alpha log pi(a|s) - Q(s, a)``, so a negative cosine may come from the entropy term rather than from Q. This script
loads the final models of finished runs, collects states with each model's own policy (its replay buffer is not
saved), and splits the comparison:

- ``cos_logged``: the logged cosine, recomputed (abstract side vs the whole actor loss);
- ``cos_q``: the abstract side vs ``-Q(s, a)`` alone (the same reparameterised actions);
- ``cos_entropy``: the abstract side vs the entropy term ``alpha log pi(a|s)`` (SAC only);
- ``entropy_to_q``: ||grad of the entropy term|| / ||grad of -Q|| (SAC only);
- ``cos_mean_part``, ``cos_sd_part``: the lifting loss's mean-matching and SD-matching terms, each against
  ``-Q(s, a)`` (``"separate"`` only);
- ``action_cos``: per state, the cosine between grad_a Q(s, a) and grad_a Q_bar(f(s), g(s, a)) at the policy's actions
  (the sign agreement of the two derivatives when the action is 1-d): whether Q_bar through (f, g) orders actions as
  Q does, which value equivalence alone does not say;
- ``twin_action_cos``: the same cosine between the twin critics Q_1 and Q_2 (the reference: two critics fitted to
  the same data);
- ``value_gap``: mean |Q(s, a) - Q_bar(f(s), g(s, a))| at those actions.

A cosine is NaN where a gradient is zero (a policy saturated at the action bounds: tanh passes no gradient); the table
gives mean [min, max] over the models where it is defined, with their count in brackets when some are not.

    python benchmarks/abstract_gradient_probe.py --env DMC-cartpole-swingup-v0 \\
        --runs hpg_sac=runs/dmc_states_evidence/hpg_sac_sep_w1_grad hpg_td3=runs/dmc_states_evidence/hpg_td3_grad \\
        --out results/abstract_gradient_probe_cartpole

Writes ``<out>.json`` and ``<out>.md`` (per model and mean [min, max] over the seeds of each arm).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from common import machine
from symmetry_error import algorithm_class, split_name

from sb3_hpg.common.homomorphism import gradient_norm_ratio

MEASURES = (
    "cos_logged",
    "cos_q",
    "cos_entropy",
    "entropy_to_q",
    "cos_mean_part",
    "cos_sd_part",
    "action_cos",
    "twin_action_cos",
    "value_gap",
)


def collect_states(model: Any, env_id: str, steps: int, seed: int) -> None:
    """Fill the model's (fresh) replay buffer with ``steps`` transitions of its own policy, training nothing."""
    import hpg_envs  # noqa: F401  (registers the envs)

    env = gym.make(env_id)
    model.set_env(env)
    model.set_random_seed(seed)
    # the policy's own actions from the first step (SB3 samples uniformly before learning_starts), and no update
    model.learning_starts, model.gradient_steps = 0, 0
    model.tensorboard_log, model.verbose = None, 0  # write nothing into the run folder
    # the step count goes on from the end of training, so noise schedules stand at their end values
    model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)


def _cosine(loss: th.Tensor, reference: th.Tensor, parameters: list[th.nn.Parameter]) -> float:
    """Cosine of the two losses' gradients on ``parameters``; NaN where either gradient is zero (a saturated policy)."""
    ratio, cosine = gradient_norm_ratio(loss, reference, parameters)
    reverse, _ = gradient_norm_ratio(reference, loss, parameters)
    return cosine if ratio > 0 and reverse > 0 else float("nan")


def _min_q(critic_values: tuple[th.Tensor, ...]) -> th.Tensor:
    return th.cat(critic_values, dim=1).min(dim=1, keepdim=True)[0]


def _mean_cosine(first: th.Tensor, second: th.Tensor) -> float:
    """Mean per-row cosine of two (batch, |A|) gradients, over the rows where neither is zero (saturated actions)."""
    cosine = th.nn.functional.cosine_similarity(first, second, dim=1, eps=1e-12)
    defined = (first.norm(dim=1) > 0) & (second.norm(dim=1) > 0)
    return float(cosine[defined].mean()) if defined.any() else float("nan")


def action_agreement(model: Any, states: th.Tensor, actions: th.Tensor) -> tuple[float, float, float]:
    """
    Mean per-state cosine of grad_a Q(s, a) and grad_a Q_bar(f(s), g(s, a)) (the minima over the twins), the same
    between the twin critics Q_1 and Q_2 (the reference: how well two critics trained on the same data agree), and
    mean |Q - Q_bar|.
    """
    actions = actions.detach().clone().requires_grad_(True)
    twins = model.policy.q_values(model.critic, states, actions)
    q = _min_q(twins)
    with th.no_grad():
        abstract_states = model.homomorphism.encode_state(states)
    abstract_q = _min_q(model.abstract_critic(abstract_states, model.homomorphism.encode_action(states, actions)))
    (grad_q,) = th.autograd.grad(q.sum(), actions, retain_graph=True)
    (grad_abstract,) = th.autograd.grad(abstract_q.sum(), actions)
    twin_cosine = float("nan")
    if len(twins) >= 2:
        (grad_first,) = th.autograd.grad(twins[0].sum(), actions, retain_graph=True)
        (grad_second,) = th.autograd.grad(twins[1].sum(), actions)
        twin_cosine = _mean_cosine(grad_first, grad_second)
    gap = float((q - abstract_q).detach().abs().mean())
    return _mean_cosine(grad_q, grad_abstract), twin_cosine, gap


def sac_separate_parts(model: Any, losses: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
    """The weighted lifting loss's mean-matching and SD-matching terms (fresh samples of both policies)."""
    states = losses["_states"]
    with th.no_grad():
        abstract_states = model.homomorphism.encode_state(states)
    mean_error, sd_error, _ = model._lifting_loss_terms(states, losses["_actor_features"], abstract_states)
    return model.lifting_coef * mean_error.sum(dim=1).mean(), model.lifting_coef * sd_error.sum(dim=1).mean()


def probe(model: Any, batch_size: int, batches: int) -> dict[str, float]:
    """The measures of :data:`MEASURES` on ``batches`` batches of the model's buffer (mean over batches)."""
    from sb3_hpg import HomomorphicSAC

    model.policy.set_training_mode(False)
    parameters = model.policy.actor_parameters()
    values: dict[str, list[float]] = {key: [] for key in MEASURES}
    for _ in range(batches):
        batch = model._sample_encoded_batch(batch_size)
        losses = model._actor_losses(batch)
        if isinstance(model, HomomorphicSAC):
            entropy_term = losses["_entropy_term"]
            q_part = losses["actor_loss"] - entropy_term
            if model.abstract_actor is None:
                abstract = losses["hpg_loss"]
            else:
                abstract = model.lifting_coef * losses["lifting_loss"]
                mean_part, sd_part = sac_separate_parts(model, losses)
                values["cos_mean_part"].append(_cosine(mean_part, q_part, parameters))
                values["cos_sd_part"].append(_cosine(sd_part, q_part, parameters))
            values["cos_entropy"].append(_cosine(abstract, entropy_term, parameters))
            q_to_entropy = gradient_norm_ratio(q_part, entropy_term, parameters)[0]
            entropy_to_q = gradient_norm_ratio(entropy_term, q_part, parameters)[0]
            values["entropy_to_q"].append(entropy_to_q if q_to_entropy > 0 else float("nan"))
        else:
            q_part = losses["actor_loss"]
            abstract = losses["hpg_loss"]
        values["cos_logged"].append(_cosine(abstract, losses["actor_loss"], parameters))
        values["cos_q"].append(_cosine(abstract, q_part, parameters))
        cosine, twin_cosine, gap = action_agreement(model, losses["_states"], losses["_actions"])
        values["action_cos"].append(cosine)
        values["twin_action_cos"].append(twin_cosine)
        values["value_gap"].append(gap)
    return {key: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan") for key, v in values.items()}


def final_models(folder: Path, env_id: str) -> list[Path]:
    """The final model zips of the finished runs of one arm."""
    return sorted(p / f"{env_id}.zip" for p in folder.glob(f"{env_id}_*") if (p / "suite_done.json").is_file())


def summary_table(rows: list[dict[str, Any]]) -> str:
    """Mean [min, max] over the seeds of every measure, by arm."""
    lines = [
        "| arm | models | " + " | ".join(MEASURES) + " |",
        "|---|---:|" + "---:|" * len(MEASURES),
    ]
    for arm in dict.fromkeys(row["arm"] for row in rows):
        measures = [row["measures"] for row in rows if row["arm"] == arm]
        cells = []
        for key in MEASURES:
            column = np.array([m[key] for m in measures], dtype=float)
            column = column[np.isfinite(column)]
            cell = "-" if column.size == 0 else f"{column.mean():+.2f} [{column.min():+.2f}, {column.max():+.2f}]"
            if 0 < column.size < len(measures):  # the others had a zero gradient (a saturated policy)
                cell += f" ({column.size})"
            cells.append(cell)
        lines.append(f"| {arm} | {len(measures)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", required=True)
    parser.add_argument("--runs", nargs="+", required=True, help="LABEL=FOLDER: an arm's rl-zoo3 algorithm folder")
    parser.add_argument("--steps", type=int, default=2000, help="transitions collected per model")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--batches", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0, help="seed of the state collection and batch sampling")
    parser.add_argument("--max-models", type=int, default=None, help="at most this many models per arm")
    parser.add_argument("--out", required=True, help="output stem: <out>.json and <out>.md")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    rows = []
    for item in args.runs:
        arm, _, folder = item.partition("=")
        if not folder:
            parser.error(f"--runs {item!r}: expected LABEL=FOLDER")
        paths = final_models(Path(folder), args.env)[: args.max_models]
        if not paths:
            raise SystemExit(f"--runs {item}: no finished run of {args.env} under {folder}")
        for path in paths:
            cls = algorithm_class(path)
            model = cls.load(path, device="cpu", buffer_size=args.steps + 10)
            if not getattr(model, "abstract_side", True):
                raise SystemExit(f"{path}: abstract_side=False, nothing to probe")
            collect_states(model, args.env, args.steps, args.seed)
            measures = probe(model, args.batch_size, args.batches)
            seed = split_name(path)[1]
            rows.append(dict(arm=arm, seed=seed, model=str(path), measures=measures))
            print(arm, seed, " ".join(f"{k}={v:+.3f}" for k, v in measures.items()), flush=True)
    table = summary_table(rows)
    print(table)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = dict(env=args.env, args=vars(args), machine=machine(), rows=rows)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2))
    out.with_suffix(".md").write_text(table + "\n")
    return result


if __name__ == "__main__":
    main()
