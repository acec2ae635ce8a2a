"""DrQ random shift: equivalence with DrQ-v2's pad + bilinear grid_sample, independence, dtypes."""

import pytest
import torch as th
import torch.nn.functional as F

from sb3_hpg.common.augmentation import RandomShiftsAug, _shift_gather, _shift_numpy, random_shift


def drqv2_reference(images: th.Tensor, shifts: th.Tensor, pad: int) -> th.Tensor:
    """DrQ-v2's formulation: replicate padding, then bilinear grid_sample at the shifted pixel centres."""
    n, _, h, w = images.shape
    padded = F.pad(images.float(), (pad,) * 4, mode="replicate")
    eps_h, eps_w = 1.0 / (h + 2 * pad), 1.0 / (w + 2 * pad)
    ys = th.linspace(-1.0 + eps_h, 1.0 - eps_h, h + 2 * pad)[:h]
    xs = th.linspace(-1.0 + eps_w, 1.0 - eps_w, w + 2 * pad)[:w]
    grid_y, grid_x = th.meshgrid(ys, xs, indexing="ij")
    base = th.stack([grid_x, grid_y], dim=-1).unsqueeze(0).repeat(n, 1, 1, 1)
    offset = (shifts + pad).float()  # (n, 2) as (x, y): DrQ-v2's shift[..., 0] moves the grid's x (the columns)
    base[..., 0] += offset[:, 0, None, None] * 2.0 / (w + 2 * pad)
    base[..., 1] += offset[:, 1, None, None] * 2.0 / (h + 2 * pad)
    return F.grid_sample(padded, base, padding_mode="zeros", align_corners=False)


@pytest.mark.parametrize("shape", [(6, 9, 12, 12), (4, 3, 10, 14)])
def test_matches_drqv2_bilinear_formulation(shape: tuple[int, ...]) -> None:
    pad = 3
    images = th.randint(0, 256, shape, dtype=th.uint8)
    shifts = th.randint(-pad, pad + 1, (shape[0], 2))
    expected = drqv2_reference(images, shifts, pad).round().to(th.uint8)
    assert th.equal(_shift_numpy(images, shifts, pad), expected)
    assert th.equal(_shift_gather(images, shifts), expected)


def test_draws_the_shifts_as_drqv2() -> None:
    # DrQ-v2 draws torch.randint(0, 2 pad + 1, size=(n, 1, 1, 2)) (x, y); random_shift the same draw, minus pad
    images = th.randint(0, 256, (5, 3, 12, 12), dtype=th.uint8)
    th.manual_seed(7)
    drqv2_shifts = th.randint(0, 9, size=(5, 1, 1, 2), dtype=th.float32).reshape(5, 2).long() - 4
    th.manual_seed(7)
    shifted = random_shift(images, pad=4)
    assert th.equal(shifted, drqv2_reference(images, drqv2_shifts, 4).round().to(th.uint8))


def test_each_image_gets_its_own_shift_and_dtype_is_kept() -> None:
    th.manual_seed(0)
    image = th.arange(16 * 16, dtype=th.float32).reshape(1, 1, 16, 16)
    batch = image.repeat(64, 3, 1, 1)
    shifted = random_shift(batch, pad=4)
    assert shifted.shape == batch.shape and shifted.dtype == th.float32
    distinct = {tuple(x[0].flatten()[:20].tolist()) for x in shifted}
    assert len(distinct) > 10  # independent shifts per image
    assert all(th.equal(x[0], x[1]) for x in shifted)  # the same shift for all channels of an image
    th.manual_seed(1)
    uint8 = random_shift(batch.to(th.uint8), pad=4)
    assert uint8.dtype == th.uint8


def test_zero_pad_is_identity_and_bad_shapes_are_rejected() -> None:
    images = th.randint(0, 256, (2, 3, 8, 8), dtype=th.uint8)
    assert th.equal(RandomShiftsAug(0)(images), images)
    with pytest.raises(ValueError, match="channel-first"):
        random_shift(images[0])
    with pytest.raises(ValueError, match="pad"):
        RandomShiftsAug(-1)


def test_encoder_augments_only_in_training_mode() -> None:
    from gymnasium import spaces

    from sb3_hpg.common.torch_layers import DrQv2Encoder

    space = spaces.Box(0, 255, (3, 16, 16), "uint8")
    encoder = DrQv2Encoder(space, features_dim=8, augment_pad=2)
    images = th.rand(4, 3, 16, 16)
    encoder.train(False)
    assert th.equal(encoder(images), encoder(images))
    encoder.train(True)
    th.manual_seed(0)
    first = encoder(images)
    assert not th.equal(first, encoder(images))
    plain = DrQv2Encoder(space, features_dim=8)
    plain.train(True)
    assert th.equal(plain(images), plain(images))
