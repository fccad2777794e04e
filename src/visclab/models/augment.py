"""On-the-fly augmentation of a batch of windows: one random rigid transform per window.

The paper augments with translations of −2…3 px and rotations of −2…3°. Here every
window of a batch draws its own (tx, ty, angle) and all its frames get the same transform
(the fluid's position, not its motion, is perturbed), computed with one ``affine_grid`` /
``grid_sample`` call for the whole batch, on whatever device the batch is on.

Masks are re-binarised after the bilinear resampling (threshold 0.5): the model then sees
the same kind of input (0/1 masks) at training time as at test time, with edges placed
sub-pixel accurately rather than by nearest-neighbour aliasing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class AugmentConfig:
    translate_px: tuple[float, float] = (-2.0, 3.0)
    rotate_deg: tuple[float, float] = (-2.0, 3.0)
    probability: float = 0.8  # share of windows transformed (the authors' RandomAffine p)
    binarize: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {
            key: list(value) if isinstance(value, tuple) else value
            for key, value in asdict(self).items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AugmentConfig:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def _uniform(low: float, high: float, n: int, generator: torch.Generator) -> torch.Tensor:
    return low + (high - low) * torch.rand(n, generator=generator)


def random_affine_params(
    batch_size: int, config: AugmentConfig, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(tx_px, ty_px, angle_deg) per window; identity for windows left untransformed."""
    tx = _uniform(*config.translate_px, batch_size, generator)
    ty = _uniform(*config.translate_px, batch_size, generator)
    angle = _uniform(*config.rotate_deg, batch_size, generator)
    keep = torch.rand(batch_size, generator=generator) >= config.probability
    tx[keep] = 0.0
    ty[keep] = 0.0
    angle[keep] = 0.0
    return tx, ty, angle


def affine_windows(
    windows: torch.Tensor,
    tx_px: torch.Tensor,
    ty_px: torch.Tensor,
    angle_deg: torch.Tensor,
    *,
    binarize: bool = True,
) -> torch.Tensor:
    """Rotate each window about the frame centre by ``angle_deg`` then shift its content by
    (``tx_px``, ``ty_px``) pixels (+x right, +y down).

    ``windows`` is (B, 1, d, h, w) float; the result has the same shape and device.
    """
    batch, _, frames, height, width = windows.shape
    device = windows.device
    angle = torch.deg2rad(angle_deg.to(device=device, dtype=torch.float32))
    cos, sin = torch.cos(angle), torch.sin(angle)
    # Normalised coordinates are anisotropic (x spans w px, y spans h px): conjugate the
    # pixel-space rotation by diag(2/w, 2/h) so a rotation stays a rotation.
    theta = torch.zeros(batch, 2, 3, device=device)
    theta[:, 0, 0] = cos
    theta[:, 0, 1] = -sin * height / width
    theta[:, 1, 0] = sin * width / height
    theta[:, 1, 1] = cos
    # grid_sample maps output → input coordinates, so content moves by −offset.
    theta[:, 0, 2] = -2.0 * tx_px.to(device) / width
    theta[:, 1, 2] = -2.0 * ty_px.to(device) / height
    images = windows.reshape(batch, frames, height, width)
    grid = F.affine_grid(theta, [batch, frames, height, width], align_corners=False)
    moved = F.grid_sample(images, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    if binarize:
        moved = (moved >= 0.5).to(windows.dtype)
    return moved.reshape(windows.shape)


def augment_batch(
    windows: torch.Tensor, config: AugmentConfig, generator: torch.Generator
) -> torch.Tensor:
    """Random rigid transform per window (see module docstring)."""
    tx, ty, angle = random_affine_params(windows.shape[0], config, generator)
    return affine_windows(windows, tx, ty, angle, binarize=config.binarize)
