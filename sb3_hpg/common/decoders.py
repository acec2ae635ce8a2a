"""
The pixel decoder of SAC-AE, shared by :class:`~sb3_hpg.SACAE` (reconstruction of o_t from z_t) and
:class:`~sb3_hpg.DeepMDP` (the DBC code base's decoder of o_{t+1} from the predicted next latent), and the
reconstruction target both use.
"""

from __future__ import annotations

import torch as th
from gymnasium import spaces
from torch import nn
from torch.nn import functional as F

from sb3_hpg.common.torch_layers import DrQv2Encoder


class PixelDecoder(nn.Module):
    """
    Deterministic image decoder of SAC-AE (Yarats et al., AAAI 2021), as the DHPG paper's appendix describes it:
    one linear layer with ReLU to the encoder's last feature map, then ``n_conv_layers`` transposed 3x3
    convolutions with ``n_filters`` channels, ReLU between them, stride 1 except the last (stride 2, to the image's
    channels, no activation). It mirrors a :class:`~sb3_hpg.common.torch_layers.DrQv2Encoder` of the same
    ``n_filters`` / ``n_conv_layers``, so its output has the image's shape.

    :param image_shape: ``(channels, height, width)`` of the observations
    :param features_dim: dimension of the latent z
    :param n_filters: channels of every hidden transposed convolution
    :param n_conv_layers: number of transposed convolutions
    """

    def __init__(self, image_shape: tuple[int, ...], features_dim: int, n_filters: int = 32, n_conv_layers: int = 4):
        super().__init__()
        if len(image_shape) != 3:
            raise ValueError(f"PixelDecoder needs a (channels, height, width) image shape, got {image_shape}")
        if n_conv_layers < 1 or n_filters < 1 or features_dim < 1:
            raise ValueError("features_dim, n_filters and n_conv_layers must be >= 1")
        channels, height, width = image_shape
        # The encoder's first 3x3 convolution has stride 2, the others stride 1
        first = ((height - 3) // 2 + 1, (width - 3) // 2 + 1)
        self.map_shape = (n_filters, first[0] - 2 * (n_conv_layers - 1), first[1] - 2 * (n_conv_layers - 1))
        if min(self.map_shape[1:]) < 1:
            raise ValueError(f"Images of {height}x{width} are too small for {n_conv_layers} 3x3 convolutions")
        self.image_shape = tuple(image_shape)
        self.fc = nn.Linear(features_dim, n_filters * self.map_shape[1] * self.map_shape[2])
        layers: list[nn.Module] = []
        for _ in range(n_conv_layers - 1):
            layers += [nn.ConvTranspose2d(n_filters, n_filters, 3, stride=1), nn.ReLU()]
        # stride 2 gives 2 * first - 1 + 2 pixels; output_padding (0 or 1) restores the odd / even size
        padding = (height - (2 * first[0] + 1), width - (2 * first[1] + 1))
        layers.append(nn.ConvTranspose2d(n_filters, channels, 3, stride=2, output_padding=padding))
        self.deconvs = nn.Sequential(*layers)

    def forward(self, latents: th.Tensor) -> th.Tensor:
        """:return: the reconstructed image, ``(batch, *image_shape)``, centred like the target (about [-0.5, 0.5])"""
        feature_map = F.relu(self.fc(latents)).view(-1, *self.map_shape)
        return self.deconvs(feature_map).float()  # fp32 under bf16 autocast too


def mirror_decoder(encoder: nn.Module, observation_space: spaces.Space, features_dim: int, who: str) -> PixelDecoder:
    """
    A :class:`PixelDecoder` mirroring ``encoder`` (its filters and number of convolutions) to images of
    ``observation_space``.

    :param who: the algorithm, for the error message
    :raises ValueError: ``encoder`` is not a :class:`~sb3_hpg.common.torch_layers.DrQv2Encoder`
    """
    if not isinstance(encoder, DrQv2Encoder):
        raise ValueError(
            f"{who}'s decoder mirrors the pixel encoder: it needs features_extractor_class=DrQv2Encoder "
            f"(image observations, 'CnnPolicy'), got {type(encoder).__name__}"
        )
    convolutions = [layer for layer in encoder.convnet if isinstance(layer, nn.Conv2d)]
    return PixelDecoder(
        observation_space.shape,  # type: ignore[arg-type]
        features_dim,
        n_filters=convolutions[0].out_channels,
        n_conv_layers=len(convolutions),
    )


def reconstruction_target(observations: th.Tensor, bits: int) -> th.Tensor:
    """
    SAC-AE's (and the DBC code base's) ``preprocess_obs``: uint8-valued images quantised to ``bits`` bits, centred
    to [-0.5, 0.5) and dequantised with uniform noise of one bin. In NCHW whatever the input's layout (the encoder's
    batch is channels-last on the CPU): ``rand_like`` draws in memory order, so each pixel gets the noise draw it gets
    in NCHW (as in the authors' code), and the target is in the layout of the decoder's output.
    """
    bins = 2**bits
    quantised = th.floor(observations.contiguous().float() / 2 ** (8 - bits))
    return quantised / bins - 0.5 + th.rand_like(quantised) / bins
