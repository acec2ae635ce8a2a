"""
The reference checks' harness (``benchmarks/authors_reference_common.py``) beyond the rounded shift: terminal rows,
the free-running comparison against the reference's own rounding, the initialisation structure. The checks
themselves need the authors' checkout (``benchmarks/check_authors_reference.py``); these parts need none.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from authors_reference_common import (
    FREE,
    Case,
    Pair,
    free_running,
    free_running_verdict,
    head_cross_block,
    initialisation_check,
    move_by_one_ulp,
    orthogonality,
    reference_batch,
    reference_discount,
    samples,
    state_batches,
    use_fused_adam,
    with_terminal_rows,
)


def test_terminal_rows_mark_a_quarter_and_keep_the_other_fields() -> None:
    plain = list(state_batches(0, 3, 64, 5, 2))
    terminal = list(with_terminal_rows(iter(state_batches(0, 3, 64, 5, 2)), seed=1))
    for a, b in zip(plain, terminal, strict=True):
        assert all(th.equal(a[key], b[key]) for key in a)
        assert b["done"].shape == a["reward"].shape and int(b["done"].sum()) == 16
    assert not th.equal(terminal[0]["done"], terminal[1]["done"])
    again = list(with_terminal_rows(iter(state_batches(0, 3, 64, 5, 2)), seed=1))
    assert all(th.equal(a["done"], b["done"]) for a, b in zip(terminal, again, strict=True))


def test_terminal_rows_are_terminations_on_both_sides() -> None:
    batch = next(with_terminal_rows(iter(state_batches(0, 1, 32, 5, 2)), seed=1))
    done = batch["done"]
    assert th.equal(reference_discount(batch), batch["discount"] * (1 - done))  # theirs: discount 0 there
    assert th.equal(next(reference_batch(batch))[3], reference_discount(batch))
    assert th.equal(next(reference_batch(batch, stored=True))[3], batch["discount"])  # as their wrapper stores it
    ours = samples(batch)
    assert th.equal(ours.dones, done) and th.equal(ours.discounts, batch["discount"])  # ours: no bootstrap there
    assert float(ours.one_step_dones.abs().max()) == 0.0
    plain = next(state_batches(0, 1, 32, 5, 2))
    assert th.equal(reference_discount(plain), plain["discount"]) and float(samples(plain).dones.abs().max()) == 0.0


def test_one_ulp_moves_every_element_by_one_ulp() -> None:
    x = th.randn(1000)
    y = x.clone()
    move_by_one_ulp([y], seed=1)
    up, down = th.nextafter(x, th.tensor(th.inf)), th.nextafter(x, th.tensor(-th.inf))
    assert bool(((y == up) | (y == down)).all()) and 300 < int((y == up).sum()) < 700


def test_fused_adam_is_the_same_update_up_to_rounding() -> None:
    th.manual_seed(0)
    a, b = nn.Linear(8, 4), nn.Linear(8, 4)
    b.load_state_dict(a.state_dict())
    opt_a, opt_b = th.optim.Adam(a.parameters(), lr=1e-3), th.optim.Adam(b.parameters(), lr=1e-3)
    use_fused_adam([opt_b])
    x = th.randn(32, 8)
    for opt, model in ((opt_a, a), (opt_b, b)):
        for _ in range(5):
            opt.zero_grad()
            model(x).pow(2).mean().backward()
            opt.step()
    assert th.allclose(a.weight, b.weight, atol=1e-7)
    with pytest.raises(SystemExit, match="stepped"):
        use_fused_adam([opt_a])


def test_free_running_verdict_gates_every_parameters_median_and_needs_the_mismatch_flagged() -> None:
    def stats(max_abs: float, a: float, b: float) -> dict:
        """Two parameters, medians a and b, |w| ~ 0.1 (the floor: one fp32 rounding, 1.2e-8)."""
        return dict(max_abs=max_abs, medians=dict(w=a, b=b), scales=dict(w=0.1, b=0.1))

    baselines = dict(fused_adam=stats(1e-7, 0.0, 0.0), ulp_1=stats(3e-5, 4e-9, 2e-8), ulp_2=stats(1e-6, 5e-9, 1e-8))
    mismatch = stats(1e-3, 5e-6, 4e-6)
    good = free_running_verdict(stats(3e-3, 0.0, 1e-7), baselines, mismatch)  # max 100x the copies': not gated
    assert good["ok"] and good["max_ratio"] == pytest.approx(100) and good["worst_median_parameter"] == "b"
    assert good["median_ratios"]["b"] == pytest.approx(5)  # the largest copy's median (2e-8) is the bound
    assert good["median_ratios"]["w"] == 0.0
    bad = free_running_verdict(stats(1e-7, 2e-7, 0.0), baselines, mismatch)  # w: 2e-7 > 10 x 1.2e-8 (the floor)
    assert not bad["within"] and bad["worst_median_parameter"] == "w" and not bad["ok"]
    blind = free_running_verdict(stats(0.0, 0.0, 0.0), baselines, stats(1e-4, 1e-8, 1e-7))
    assert blind["within"] and not blind["detects_mismatch"] and not blind["ok"]


def linear_case(lr: float = 1e-2, ours_lr: float | None = None) -> Case:
    """A toy case: two equal regressions, ours with fused Adam (as the package), the reference with PyTorch's."""
    th.manual_seed(0)
    ours = nn.Sequential(nn.Linear(6, 64), nn.ReLU(), nn.Linear(64, 3))
    theirs = nn.Sequential(nn.Linear(6, 64), nn.ReLU(), nn.Linear(64, 3))
    theirs.load_state_dict(ours.state_dict())
    opt_ours = th.optim.Adam(ours.parameters(), lr=lr if ours_lr is None else ours_lr, fused=True)
    opt_theirs = th.optim.Adam(theirs.parameters(), lr=lr)
    pairs = [Pair(f"p{i}", [a], b) for i, (a, b) in enumerate(zip(ours.parameters(), theirs.parameters(), strict=True))]
    w = th.randn(6, 3, generator=th.Generator().manual_seed(1))

    def batches():
        rng = np.random.default_rng(2)
        for _ in range(int(FREE["updates"])):
            x = th.as_tensor(rng.normal(size=(128, 6)).astype(np.float32))
            noise = th.as_tensor(rng.normal(size=(128, 3)).astype(np.float32))
            yield dict(x=x, y=x @ w + 0.1 * noise)

    def step(model, opt):
        def update(batch, k):
            opt.zero_grad()
            loss = (model(batch["x"]) - batch["y"]).pow(2).mean()
            loss.backward()
            opt.step()
            return dict(loss=float(loss.detach()))

        return update

    return Case(
        name="linear",
        pairs=pairs,
        sync=lambda: set(),
        ours_update=step(ours, opt_ours),
        reference_update=step(theirs, opt_theirs),
        loss_names=dict(loss="loss"),
        batches=batches,
        settings={},
        reference_optimizers=[opt_theirs],
    )


def test_free_running_passes_an_equal_update_and_fails_another_learning_rate() -> None:
    same = free_running("linear", linear_case, int(FREE["updates"]), noise_seed=0)
    assert same["ok"] and same["verdict"]["detects_mismatch"], same["verdict"]
    other = free_running("linear", lambda: linear_case(ours_lr=1.05e-2), int(FREE["updates"]), noise_seed=0)
    assert not other["verdict"]["within"]


def test_initialisation_structure() -> None:
    th.manual_seed(0)
    joint = nn.Linear(32, 6)
    nn.init.orthogonal_(joint.weight)
    nn.init.zeros_(joint.bias)
    mu, log_std = nn.Linear(32, 3), nn.Linear(32, 3)
    for layer in (mu, log_std):
        nn.init.orthogonal_(layer.weight)
        nn.init.zeros_(layer.bias)
    with th.no_grad():
        mu.weight.copy_(joint.weight[:3])
        log_std.weight.copy_(joint.weight[3:])
    assert orthogonality(joint.weight) < 1e-5 and head_cross_block(joint.weight, 3) < 1e-5
    separate = th.cat([nn.init.orthogonal_(th.empty(3, 32)), nn.init.orthogonal_(th.empty(3, 32))])
    assert head_cross_block(separate, 3) > 1e-3 and orthogonality(separate) > 1e-3
    ok = initialisation_check(dict(actor=[[mu, log_std]]), dict(actor=[joint]), heads=dict(actor=3))
    assert ok["ok"] and ok["networks"]["actor"]["shapes_equal"]
    with th.no_grad():
        log_std.weight.copy_(separate[3:])
        log_std.bias.fill_(0.1)
    bad = initialisation_check(dict(actor=[[mu, log_std]]), dict(actor=[joint]), heads=dict(actor=3))
    assert not bad["ok"] and bad["networks"]["actor"]["ours_head_cross"] > 1e-3
