"""Per-video statistics of a mask sequence: what a real segmentation shows.

One function for real and simulated mask videos at any resolution (every figure is
dimensionless or a % of the fluid strip's length), so a classifier on them can tell
whether the simulated lab's masks look real (``benchmarks/bench_sim_realism.py``):

- **raggedness**: the strip's outline length over that of its smoothed outline, minus 1
  (0 for a straight-edged strip);
- **surface jitter**: the free surface's frame-to-frame noise once the fluid is still
  (frames 90–149, 3–5 s after the push end): per column, the surface height minus the
  mean of the frames before and after it (a second difference, blind to slow sloshing),
  its standard deviation in % of the strip's length — the segmentation's noise floor;
- **fragments** and **holes** per frame: connected components beyond the largest, and
  background pockets enclosed by fluid;
- **fill ratio**: the largest component's area over its bounding box's; **aspect**: its
  area over the square of its length (how deep the fluid looks);
- the **surface-asymmetry series** over the whole clip (:func:`surface_asymmetry` over
  frames 0–149): its standard deviation over 0–49, 50–99 and 100–149, in % of the strip;
- the surface's **short waves** over the same spans: the free surface's shape along the
  strip's standing waves cos(nπx/L) of :data:`SHORT_WAVE_MODES`
  (:func:`~visclab.masks.surface.surface_modes`), each one's standard deviation over the
  span, their RMS in % of the strip — the shape changes along the surface that the
  end-to-end asymmetry does not see;
- the strip's fixed **profile** at rest (the mean mask over frames 90–149): the **grasp
  bulge**, the highest point over 30–75 % of the strip's length of its height profile
  smoothed over 5 % of the length, over the median height of 10–90 %, minus 1 (the
  squeezed bottle raises the fluid under the pads); and the **bottom rise**, how much
  higher the bottom edge lies at 75–85 % of the length than at 10–33 %, as a share of
  that median height (the bottle narrowing towards its shoulder).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from visclab.masks.surface import wave_spans_percent
from visclab.sim.calibration import surface_asymmetry
from visclab.sim.errors import SimError

CLIP_FRAMES = 150
"""The paper's trimmed clips: 150 frames from the push end."""
STILL_FRAMES = (90, 150)
"""Frames (3–5 s at 30 fps) where every fluid of the set has come to rest."""
ASYMMETRY_SPANS = ((0, 50), (50, 100), (100, 150))
SHORT_WAVE_MODES = (2, 3, 4)
SMOOTHING_FRACTION = 0.03
"""σ of the smoothed outline, as a fraction of the strip's length."""
FRAME_STEP = 3
"""Every third frame is enough for the per-frame shape statistics (and a third the cost)."""


@dataclass(frozen=True, slots=True)
class MaskStatistics:
    """What :func:`mask_statistics` found in one mask video."""

    raggedness: float
    surface_jitter_percent: float
    fragments_per_frame: float
    holes_per_frame: float
    fill_ratio: float
    aspect: float
    asymmetry_early_percent: float
    asymmetry_middle_percent: float
    asymmetry_late_percent: float
    short_waves_early_percent: float
    short_waves_middle_percent: float
    short_waves_late_percent: float
    grasp_bulge: float
    bottom_rise: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def features(self) -> np.ndarray:
        """The statistics as a classifier reads them: logs of the scale-like ones."""
        values = self.to_dict()
        return np.array(
            [
                np.log(values[name] + FEATURE_FLOORS[name])
                if name in FEATURE_FLOORS
                else values[name]
                for name in FEATURE_NAMES
            ]
        )


# The five real mask videos' mean statistics (strip blobs dropped as the import does),
# which the simulated lab's outline nuisances are calibrated to: docs/sim.md, "Masks that
# look real".
REAL_MEAN_RAGGEDNESS = 0.0360
REAL_MEAN_SURFACE_JITTER_PERCENT = 0.2176
REAL_MEAN_FILL_RATIO = 0.7356

FEATURE_NAMES = tuple(MaskStatistics.__dataclass_fields__)
FEATURE_FLOORS = {
    "raggedness": 0.002,
    "surface_jitter_percent": 0.01,
    "fragments_per_frame": 0.01,
    "holes_per_frame": 0.01,
    "asymmetry_early_percent": 0.05,
    "asymmetry_middle_percent": 0.05,
    "asymmetry_late_percent": 0.05,
    "short_waves_early_percent": 0.01,
    "short_waves_middle_percent": 0.01,
    "short_waves_late_percent": 0.01,
}
"""Added before the log so a zero reads as a finite floor (about the smallest measurable)."""


def _strip_region(masks: np.ndarray) -> np.ndarray:
    """The sequence cropped to where any frame has fluid, with a 4-pixel border."""
    any_fluid = masks.any(axis=0)
    rows = np.nonzero(any_fluid.any(axis=1))[0]
    cols = np.nonzero(any_fluid.any(axis=0))[0]
    if rows.size == 0:
        raise SimError("no fluid in any mask: check the masks are fluid = nonzero")
    crop = masks[:, rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    return np.pad(crop, ((0, 0), (4, 4), (4, 4)))


def _outline_px(mask: np.ndarray) -> float:
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return float(sum(cv2.arcLength(c, True) for c in contours))


def _frame_shape(frame: np.ndarray) -> tuple[float, int, int, float, float, float] | None:
    """(raggedness, fragments, holes, fill ratio, aspect, length px) of one frame."""
    binary = frame.astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if count <= 1:
        return None
    main = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    strip = (labels == main).astype(np.uint8)
    width, height, area = stats[main][2:]
    sigma = max(1.0, SMOOTHING_FRACTION * width)
    smooth = (cv2.GaussianBlur(strip.astype(np.float32), (0, 0), sigma) > 0.5).astype(np.uint8)
    smooth_outline = _outline_px(smooth)
    raggedness = _outline_px(strip) / smooth_outline - 1.0 if smooth_outline > 0 else 0.0
    _contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    holes = 0 if hierarchy is None else int((hierarchy[0][:, 3] >= 0).sum())
    fill = float(area) / float(width * height)
    aspect = float(area) / float(width) ** 2
    return raggedness, count - 2, holes, fill, aspect, float(width)


def _surface_jitter_percent(masks: np.ndarray, length_px: float) -> float:
    """The still fluid's surface noise, see the module docstring."""
    still = masks[STILL_FRAMES[0] : STILL_FRAMES[1]]
    present = still.any(axis=1)  # (n, W)
    columns = present.all(axis=0)
    if columns.sum() < 10:
        raise SimError("fewer than 10 columns hold fluid in every still frame")
    index = np.nonzero(columns)[0]
    inner = index[int(0.05 * index.size) : int(0.95 * index.size) + 1]
    top = np.argmax(still[:, :, inner], axis=1).astype(float)  # (n, columns)
    residual = top[1:-1] - 0.5 * (top[:-2] + top[2:])
    # The second difference of white noise has variance 1.5 σ².
    return float(100.0 * np.std(residual) / np.sqrt(1.5) / length_px)


PROFILE_SPAN = (0.10, 0.90)
"""The stretch of the strip (fractions of its length from the left end) whose median
height is the reference of :func:`_profile`: clear of the rounded ends."""
PROFILE_BULGE_SPAN = (0.30, 0.75)
"""Where the grasp bulge is looked for (the hand holds the bottle near its middle)."""
PROFILE_SMOOTHING_FRACTION = 0.05
"""σ of the height profile's smoothing before the bulge is read, a fraction of the
length: the bulge is some 0.15 of the length wide, the outline's bumps far narrower."""
PROFILE_BOTTOM = ((0.10, 0.33), (0.75, 0.85))


def _profile(clip: np.ndarray) -> tuple[float, float]:
    """(grasp bulge, bottom rise) of the mean mask over :data:`STILL_FRAMES`."""
    mean = clip[STILL_FRAMES[0] : STILL_FRAMES[1]].mean(axis=0) > 0.5
    present = mean.any(axis=0)
    columns = np.nonzero(present)[0]
    if columns.size < 20:
        raise SimError("the still fluid's mean mask spans fewer than 20 columns")
    start, length = columns[0], columns[-1] - columns[0] + 1
    fraction = (np.arange(mean.shape[1]) - start) / length
    height = mean.sum(axis=0).astype(np.float32)
    bottom = np.where(present, mean.shape[0] - 1 - np.argmax(mean[::-1], axis=0), np.nan)

    def where(span: tuple[float, float]) -> np.ndarray:
        return present & (fraction >= span[0]) & (fraction < span[1])

    reference = float(np.median(height[where(PROFILE_SPAN)]))
    if reference <= 0:
        raise SimError("the still fluid has no height clear of the strip's ends")
    sigma = max(1.0, PROFILE_SMOOTHING_FRACTION * length)
    smooth = cv2.GaussianBlur(height[None, :], (0, 0), sigma).ravel()
    bulge = float(smooth[where(PROFILE_BULGE_SPAN)].max()) / reference - 1.0
    near, far = (float(np.nanmedian(bottom[where(span)])) for span in PROFILE_BOTTOM)
    return bulge, (near - far) / reference


def mask_statistics(masks: np.ndarray) -> MaskStatistics:
    """The statistics of a mask video (T, H, W), fluid nonzero, frame 0 at the push end.

    Raises:
        SimError: fewer than :data:`CLIP_FRAMES` frames, or no measurable fluid strip.
    """
    if masks.ndim != 3 or masks.shape[0] < CLIP_FRAMES:
        raise SimError(
            f"need a mask video (T, H, W) of ≥ {CLIP_FRAMES} frames, got shape {masks.shape}"
        )
    clip = _strip_region(np.asarray(masks[:CLIP_FRAMES]) > 0)
    shapes = [s for s in (_frame_shape(f) for f in clip[::FRAME_STEP]) if s is not None]
    if len(shapes) < 2:
        raise SimError("fewer than 2 frames hold fluid")
    table = np.array(shapes)
    length_px = float(np.median(table[:, 5]))
    spans = [
        surface_asymmetry(clip, start, stop - start).percent for start, stop in ASYMMETRY_SPANS
    ]
    starts = tuple(start for start, _stop in ASYMMETRY_SPANS)
    span_frames = ASYMMETRY_SPANS[0][1] - ASYMMETRY_SPANS[0][0]
    waves = wave_spans_percent(clip, SHORT_WAVE_MODES, starts, span_frames)
    short_waves = [float(v) for v in np.sqrt(np.mean(waves**2, axis=1))]
    bulge, rise = _profile(clip)
    return MaskStatistics(
        raggedness=float(np.median(table[:, 0])),
        surface_jitter_percent=_surface_jitter_percent(clip, length_px),
        fragments_per_frame=float(np.mean(table[:, 1])),
        holes_per_frame=float(np.mean(table[:, 2])),
        fill_ratio=float(np.median(table[:, 3])),
        aspect=float(np.median(table[:, 4])),
        asymmetry_early_percent=spans[0],
        asymmetry_middle_percent=spans[1],
        asymmetry_late_percent=spans[2],
        short_waves_early_percent=short_waves[0],
        short_waves_middle_percent=short_waves[1],
        short_waves_late_percent=short_waves[2],
        grasp_bulge=bulge,
        bottom_rise=rise,
    )
