"""The default segmenter: dyed fluid on a white background.

Per frame:

1. **Background colour**: the per-channel median of the frame (the white backdrop and
   grey table fill most of it). Dividing by it white-balances the frame, so the
   background becomes neutral whatever the lighting's tint.
2. **Distance from the background colour**: the chroma ``max(B, G, R) − min(B, G, R)`` of
   the balanced frame. White backdrop, grey table, the clear bottle's highlights and the
   dark grey gripper fingers are all neutral (chroma ≈ noise); the dyed fluid is not.
   Using chroma rather than brightness is what drops the dark gripper blobs.
3. **Automatic threshold**: Otsu splits the chroma histogram into background and fluid;
   the cut is then placed at ``edge_fraction`` (0.4) of the way from the background's
   mean to the fluid's median chroma, never below ``min_chroma`` (a frame with no fluid
   must not cut inside the noise). Below Otsu's cut because JPEG halves the chroma
   resolution and the bottle's outline greys the fluid's edge: at Otsu's cut the mask
   loses its rim (IoU 0.97 → 0.985 against the sim's truth at 640 × 480).
4. **Clean-up**: a 3 × 3 opening (specks) and closing (holes), then keep the fluid strip
   inside the bottle: the largest component and the pieces of it split off by the
   fingers (components overlapping its rows, ≥ ``piece_fraction`` of its area).
"""

from __future__ import annotations

import cv2
import numpy as np

from visclab.processing.blobs import keep_fluid_strip
from visclab.processing.segmenters.base import Segmenter

_KERNEL = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))


class ColorSegmenter(Segmenter):
    name = "color"

    def __init__(
        self, min_chroma: float = 12.0, piece_fraction: float = 0.02, edge_fraction: float = 0.4
    ) -> None:
        self.min_chroma = min_chroma
        self.piece_fraction = piece_fraction
        self.edge_fraction = edge_fraction

    def chroma(self, image_bgr: np.ndarray) -> np.ndarray:
        """The distance of every pixel from the background colour, uint8 (H, W)."""
        image = np.ascontiguousarray(image_bgr)
        sample = image[::4, ::4].reshape(-1, 3)
        background = np.median(sample, axis=0).astype(np.float64)
        gains = background.mean() / np.maximum(background, 1.0)
        balanced = cv2.transform(image, np.diag(gains))  # uint8, saturating
        blue, green, red = cv2.split(balanced)
        high = cv2.max(cv2.max(blue, green), red)
        low = cv2.min(cv2.min(blue, green), red)
        return cv2.subtract(high, low)

    def threshold(self, chroma: np.ndarray) -> float:
        otsu, _ = cv2.threshold(chroma, 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        background = chroma[chroma <= otsu]
        fluid = chroma[chroma > otsu]
        if fluid.size == 0 or background.size == 0:
            return max(float(otsu), self.min_chroma)
        low = float(background.mean())
        cut = low + self.edge_fraction * (float(np.median(fluid)) - low)
        return max(cut, self.min_chroma)

    def segment(self, image_bgr: np.ndarray) -> np.ndarray:
        chroma = self.chroma(image_bgr)
        threshold = self.threshold(chroma)
        mask = (chroma > threshold).astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _KERNEL)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _KERNEL)
        return keep_fluid_strip(mask, self.piece_fraction)
