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

from visclab.masks.blobs import keep_fluid_strip
from visclab.masks.segmenters.base import Segmenter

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
        """The cut of step 3. The background's mean and the fluid's median come from the
        chroma's 256-bin histogram: the same numbers as ``chroma[chroma <= otsu].mean()``
        and ``np.median(chroma[chroma > otsu])`` (integer sums are exact in float64),
        without two boolean copies of the frame."""
        otsu, _ = cv2.threshold(chroma, 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        counts = _histogram(chroma)
        split = int(otsu) + 1  # chroma values <= otsu are the background
        background_count = int(counts[:split].sum())
        fluid_count = int(counts[split:].sum())
        if fluid_count == 0 or background_count == 0:
            return max(float(otsu), self.min_chroma)
        low = int(counts[:split] @ np.arange(split)) / background_count
        fluid_median = split + _histogram_median(counts[split:], fluid_count)
        cut = low + self.edge_fraction * (fluid_median - low)
        return max(cut, self.min_chroma)

    def segment(self, image_bgr: np.ndarray) -> np.ndarray:
        chroma = self.chroma(image_bgr)
        threshold = self.threshold(chroma)
        mask = (chroma > threshold).astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _KERNEL)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _KERNEL)
        return self.keep_strip(mask)

    def keep_strip(self, mask: np.ndarray) -> np.ndarray:
        """Step 4's last part: the fluid strip among the cleaned mask's components."""
        return keep_fluid_strip(mask, self.piece_fraction)


def _histogram(plane: np.ndarray) -> np.ndarray:
    """The 256-bin histogram of a uint8 plane as int64 counts. OpenCV's (~6 × numpy's
    ``bincount`` here) counts in float32, exact below 2**24 a bin, so larger planes use
    ``bincount``."""
    if plane.size >= 2**24:
        return np.bincount(plane.ravel(), minlength=256).astype(np.int64)
    return cv2.calcHist([plane], [0], None, [256], [0, 256]).ravel().astype(np.int64)


def _histogram_median(counts: np.ndarray, total: int) -> float:
    """``np.median`` of the values a histogram counts (bin i = value i): the middle value,
    or the mean of the two middle ones when ``total`` is even."""
    cumulative = np.cumsum(counts)
    upper = float(np.searchsorted(cumulative, total // 2, side="right"))
    if total % 2:
        return upper
    lower = float(np.searchsorted(cumulative, total // 2 - 1, side="right"))
    return (lower + upper) / 2
