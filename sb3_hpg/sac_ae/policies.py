"""Policy of SAC-AE: SAC with a deterministic convolutional decoder of the encoder's features."""

from typing import Any

import torch as th
from torch import nn
from torch.nn import functional as F

from sb3_hpg.common.representation import RepresentationSACPolicy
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


class SACAEPolicy(RepresentationSACPolicy):
    """
    Policy of SAC-AE: SB3's SAC actor and twin critic on a shared ``DrQv2Encoder`` (trained by the critic and the
    reconstruction loss; the actor reads it detached) and ``representation``, a :class:`PixelDecoder` of the
    encoder's features, stepped by its own optimiser with weight decay ``decoder_weight_decay`` (lambda_theta; set
    on the algorithm, :class:`~sb3_hpg.SACAE`). Pixel observations only.

    :param decoder_weight_decay: L2 weight decay of the decoder's optimiser
    :param args: the arguments of :class:`~sb3_hpg.common.representation.RepresentationSACPolicy`
    :param kwargs: idem
    """

    algorithm_name = "SACAE"
    default_features_extractor_class = DrQv2Encoder

    def __init__(self, *args: Any, decoder_weight_decay: float = 1e-7, **kwargs: Any) -> None:
        self.decoder_weight_decay = float(decoder_weight_decay)
        super().__init__(*args, **kwargs)

    def _make_representation(self, features_dim: int, action_dim: int) -> nn.Module:
        encoder = self.critic.features_extractor
        if not isinstance(encoder, DrQv2Encoder):
            raise ValueError(
                "SACAE's decoder mirrors the pixel encoder: it needs features_extractor_class=DrQv2Encoder "
                f"(image observations, 'CnnPolicy'), got {type(encoder).__name__}"
            )
        convolutions = [layer for layer in encoder.convnet if isinstance(layer, nn.Conv2d)]
        return PixelDecoder(
            self.observation_space.shape,  # type: ignore[arg-type]
            features_dim,
            n_filters=convolutions[0].out_channels,
            n_conv_layers=len(convolutions),
        )

    def _representation_optimizer_kwargs(self) -> dict[str, Any]:
        return {"weight_decay": self.decoder_weight_decay}

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "decoder_weight_decay": self.decoder_weight_decay}


#: SAC-AE reconstructs images: there is no state-vector policy
CnnPolicy = SACAEPolicy
