"""DrQ random-shift image augmentation."""

import torch as th
from torch import nn


def random_shift(images: th.Tensor, pad: int = 4) -> th.Tensor:
    """
    Shift every image of a batch independently by a random integer offset in ``[-pad, pad]`` pixels
    along each axis, filling the border by replication (DrQ, Kostrikov et al. 2020; DrQ-v2).

    This is exactly DrQ-v2's "pad with replicated border, random crop, bilinear resampling":
    DrQ-v2 samples its bilinear grid at the pixel centres of the padded image, so the bilinear
    weights are one-hot and the result is an integer shift. Here the shift is done with two
    ``gather`` calls on the stored dtype (uint8 stays uint8), which avoids the float copy, the
    padding and ``grid_sample``.

    :param images: batch of channel-first images, shape ``(batch, channels, height, width)``
    :param pad: maximal shift in pixels
    :return: the shifted images, same shape and dtype
    """
    if images.ndim != 4:
        raise ValueError(
            f"random_shift expects a batch of channel-first images (B, C, H, W), got shape {tuple(images.shape)}"
        )
    if pad == 0:
        return images
    batch_size, n_channels, height, width = images.shape
    device = images.device
    shifts = th.randint(-pad, pad + 1, (batch_size, 2), device=device)
    rows = (th.arange(height, device=device).unsqueeze(0) + shifts[:, :1]).clamp_(0, height - 1)
    cols = (th.arange(width, device=device).unsqueeze(0) + shifts[:, 1:]).clamp_(0, width - 1)
    shifted = images.gather(2, rows[:, None, :, None].expand(batch_size, n_channels, height, width))
    return shifted.gather(3, cols[:, None, None, :].expand(batch_size, n_channels, height, width))


class RandomShiftsAug(nn.Module):
    """
    DrQ random-shift augmentation as a module (no parameters).

    :param pad: maximal shift in pixels (DrQ / DrQ-v2: 4 for 84x84 images)
    """

    def __init__(self, pad: int = 4) -> None:
        super().__init__()
        if pad < 0:
            raise ValueError(f"pad must be >= 0, got {pad}")
        self.pad = pad

    def forward(self, images: th.Tensor) -> th.Tensor:
        return random_shift(images, self.pad)

    def extra_repr(self) -> str:
        return f"pad={self.pad}"
