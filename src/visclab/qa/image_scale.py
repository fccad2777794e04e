"""The image scale QA measures the fluid's motion in: pixels per centimetre at the bottle.

Where the log has the camera's calibration (``/camera/calibration``) and its pose (``/tf``
``panda_link0 → camera``, or the protocol's ``camera.pose``), the scale is the pinhole's
at the bottle's plane: fx / depth, the depth being the bottle's (the hand's) distance
along the optical axis. Otherwise it is the fluid strip's width over the bottle's length,
which a segmentation that rounds a shallow fill's ends makes too small (docs/qa.md,
"Image scale").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

SOURCE_CALIBRATION = "camera calibration"
SOURCE_STRIP_WIDTH = "strip width"
MIN_BOTTLE_DEPTH_M = 0.05
"""A bottle nearer the camera than this along its axis (or behind it) means the logged
pose is not this camera's: the calibration is not used."""


@dataclass(frozen=True, slots=True)
class ImageScale:
    """Pixels per centimetre in the decoded frames, and where the figure came from."""

    px_per_cm: float
    source: str  # SOURCE_CALIBRATION or SOURCE_STRIP_WIDTH

    def describe(self) -> str:
        return f"{self.px_per_cm:.2f} px/cm from the {self.source}"


def optical_axis(orientation_xyzw: Sequence[float]) -> np.ndarray:
    """The optical frame's z axis (the view direction) in the base frame."""
    x, y, z, w = (float(v) for v in orientation_xyzw)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm == 0.0:
        return np.full(3, math.nan)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def calibrated_scale(
    fx_px: float,
    calibration_width_px: int,
    image_width_px: int,
    camera_position_m: Sequence[float],
    camera_orientation_xyzw: Sequence[float],
    bottle_position_m: Sequence[float],
) -> ImageScale | None:
    """fx (rescaled from the calibration's width to the decoded frames') over the
    bottle's depth; None where the figures do not make a camera that sees the bottle."""
    if calibration_width_px <= 0 or image_width_px <= 0:
        return None
    fx_image_px = fx_px * image_width_px / calibration_width_px
    offset = np.asarray(bottle_position_m, float) - np.asarray(camera_position_m, float)
    depth_m = float(offset @ optical_axis(camera_orientation_xyzw))
    if not (math.isfinite(fx_image_px) and fx_image_px > 0 and depth_m >= MIN_BOTTLE_DEPTH_M):
        return None
    return ImageScale(fx_image_px / depth_m / 100.0, SOURCE_CALIBRATION)
