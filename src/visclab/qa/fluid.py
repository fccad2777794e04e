"""The fluid strip of one frame, measured with the processing's colour segmenter."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visclab.masks.segmenters.color import ColorSegmenter

_SEGMENTER = ColorSegmenter()


@dataclass(frozen=True, slots=True)
class FluidStrip:
    """Where the fluid is in one (reduced) frame, in its pixels."""

    area_px: int
    x_min: int
    x_max: int
    y_min: int
    y_max: int
    touches_edge: bool  # the strip reaches the image border: part of it may be outside
    tilt: float  # slope of the fluid's top edge, rows per column

    @property
    def x_center(self) -> float:
        """Middle of the strip's span: the bottle's position (sloshing moves the fluid
        inside the span, not the span's ends)."""
        return (self.x_min + self.x_max) / 2.0

    @property
    def width_px(self) -> int:
        return self.x_max - self.x_min + 1


def measure_strip(image_bgr: np.ndarray) -> FluidStrip | None:
    mask = _SEGMENTER.segment(image_bgr)
    columns = np.flatnonzero(mask.any(axis=0))
    if columns.size < 3:
        return None
    rows = np.flatnonzero(mask.any(axis=1))
    height, width = mask.shape
    top = np.argmax(mask[:, columns] > 0, axis=0).astype(np.float64)
    x = columns.astype(np.float64)
    x_centered = x - x.mean()
    tilt = float((x_centered * (top - top.mean())).sum() / max((x_centered**2).sum(), 1e-9))
    x0, x1, y0, y1 = int(columns[0]), int(columns[-1]), int(rows[0]), int(rows[-1])
    return FluidStrip(
        area_px=int(mask.sum()),
        x_min=x0,
        x_max=x1,
        y_min=y0,
        y_max=y1,
        touches_edge=x0 == 0 or y0 == 0 or x1 == width - 1 or y1 == height - 1,
        tilt=tilt,
    )
