"""Import the paper authors' mask videos (``<sample>_<rep>_Masks.avi``).

Each video is a binary mask (fluid white) in 3 channels with compression noise, 840 × 630:
threshold the brightest channel at ``config.mask_threshold``, take frames
``[offset_frames, offset_frames + frames)`` (the paper's trimmed clips are the first 150),
drop stray blobs (:mod:`.blobs`), then crop and resize as for logs (:mod:`.crop`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from visclab.formats.build_config import ProcessingConfig
from visclab.formats.dataset_manifest import VideoDetails
from visclab.masks.blobs import keep_fluid_strip_clip
from visclab.processing.crop import crop_and_resize, resolve_scale
from visclab.processing.errors import ProcessingError
from visclab.processing.labels import LabelMap
from visclab.processing.options import DEFAULT_OPTIONS, BuildOptions
from visclab.processing.runner import (
    CropFacts,
    ProcessedClip,
    ProcessedVideo,
    build_store,
    crop_facts,
    find_inputs,
    processed_video,
)
from visclab.processing.store import DatasetStore

MASK_PATTERNS = ("*_Masks.avi",)  # any case: visclab.storage.name_matches
MAX_GREY_FRACTION = 0.1
"""Most of a frame's pixels that may be grey (between the black and the white bands): the
paper's mask videos have none; a camera or noise video has most."""
GREY_BAND = (48, 207)


def _grey_fraction(plane: np.ndarray) -> float:
    """The share of ``plane``'s pixels in :data:`GREY_BAND` (neither black nor white)."""
    low, high = GREY_BAND
    return float(np.count_nonzero((plane >= low) & (plane <= high))) / plane.size


MIN_REGION_SHARE = 0.5
"""The largest white region holds at least this share of a frame's white pixels."""
MIN_REGION_SOLIDITY = 0.8
"""... and fills at least this share of its own outline (a fluid body has no riddled holes)."""
MIN_FRAME_OVERLAP = 0.5
"""Consecutive frames' white pixels overlap (IoU) at least this much: a fluid moves
little from one frame to the next, noise does not persist. Each a median over the clip;
docs/dataset-format.md gives the figures of the paper's mask videos and of noise."""
REGION_CHECK_EVERY = 5


def _region_problem(masks: list[np.ndarray]) -> str | None:
    """Why the binary frames are not one coherent fluid region, or None."""
    shares, solidities, overlaps = [], [], []
    previous = None
    for binary in masks[::REGION_CHECK_EVERY]:
        _, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        if areas.size == 0:
            shares.append(0.0)
            solidities.append(0.0)
        else:
            largest = (labels == 1 + int(np.argmax(areas))).astype(np.uint8)
            outlines, _ = cv2.findContours(largest, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            filled = np.zeros_like(largest)
            cv2.drawContours(filled, outlines, -1, 1, -1)
            shares.append(float(areas.max()) / float(areas.sum()))
            solidities.append(float(largest.sum()) / max(float(filled.sum()), 1.0))
        if previous is not None:
            union = np.count_nonzero(previous | binary)
            overlaps.append(np.count_nonzero(previous & binary) / union if union else 1.0)
        previous = binary
    checks = (
        ("the largest white region holds", np.median(shares), MIN_REGION_SHARE, "of the white"),
        ("the largest white region fills", np.median(solidities), MIN_REGION_SOLIDITY,
         "of its outline"),
        ("successive frames overlap by", np.median(overlaps) if overlaps else 1.0,
         MIN_FRAME_OVERLAP, "(IoU)"),
    )  # fmt: skip
    for what, value, limit, unit in checks:
        if value < limit:
            return f"{what} {value:.0%} {unit} (at least {limit:.0%}, median over the clip)"
    return None


def read_mask_video(path: Path, config: ProcessingConfig) -> np.ndarray:
    """The clip's binary masks (D, H, W) uint8 0/1 at the video's own resolution."""
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ProcessingError(f"{path}: cannot open the video (unreadable or not a video file)")
    needed = config.offset_frames + config.frames
    masks: list[np.ndarray] = []
    grey_fraction = 0.0
    try:
        index = 0
        while index < needed:
            ok, image = capture.read()
            if not ok:
                break
            if index >= config.offset_frames:
                plane = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
                grey_fraction = max(grey_fraction, _grey_fraction(plane))
                _, binary = cv2.threshold(plane, config.mask_threshold - 1, 1, cv2.THRESH_BINARY)
                masks.append(binary)
            index += 1
    finally:
        capture.release()
    if grey_fraction > MAX_GREY_FRACTION:
        raise ProcessingError(
            f"{path}: not a mask video: {grey_fraction:.0%} of a frame's pixels are neither "
            f"black nor white (at most {MAX_GREY_FRACTION:.0%}); a mask video is binary, the "
            "fluid white on black (give a segmented video, or the episode log)"
        )
    if index == 0:
        raise ProcessingError(f"{path}: no frame could be decoded (unreadable video)")
    if index < needed:
        raise ProcessingError(
            f"{path}: only {index} frames, need {needed} "
            f"(offset {config.offset_frames} + {config.frames})"
        )
    problem = _region_problem(masks)
    if problem is not None:
        raise ProcessingError(
            f"{path}: not a mask video: {problem}; a mask video shows one fluid region, "
            "white on black, that moves little from frame to frame"
        )
    return np.stack(masks)


def _process(
    path: Path, config: ProcessingConfig
) -> tuple[np.ndarray, ProcessingConfig, CropFacts]:
    masks = keep_fluid_strip_clip(read_mask_video(path, config), config.mask_piece_fraction)
    config = resolve_scale(config, masks, str(path))
    crop = crop_and_resize(masks, config, str(path))
    return crop.frames, config, crop_facts(masks, crop)


def clip_from_mask_video(path: Path | str, config: ProcessingConfig | None = None) -> np.ndarray:
    """One mask video processed as in a dataset: (D, h, w) uint8 0/1.

    Give a dataset's ``store.config`` to reproduce its scale; with a config without a
    scale the scale is derived from this video alone.
    """
    return processed_clip_from_mask_video(path, config).frames


def processed_clip_from_mask_video(
    path: Path | str, config: ProcessingConfig | None = None
) -> ProcessedClip:
    """:func:`clip_from_mask_video` with the surface motion its dataset entry would carry."""
    frames, _, facts = _process(Path(path), config or ProcessingConfig())
    return ProcessedClip(frames, facts.surface_motion_percent, facts.motion_problem)


def process_mask_video(path: Path, config: ProcessingConfig, labels: LabelMap) -> ProcessedVideo:
    """One input of :func:`import_masks` (a picklable worker via ``functools.partial``)."""
    label = labels.label(path)
    frames, config, facts = _process(path, config)
    details = VideoDetails(viscosity_provenance=label.provenance, labels=labels.spec)
    if label.concentration_percent is not None:
        details.glycerol_percent = label.concentration_percent
    return processed_video(
        path,
        frames,
        config,
        facts,
        details=details,
        id=path.stem,
        sample=label.sample,
        fluid_class=label.fluid_class,
        viscosity_cp=float(label.viscosity_cp),
        repetition=label.repetition,
        source_frame_start=config.offset_frames,
    )


def import_masks(
    inputs: Sequence[Path | str],
    out: Path | str,
    labels: str | Path = "paper",
    config: ProcessingConfig | None = None,
    options: BuildOptions = DEFAULT_OPTIONS,
) -> DatasetStore:
    """Build a dataset from mask videos (files or folders of ``*_Masks.avi``).

    Raises:
        ProcessingError: no inputs, ``out`` exists (without ``force``), nothing usable, a
            bad input under ``strict``, a bad label file.
    """
    sources = find_inputs(inputs, MASK_PATTERNS, "mask videos (*_Masks.avi)")
    label_map = LabelMap(labels)
    worker = functools.partial(process_mask_video, labels=label_map)
    return build_store(
        sources,
        Path(out),
        worker,
        config or ProcessingConfig(),
        options,
        kind="mask_videos",
    )
