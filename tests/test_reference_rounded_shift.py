"""
The reference checks' rounded shift (``benchmarks/authors_reference_common.RoundedShift``): the authors'
``RandomShiftsAug`` (DrQ-v2's bilinear ``grid_sample`` on the pixel-centre grid), rounded to integers, equals our
integer shift (``sb3_hpg.common.augmentation.random_shift``) exactly for the same draws, and consumes the same draws.
Every augmented check of ``benchmarks/check_authors_reference.py`` relies on it to give both sides identical images.

The reference's shift is reproduced here (``BilinearShift``: its ``forward`` as published in ``agents/drqv2.py``), so
the test needs no checkout; with the authors' checkout (``HPG_PATH``, default ``/work/ref/hpg``) the same test also
runs on the class read from it.
"""

import ast
import os
import sys
from pathlib import Path

import pytest
import torch as th
import torch.nn.functional as F
from torch import nn

from sb3_hpg.common.augmentation import random_shift

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from authors_reference_common import RoundedShift, check_rounded_shift

PAD = 4


class BilinearShift(nn.Module):
    """DrQ-v2's ``RandomShiftsAug.forward`` as the authors publish it (``agents/drqv2.py``, bf24c87)."""

    def __init__(self, pad: int) -> None:
        super().__init__()
        self.pad = pad

    def forward(self, x: th.Tensor) -> th.Tensor:
        n, _, h, w = x.size()
        assert h == w
        x = F.pad(x, (self.pad,) * 4, "replicate")
        eps = 1.0 / (h + 2 * self.pad)
        arange = th.linspace(-1.0 + eps, 1.0 - eps, h + 2 * self.pad, device=x.device, dtype=x.dtype)[:h]
        arange = arange.unsqueeze(0).repeat(h, 1).unsqueeze(2)
        base_grid = th.cat([arange, arange.transpose(1, 0)], dim=2)
        base_grid = base_grid.unsqueeze(0).repeat(n, 1, 1, 1)
        shift = th.randint(0, 2 * self.pad + 1, size=(n, 1, 1, 2), device=x.device, dtype=x.dtype)
        shift *= 2.0 / (h + 2 * self.pad)
        return F.grid_sample(x, base_grid + shift, padding_mode="zeros", align_corners=False)


def checkout_shift(pad: int) -> nn.Module:
    """``RandomShiftsAug`` read from the authors' checkout (its class alone: none of the checkout's packages)."""
    path = Path(os.environ.get("HPG_PATH", "/work/ref/hpg")) / "agents" / "drqv2.py"
    if not path.is_file():
        pytest.skip(f"the authors' checkout is absent ({path} not found; set HPG_PATH): the reproduced shift is tested")
    tree = ast.parse(path.read_text())
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "RandomShiftsAug")
    namespace = {"torch": th, "nn": nn, "F": F}
    exec(compile(ast.Module(body=[node], type_ignores=[]), str(path), "exec"), namespace)
    return namespace["RandomShiftsAug"](pad)


@pytest.mark.parametrize("source", ["reproduced", "checkout"])
def test_rounded_reference_shift_is_our_shift(source: str) -> None:
    aug = BilinearShift(PAD) if source == "reproduced" else checkout_shift(PAD)
    images = th.randint(0, 256, (32, 9, 84, 84), dtype=th.uint8, generator=th.Generator().manual_seed(0))
    for seed in (0, 5, 11):
        th.manual_seed(seed)
        theirs = RoundedShift(aug)(images.float())
        their_state = th.get_rng_state()
        th.manual_seed(seed)
        ours = random_shift(images, PAD).float()
        our_state = th.get_rng_state()
        assert th.equal(theirs, ours), f"seed {seed}: max |d| {(theirs - ours).abs().max().item():.3g} grey levels"
        assert th.equal(their_state, our_state), "the two shifts consumed different draws"
    check = check_rounded_shift(RoundedShift(aug))  # the harness's own check, as the augmented cases record it
    assert check["ok"], check
