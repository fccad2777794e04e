"""Regression targets: viscosity in cP (the paper) or log10 cP, z-scored for training."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from visclab.models.errors import ModelError

TargetSpace = Literal["cp", "log_cp"]
TARGETS = ("cp", "log_cp")


@dataclass(frozen=True)
class TargetNormalization:
    space: TargetSpace
    mean: float
    std: float

    @classmethod
    def fit(cls, viscosity_cp: np.ndarray, space: TargetSpace) -> TargetNormalization:
        if space not in TARGETS:
            raise ModelError(f"unknown regression target {space!r}: use cp or log_cp")
        values = to_space(viscosity_cp, space)
        std = float(values.std())
        return cls(space=space, mean=float(values.mean()), std=std if std > 0 else 1.0)

    def encode(self, viscosity_cp: np.ndarray) -> np.ndarray:
        return ((to_space(viscosity_cp, self.space) - self.mean) / self.std).astype(np.float32)

    def decode(self, normalized: np.ndarray) -> np.ndarray:
        """Model output → viscosity in cP."""
        values = np.asarray(normalized, dtype=np.float64) * self.std + self.mean
        return 10.0**values if self.space == "log_cp" else values

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TargetNormalization:
        return cls(space=data["space"], mean=float(data["mean"]), std=float(data["std"]))


def to_space(viscosity_cp: np.ndarray, space: TargetSpace) -> np.ndarray:
    values = np.asarray(viscosity_cp, dtype=np.float64)
    if space == "log_cp":
        if np.any(values <= 0):
            raise ModelError("log-cP targets need positive viscosity labels")
        return np.log10(values)
    return values
