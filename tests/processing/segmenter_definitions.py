"""The colour segmenter's threshold and fluid-strip rule written as their docstrings
define them: the oracles of the segmenter's property tests and the slower side of
``benchmarks/bench_segment.py``."""

from __future__ import annotations

import cv2
import numpy as np


def threshold_by_definition(segmenter, chroma: np.ndarray) -> float:
    """Step 3 of :mod:`visclab.masks.segmenters.color` from boolean selections."""
    otsu, _ = cv2.threshold(chroma, 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    background, fluid = chroma[chroma <= otsu], chroma[chroma > otsu]
    if fluid.size == 0 or background.size == 0:
        return max(float(otsu), segmenter.min_chroma)
    low = float(background.mean())
    return max(
        low + segmenter.edge_fraction * (float(np.median(fluid)) - low), segmenter.min_chroma
    )


def strip_by_definition(mask: np.ndarray, piece_fraction: float) -> np.ndarray:
    """:func:`visclab.masks.blobs.keep_fluid_strip` with every pixel labelled."""
    binary = (mask > 0).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if count <= 2:
        return binary
    areas = stats[1:, cv2.CC_STAT_AREA]
    main = int(np.argmax(areas)) + 1
    top, bottom = stats[main, cv2.CC_STAT_TOP], stats[main, cv2.CC_STAT_TOP] + stats[main, 3]
    keep = np.zeros(count, dtype=bool)
    keep[main] = True
    for label in range(1, count):
        y0, y1 = stats[label, cv2.CC_STAT_TOP], stats[label, cv2.CC_STAT_TOP] + stats[label, 3]
        big_enough = stats[label, cv2.CC_STAT_AREA] >= piece_fraction * areas.max()
        keep[label] |= big_enough and min(y1, bottom) > max(y0, top)
    return keep[labels].astype(np.uint8)
