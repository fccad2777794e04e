"""The surface-asymmetry measure of a mask sequence: how much the free surface rocks.

One function for real and simulated masks at any resolution (a % of the fluid strip's
length): the simulated lab is calibrated with it against the paper's real videos
(:mod:`visclab.sim.calibration`), and the clip head reads it as the clip's surface motion
(:func:`surface_motion_percent`, :mod:`visclab.models.clip_head`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visclab.formats.dataset_manifest import MOTION_STARTS
from visclab.masks.errors import MaskError

ASYMMETRY_FRAMES = 50
"""Frames after the push end over which :func:`surface_asymmetry` is taken ."""
MOTION_SPAN_FRAMES = ASYMMETRY_FRAMES
MOTION_FRAMES = MOTION_STARTS[-1] + MOTION_SPAN_FRAMES


@dataclass(frozen=True, slots=True)
class AsymmetryMeasurement:
    """What :func:`surface_asymmetry` found in one mask sequence."""

    difference_px: np.ndarray  # (n,) right-half minus left-half surface height per frame
    strip_length_px: int
    skipped_frames: int  # frames where a half held no fluid (left out of the std)

    @property
    def percent(self) -> float:
        """Standard deviation of the difference, in % of the fluid strip's length."""
        return float(100.0 * np.std(self.difference_px) / self.strip_length_px)


def surface_heights(window: np.ndarray) -> np.ndarray:
    """(n, L) the free surface's height per frame along the fluid strip, in pixels (minus
    the first fluid row of each column; NaN where a column holds no fluid). The strip
    spans the medians of the per-frame first and last fluid columns, so a stray speck
    beyond the bottle's ends does not stretch it.

    Raises:
        MaskError: no fluid, or a strip shorter than 10 pixels.
    """
    present = window.any(axis=1)  # (n, W)
    filled = present.any(axis=1)
    if not filled.any():
        raise MaskError("no fluid in any mask: check the masks are fluid = nonzero")
    first = np.argmax(present[filled], axis=1)
    last = window.shape[2] - 1 - np.argmax(present[filled][:, ::-1], axis=1)
    x0, x1 = int(np.median(first)), int(np.median(last)) + 1
    if x1 - x0 < 10:
        raise MaskError(f"the fluid strip is only {x1 - x0} px long: masks too small to measure")
    top = np.argmax(window, axis=1).astype(float)  # (n, W) first fluid row per column
    top[~present] = np.nan
    return -top[:, x0:x1]  # image rows grow downwards


def surface_asymmetry(
    masks: np.ndarray, push_end_frame: int = 0, frames: int = ASYMMETRY_FRAMES
) -> AsymmetryMeasurement:
    """How much the free surface rocks right after the push: the surface asymmetry.

    ``masks`` (T, H, W), fluid nonzero, the bottle lying horizontally; frames
    ``[push_end_frame, push_end_frame + frames)`` are measured (the paper's trimmed real
    clips start at the push end, so 0 for them; a log's push end from its robot state).
    Per frame the free-surface height of each column is minus its first fluid row
    (columns without fluid are left out); the strip spans the medians of the per-frame
    first and last fluid columns, and is split at its middle; the per-frame value is the
    mean height over the right half minus that over the left half. The result is the
    standard deviation of that value over the frames, as a % of the strip's length in
    pixels (so any resolution compares). Every fluid pixel counts (no blob selection):
    the real masks' stray specks are small and a still fluid reads ≈ 0.5 %.
    """
    if masks.ndim != 3:
        raise MaskError(f"need a mask sequence (T, H, W), got shape {masks.shape}")
    if push_end_frame < 0 or frames < 2:
        raise MaskError(f"push_end_frame {push_end_frame} must be ≥ 0 and frames {frames} ≥ 2")
    window = np.asarray(masks[push_end_frame : push_end_frame + frames]) > 0
    if window.shape[0] < frames:
        raise MaskError(
            f"mask sequence of {masks.shape[0]} frames is too short for {frames} frames "
            f"from frame {push_end_frame}"
        )
    height = surface_heights(window)
    length = height.shape[1]
    middle = length // 2
    left, right = height[:, :middle], height[:, middle:]
    usable = ~np.isnan(left).all(axis=1) & ~np.isnan(right).all(axis=1)
    if usable.sum() < 2:
        raise MaskError("fewer than 2 frames have fluid in both halves of the strip")
    with np.errstate(all="ignore"):
        difference = np.nanmean(right[usable], axis=1) - np.nanmean(left[usable], axis=1)
    return AsymmetryMeasurement(difference, length, int((~usable).sum()))


def surface_motion_percent(masks: np.ndarray) -> tuple[float, ...]:
    """The clip's surface motion: the standard deviation, over each span of
    :data:`MOTION_STARTS` (:data:`MOTION_SPAN_FRAMES` frames, frame 0 the clip's first),
    of the surface's first standing wave (:func:`surface_modes`, mode 1, % of the strip).

    Mode 1 is the end-to-end rocking that :func:`surface_asymmetry` reads too, without
    what the half-to-half difference also takes of the shorter antisymmetric waves
    (modes 3, 5, …), which a real segmentation's wobble fills as much as mode 1 once the
    fluid has calmed (docs/sim.md, "The surface's short waves"). Processing takes it on
    the segmented masks at their own resolution, before the crop is resized to the
    stored frames, whose 0/1 pixels round the surface to whole rows and tell the fluids
    apart less well (docs/models.md, "The surface motion").

    Raises:
        MaskError: fewer than :data:`MOTION_FRAMES` frames, or a span that cannot be
            measured (no fluid, a strip too short, fewer than 2 frames with fluid over
            half the strip).
    """
    if masks.ndim == 3 and masks.shape[0] < MOTION_FRAMES:
        raise MaskError(
            f"the clip's {masks.shape[0]} frames are too short for the surface motion "
            f"({MOTION_FRAMES} frames)"
        )
    spans = wave_spans_percent(masks[:MOTION_FRAMES], (1,), MOTION_STARTS, MOTION_SPAN_FRAMES)
    return tuple(round(float(v), 6) for v in spans[:, 0])


def wave_spans_percent(
    masks: np.ndarray, modes: tuple[int, ...], starts: tuple[int, ...], frames: int
) -> np.ndarray:
    """(len(starts), len(modes)) each of :func:`surface_modes`' waves' standard deviation
    over the ``frames`` frames from each of ``starts``, % of the strip.

    Raises:
        MaskError: as :func:`surface_modes`, or a span with fewer than 2 frames that hold
            fluid over half the strip.
    """
    waves = surface_modes(masks, modes)
    rows = []
    for start in starts:
        span = waves[start : start + frames]
        if np.count_nonzero(~np.isnan(span[:, 0])) < 2:
            raise MaskError(
                f"fewer than 2 frames from frame {start} hold fluid over half the strip"
            )
        rows.append(np.nanstd(span, axis=0))
    return np.array(rows)


def surface_modes(masks: np.ndarray, modes: tuple[int, ...]) -> np.ndarray:
    """(T, len(modes)) the free surface's shape along each standing wave cos(nπx/L) of
    the strip (x from its left end, L its length), per frame, as the RMS height of that
    component in % of the strip's length (NaN where fewer than half the columns hold
    fluid). Mode 1 is the end-to-end rocking :func:`surface_asymmetry` reads; the higher
    ones are shorter waves along the surface, fluid or segmentation, that it barely sees.

    Raises:
        MaskError: not a mask sequence, no fluid, a strip shorter than 10 pixels.
    """
    if masks.ndim != 3:
        raise MaskError(f"need a mask sequence (T, H, W), got shape {masks.shape}")
    height = surface_heights(np.asarray(masks) > 0)
    length = height.shape[1]
    x = (np.arange(length) + 0.5) / length
    result = np.full((len(height), len(modes)), np.nan)
    for frame, row in enumerate(height):
        columns = ~np.isnan(row)
        if columns.sum() <= length // 2:
            continue
        surface = row[columns] - row[columns].mean()
        for i, n in enumerate(modes):
            wave = np.cos(n * np.pi * x[columns])
            wave -= wave.mean()
            # The component's RMS over the columns: (h · ŵ) / √(columns).
            norm = float(np.sqrt(wave @ wave))
            if norm > 0:
                result[frame, i] = (surface @ wave) / norm / np.sqrt(columns.sum())
    return 100.0 * result / length
