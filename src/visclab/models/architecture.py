"""The paper's 3D convolutional autoencoder, its encoder and the regression head.

Every size is derived from the input window shape (d, h, w): the encoder is a stack of
Conv3d → BatchNorm → ReLU → MaxPool(2³) stages (16 5³ / 32 3³ / 64 3³ kernels, paddings
0 / 1 / 1 as in the authors' code, which maps 1 × 12 × 40 × 100 to 64 × 1 × 4 × 12 = 3072
features), followed by fully connected layers (3072 → 2048 → 1024 → L, LayerNorm + ReLU
between). The decoder mirrors it: fully connected back to 3072, then per stage a trilinear
upsampling to the exact pre-pool size of the matching encoder stage and a transposed
convolution with the same kernel and padding, so the output has exactly the input's shape
for any input shape the encoder accepts.
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from visclab.models.errors import ModelError


@dataclass(frozen=True)
class ArchitectureConfig:
    """Hyper-parameters of the autoencoder; serialised into every run's ``config.json``."""

    input_shape: tuple[int, int, int] = (12, 40, 100)  # (d frames, h px, w px)
    channels: tuple[int, ...] = (16, 32, 64)
    kernels: tuple[int, ...] = (5, 3, 3)
    paddings: tuple[int, ...] = (0, 1, 1)
    pool: int = 2
    fc_hidden: tuple[int, ...] = (2048, 1024)
    latent_dim: int = 512
    head_hidden: tuple[int, ...] = field(default=(512, 512, 512))

    def __post_init__(self) -> None:
        if not (len(self.channels) == len(self.kernels) == len(self.paddings)) or not self.channels:
            raise ModelError(
                "architecture: channels, kernels and paddings must be non-empty and of equal "
                f"length (got {self.channels}, {self.kernels}, {self.paddings})"
            )
        stage_shapes(self)  # raises for an input too small for the stack

    def to_dict(self) -> dict[str, Any]:
        return {
            key: list(value) if isinstance(value, tuple) else value
            for key, value in asdict(self).items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArchitectureConfig:
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise ModelError(
                f"architecture in config.json has unknown keys {sorted(unknown)}: the run was "
                "written by another visclab version; retrain it with this one"
            )
        values = {
            key: tuple(value) if isinstance(value, list) else value for key, value in data.items()
        }
        return cls(**values)

    @property
    def feature_shape(self) -> tuple[int, int, int, int]:
        """(channels, d, h, w) at the end of the convolutional stack."""
        return (self.channels[-1], *stage_shapes(self)[-1][1])

    @property
    def feature_dim(self) -> int:
        return math.prod(self.feature_shape)


def stage_shapes(
    arch: ArchitectureConfig,
) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Per encoder stage: (shape after the convolution, shape after the pooling)."""
    shape = tuple(arch.input_shape)
    if len(shape) != 3:
        raise ModelError(f"input_shape must be (frames, height, width), got {arch.input_shape}")
    shapes = []
    for index, (kernel, padding) in enumerate(zip(arch.kernels, arch.paddings, strict=True)):
        conv = tuple(size + 2 * padding - kernel + 1 for size in shape)
        pooled = tuple(size // arch.pool for size in conv)
        if min(pooled) < 1:
            raise ModelError(
                f"input shape {tuple(arch.input_shape)} (frames, height, width) is too small "
                f"for encoder stage {index + 1} (kernel {kernel}, padding {padding}, pool "
                f"{arch.pool}): use larger windows/frames or fewer stages"
            )
        shapes.append((conv, pooled))
        shape = pooled
    return shapes


ARCHITECTURES: dict[str, ArchitectureConfig] = {
    # The paper's autoencoder (the default of `visclab train`).
    "paper": ArchitectureConfig(),
    # The paper's layer structure (kernels, paddings, pools, so the same feature grid) with
    # half the convolution channels and one smaller fully connected layer: about a third
    # of the multiply-accumulates per window, for CPU budgets (`visclab demo`).
    "compact": ArchitectureConfig(
        channels=(8, 16, 32), fc_hidden=(512,), latent_dim=256, head_hidden=(256, 256)
    ),
}


def named_architecture(name: str) -> ArchitectureConfig:
    """One of :data:`ARCHITECTURES` by name."""
    try:
        return ARCHITECTURES[name]
    except KeyError:
        raise ModelError(
            f"unknown architecture {name!r}: use one of {', '.join(ARCHITECTURES)}"
        ) from None


def multiply_accumulates(arch: ArchitectureConfig) -> dict[str, int]:
    """Multiply-accumulates per window of one forward pass: ``encoder`` (what inference
    runs) and ``autoencoder`` (encoder + decoder; a training step costs about 3 × that)."""
    shapes = stage_shapes(arch)
    channels_in = [1, *arch.channels[:-1]]
    conv = 0
    for (conv_shape, _), c_in, c_out, kernel in zip(
        shapes, channels_in, arch.channels, arch.kernels, strict=True
    ):
        conv += math.prod(conv_shape) * c_in * c_out * kernel**3
    sizes = [arch.feature_dim, *arch.fc_hidden, arch.latent_dim]
    fc = sum(a * b for a, b in itertools.pairwise(sizes))
    # A stride-1 transposed convolution costs what the matching convolution costs.
    return {"encoder": conv + fc, "autoencoder": 2 * (conv + fc)}


def _mlp(sizes: list[int], *, norm: bool) -> list[nn.Module]:
    """Linear layers between ``sizes``; LayerNorm (optional) + ReLU after all but the last."""
    layers: list[nn.Module] = []
    for index in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[index], sizes[index + 1]))
        if index < len(sizes) - 2:
            if norm:
                layers.append(nn.LayerNorm(sizes[index + 1]))
            layers.append(nn.ReLU())
    return layers


def _init_weights(module: nn.Module) -> None:
    """Kaiming initialisation (fan-out, ReLU) as the authors use."""
    for sub in module.modules():
        if isinstance(sub, nn.Conv3d | nn.ConvTranspose3d | nn.Linear):
            nn.init.kaiming_normal_(sub.weight, mode="fan_out", nonlinearity="relu")
            if sub.bias is not None:
                nn.init.zeros_(sub.bias)
        elif isinstance(sub, nn.BatchNorm3d):
            nn.init.ones_(sub.weight)
            nn.init.zeros_(sub.bias)


class Encoder(nn.Module):
    """Window (B, 1, d, h, w) in [0, 1] → latent (B, L). Usable without the decoder."""

    def __init__(self, arch: ArchitectureConfig) -> None:
        super().__init__()
        self.arch = arch
        stages: list[nn.Module] = []
        in_channels = 1
        for out_channels, kernel, padding in zip(
            arch.channels, arch.kernels, arch.paddings, strict=True
        ):
            stages.append(
                nn.Sequential(
                    nn.Conv3d(in_channels, out_channels, kernel_size=kernel, padding=padding),
                    nn.BatchNorm3d(out_channels),
                    nn.ReLU(),
                    nn.MaxPool3d(kernel_size=arch.pool),
                )
            )
            in_channels = out_channels
        self.features = nn.Sequential(*stages)
        self.fc = nn.Sequential(
            *_mlp([arch.feature_dim, *arch.fc_hidden, arch.latent_dim], norm=True)
        )
        _init_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(torch.flatten(self.features(x), start_dim=1))


class Decoder(nn.Module):
    """Latent (B, L) → reconstruction (B, 1, d, h, w) in (0, 1)."""

    def __init__(self, arch: ArchitectureConfig) -> None:
        super().__init__()
        self.arch = arch
        self.fc = nn.Sequential(
            *_mlp([arch.latent_dim, *reversed(arch.fc_hidden), arch.feature_dim], norm=True)
        )
        shapes = stage_shapes(arch)
        in_channels = [1, *arch.channels[:-1]]
        layers: list[nn.Module] = []
        for stage in reversed(range(len(arch.channels))):
            out_channels = in_channels[stage]
            layers.append(nn.Upsample(size=shapes[stage][0], mode="trilinear", align_corners=True))
            layers.append(
                nn.ConvTranspose3d(
                    arch.channels[stage],
                    out_channels,
                    kernel_size=arch.kernels[stage],
                    padding=arch.paddings[stage],
                )
            )
            if stage > 0:
                layers += [nn.BatchNorm3d(out_channels), nn.ReLU()]
            else:
                layers.append(nn.Sigmoid())
        self.layers = nn.Sequential(*layers)
        _init_weights(self)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        features = self.fc(z).view(z.shape[0], *self.arch.feature_shape)
        return self.layers(features)


def folded_for_inference(module: nn.Module) -> nn.Module:
    """An eval-only copy of an :class:`Encoder` or :class:`Decoder` that computes the same
    function with fewer passes over the feature maps: each BatchNorm (its running
    statistics) is folded into the (transposed) convolution before it, and in the encoder
    the ReLU runs after the max-pool, on an eighth of the values (a ReLU commutes with a
    max). The outputs equal the module's to float rounding. Any other module is returned
    as it is. ``module`` itself is not changed."""
    if not isinstance(module, Encoder | Decoder):
        return module
    folded = copy.deepcopy(module).eval()
    if isinstance(folded, Encoder):
        layers: list[nn.Module] = []
        for conv, norm, _relu, pool in folded.features:
            layers += [fuse_conv_bn_eval(conv, norm), pool, nn.ReLU(inplace=True)]
        return nn.Sequential(*layers, nn.Flatten(start_dim=1), folded.fc)
    kept: list[nn.Module] = []
    for layer in folded.layers:
        if isinstance(layer, nn.BatchNorm3d) and isinstance(kept[-1], nn.ConvTranspose3d):
            kept[-1] = fuse_conv_bn_eval(kept[-1], layer, transpose=True)
        else:
            kept.append(layer)
    folded.layers = nn.Sequential(*kept)
    return folded


class Autoencoder(nn.Module):
    """Encoder + decoder; ``forward`` reconstructs, ``encode`` gives latents."""

    def __init__(self, arch: ArchitectureConfig) -> None:
        super().__init__()
        self.arch = arch
        self.encoder = Encoder(arch)
        self.decoder = Decoder(arch)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.encoder(x))


class ViscosityRegressor(nn.Module):
    """Encoder + fully connected head (L → 512 → 512 → 512 → 1, ReLU) → one value per window.

    The output is the *normalised* target (z-score of cP or of log10 cP); the run's config
    holds the normalisation needed to turn it back into cP.
    """

    def __init__(self, arch: ArchitectureConfig) -> None:
        super().__init__()
        self.arch = arch
        self.encoder = Encoder(arch)
        # PyTorch's default (uniform fan-in) initialisation, as the authors' head uses:
        # Kaiming fan-out would give the 1-output layer weights of std √2, and outputs of
        # tens of standard deviations at the start.
        self.head = nn.Sequential(*_mlp([arch.latent_dim, *arch.head_hidden, 1], norm=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(x)).squeeze(1)
