"""Keep the fluid strip, drop stray blobs (gripper, lid, splashes, specks).

The bottle lies on its side, so the fluid is one horizontal strip. Per frame we keep the
largest connected component and every other component that is a sizeable piece of the
same strip (a segmentation that broke the strip in two): at least
``min_piece_fraction`` of the largest one's area and overlapping its rows. Small blobs
beside the strip (the lid at the bottle's end, the gripper's edges) fall below that
size and are dropped, with no per-file rectangles.
"""

from __future__ import annotations

import cv2
import numpy as np

MIN_PIECE_FRACTION = 0.2


def keep_fluid_strip(
    mask: np.ndarray, min_piece_fraction: float = MIN_PIECE_FRACTION
) -> np.ndarray:
    """One frame's binary mask (H, W) → the cleaned mask, uint8 0/1."""
    binary = (np.asarray(mask) > 0).astype(np.uint8)
    # Labelled inside the bounding box of the mask's pixels only (every component lies in
    # it), at a fraction of the frame's cost. The box starts on an even row and column:
    # OpenCV labels in 2 × 2 blocks from the image's origin, so only a box on the same
    # block grid numbers the components as the whole frame does (which decides a tie for
    # the largest).
    x, y, width, height = cv2.boundingRect(binary)
    if width == 0:
        return binary
    x, y, width, height = x - x % 2, y - y % 2, width + x % 2, height + y % 2
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        binary[y : y + height, x : x + width], connectivity=8
    )
    if count <= 2:  # one component
        return binary
    areas = stats[1:, cv2.CC_STAT_AREA]
    main = int(np.argmax(areas)) + 1
    top = stats[main, cv2.CC_STAT_TOP]
    bottom = top + stats[main, cv2.CC_STAT_HEIGHT]
    keep = np.zeros(count, dtype=np.uint8)
    keep[main] = 1
    for label in range(1, count):
        if label == main or stats[label, cv2.CC_STAT_AREA] < min_piece_fraction * areas.max():
            continue
        y0 = stats[label, cv2.CC_STAT_TOP]
        y1 = y0 + stats[label, cv2.CC_STAT_HEIGHT]
        keep[label] = min(y1, bottom) > max(y0, top)
    kept = np.zeros_like(binary)
    kept[y : y + height, x : x + width] = keep[labels]
    return kept


def keep_fluid_strip_clip(
    masks: np.ndarray, min_piece_fraction: float = MIN_PIECE_FRACTION
) -> np.ndarray:
    """:func:`keep_fluid_strip` on every frame of a (D, H, W) clip."""
    return np.stack([keep_fluid_strip(frame, min_piece_fraction) for frame in masks])
