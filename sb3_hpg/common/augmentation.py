"""DrQ random-shift image augmentation."""

import numpy as np
import torch as th
from torch import nn


def random_shift(images: th.Tensor, pad: int = 4) -> th.Tensor:
    """
    Shift every image of a batch independently by a random integer offset in ``[-pad, pad]`` pixels
    along each axis, filling the border by replication (DrQ, Kostrikov et al. 2020; DrQ-v2).

    This is exactly DrQ-v2's "pad with replicated border, random crop, bilinear resampling": DrQ-v2
    samples its bilinear grid at the pixel centres of the padded image, so the bilinear weights are
    one-hot and the result is an integer shift. It is computed here on the stored dtype (uint8 stays
    uint8), without ``grid_sample``: on the CPU with NumPy slicing (one copy per image, ~4x faster than
    torch's strided uint8 copies), elsewhere with two ``gather`` calls. Both paths draw the shifts from
    torch's global RNG (seeded by SB3) and give identical results, and the same as DrQ-v2's ``RandomShiftsAug``
    for the same RNG state (one ``randint`` of shape (batch, 2), the first column shifting x).

    :param images: batch of channel-first images, shape ``(batch, channels, height, width)``
    :param pad: maximal shift in pixels
    :return: the shifted images, same shape, dtype and device
    """
    if images.ndim != 4:
        raise ValueError(
            f"random_shift expects a batch of channel-first images (B, C, H, W), got shape {tuple(images.shape)}"
        )
    if pad == 0:
        return images
    shifts = th.randint(-pad, pad + 1, (images.shape[0], 2))
    if images.device.type == "cpu":
        return _shift_numpy(images, shifts, pad)
    return _shift_gather(images, shifts.to(images.device))


def _shift_numpy(images: th.Tensor, shifts: th.Tensor, pad: int) -> th.Tensor:
    array = images.detach().numpy()
    batch_size, n_channels, height, width = array.shape
    padded = np.empty((batch_size, n_channels, height + 2 * pad, width + 2 * pad), dtype=array.dtype)
    padded[:, :, pad : pad + height, pad : pad + width] = array
    padded[:, :, :pad, pad : pad + width] = array[:, :, :1, :]
    padded[:, :, pad + height :, pad : pad + width] = array[:, :, -1:, :]
    padded[:, :, :, :pad] = padded[:, :, :, pad : pad + 1]
    padded[:, :, :, pad + width :] = padded[:, :, :, pad + width - 1 : pad + width]
    offsets = (shifts + pad).numpy()
    shifted = np.empty_like(array)
    for index, (col, row) in enumerate(offsets):  # (x, y) as DrQ-v2's grid: the first shift moves the columns
        shifted[index] = padded[index, :, row : row + height, col : col + width]
    return th.from_numpy(shifted)


def _shift_gather(images: th.Tensor, shifts: th.Tensor) -> th.Tensor:
    batch_size, n_channels, height, width = images.shape
    device = images.device
    rows = (th.arange(height, device=device).unsqueeze(0) + shifts[:, 1:]).clamp_(0, height - 1)
    cols = (th.arange(width, device=device).unsqueeze(0) + shifts[:, :1]).clamp_(0, width - 1)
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
