"""Test stand-in for ``autolab_core.RigidTransform`` (only what visclab's backend uses)."""

from __future__ import annotations

import numpy as np


class RigidTransform:
    def __init__(
        self,
        rotation: np.ndarray | None = None,
        translation: np.ndarray | None = None,
        from_frame: str = "unassigned",
        to_frame: str = "world",
    ) -> None:
        self.rotation = np.eye(3) if rotation is None else np.array(rotation, dtype=float)
        self.translation = np.zeros(3) if translation is None else np.array(translation, float)
        if self.rotation.shape != (3, 3) or self.translation.shape != (3,):
            raise ValueError("rotation must be 3x3 and translation 3-vector")
        self.from_frame = from_frame
        self.to_frame = to_frame

    @property
    def quaternion(self) -> np.ndarray:
        """(w, x, y, z), as autolab_core gives it."""
        r = self.rotation
        w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0

        def part(a: float, b: float, c: float, sign: float) -> float:
            return float(np.copysign(np.sqrt(max(0.0, 1.0 + a + b + c)) / 2.0, sign))

        x = part(r[0, 0], -r[1, 1], -r[2, 2], r[2, 1] - r[1, 2])
        y = part(-r[0, 0], r[1, 1], -r[2, 2], r[0, 2] - r[2, 0])
        z = part(-r[0, 0], -r[1, 1], r[2, 2], r[1, 0] - r[0, 1])
        return np.array([w, x, y, z])

    def copy(self) -> RigidTransform:
        return RigidTransform(self.rotation, self.translation, self.from_frame, self.to_frame)
