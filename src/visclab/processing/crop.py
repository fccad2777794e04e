"""One scale per dataset, one crop position per video, area resize + 0.5 threshold."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from visclab.formats.build_config import ProcessingConfig
from visclab.processing.errors import ProcessingError


@dataclass(frozen=True)
class CropResult:
    frames: np.ndarray  # (D, h, w) uint8 0/1
    window: np.ndarray  # (D, box h, box w) uint8 0/1: the crop before the resize
    box: tuple[int, int, int, int]  # x, y, w, h in the segmented image's pixels
    kept_fraction: float  # fluid pixels inside the box / all fluid pixels of the clip


def fluid_bbox(masks: np.ndarray) -> tuple[int, int, int, int] | None:
    """Bounding box (x, y, w, h) of the fluid over the whole clip, or None when empty."""
    union = np.asarray(masks).any(axis=0)
    rows = np.flatnonzero(union.any(axis=1))
    cols = np.flatnonzero(union.any(axis=0))
    if rows.size == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)


def resolve_scale(config: ProcessingConfig, masks: np.ndarray, source: str) -> ProcessingConfig:
    """Fill in the dataset's scale from this clip when the config has none.

    The fluid of a clip spans the bottle's inner length (the bottle lies on its side,
    half full), so pixels per cm = the width of the fluid over the clip / bottle length.
    """
    if config.pixels_per_cm is not None:
        return config
    box = fluid_bbox(masks)
    if box is None:
        raise ProcessingError(
            f"{source}: no fluid found in any frame, cannot derive the crop scale"
        )
    width_px = masks.shape[2]
    return config.model_copy(
        update={
            "pixels_per_cm": round(box[2] / config.bottle_length_cm, 4),
            "scale_reference_width_px": int(width_px),
        }
    )


MAX_CROP_PER_IMAGE = 8
"""A crop may exceed its image (zero padding) up to this many times its side."""


def crop_box(masks: np.ndarray, config: ProcessingConfig, source: str) -> tuple[int, int, int, int]:
    """The crop (x, y, w, h): fixed physical size, centred on the clip's fluid."""
    box = fluid_bbox(masks)
    if box is None:
        raise ProcessingError(f"{source}: no fluid found in any frame; check the segmentation")
    scale = config.scale_for_width(masks.shape[2])
    crop_w = max(round(config.crop_width_cm * scale), config.width // 4)
    crop_h = max(round(crop_w * config.height / config.width), 1)
    if crop_w > MAX_CROP_PER_IMAGE * masks.shape[2] or crop_h > MAX_CROP_PER_IMAGE * masks.shape[1]:
        raise ProcessingError(
            f"{source}: the crop would be {crop_w} x {crop_h} px in a {masks.shape[2]} x "
            f"{masks.shape[1]} px image: check pixels_per_cm and crop_width_cm in the config"
        )
    centre_x = box[0] + box[2] / 2
    centre_y = box[1] + box[3] / 2
    return round(centre_x - crop_w / 2), round(centre_y - crop_h / 2), crop_w, crop_h


def _window(masks: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """The box cut out of every frame, zero-padded where it leaves the image."""
    x, y, w, h = box
    depth, height, width = masks.shape
    out = np.zeros((depth, h, w), dtype=np.uint8)
    sx0, sy0 = max(x, 0), max(y, 0)
    sx1, sy1 = min(x + w, width), min(y + h, height)
    if sx1 > sx0 and sy1 > sy0:
        out[:, sy0 - y : sy1 - y, sx0 - x : sx1 - x] = masks[:, sy0:sy1, sx0:sx1]
    return out


def crop_and_resize(masks: np.ndarray, config: ProcessingConfig, source: str) -> CropResult:
    """(D, H, W) cleaned 0/1 masks → (D, h, w) stored frames, with the crop and its loss."""
    masks = (np.asarray(masks) > 0).astype(np.uint8)
    box = crop_box(masks, config, source)
    window = _window(masks, box)
    total = int(masks.sum(dtype=np.int64))
    kept = int(window.sum(dtype=np.int64))
    return CropResult(
        frames=_resize(window, config),
        window=window,
        box=box,
        kept_fraction=kept / total if total else 0.0,
    )


def crop_with_box(
    masks: np.ndarray, box: tuple[int, int, int, int], config: ProcessingConfig
) -> np.ndarray:
    """(D, H, W) 0/1 masks → (D, h, w) frames through a given crop box, as
    :func:`crop_and_resize` makes them (the live estimate's provisional windows)."""
    return _resize(_window((np.asarray(masks) > 0).astype(np.uint8), box), config)


def _resize(window: np.ndarray, config: ProcessingConfig) -> np.ndarray:
    size = (config.width, config.height)
    frames = np.empty((window.shape[0], config.height, config.width), dtype=np.uint8)
    for i, frame in enumerate(window):
        resized = cv2.resize(frame * np.uint8(255), size, interpolation=cv2.INTER_AREA)
        frames[i] = resized > 127  # area fraction ≥ 0.5
    return frames
