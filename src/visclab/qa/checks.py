"""The per-episode QA checks: each reads the episode and returns one measurement.

A check returns a :class:`Measure`: the value, the limit as text, whether it is within
the limit, and a detail for people. A value that cannot be measured (a missing event,
no fluid found) is NaN and not within the limit: QA cannot vouch for the episode.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from visclab.formats.log_schema import EVENT_FRAME_DROPPED
from visclab.qa.episode import AFTER_PUSH_S, STRIP_WINDOW_S, Episode
from visclab.qa.fluid import FluidStrip
from visclab.robot_model.safety import min_jerk_fraction, min_jerk_peaks

CLIP_FRAMES = 150
"""D of the paper: the frames a dataset takes after the push end."""
ONSET_FRACTION = 0.2
"""Clock alignment compares when the hand and the fluid strip have covered this share of
the push: mid-acceleration, where both move fast and a time offset shows clearly."""
CROP_WIDTH_CM = 22.0
"""The dataset crop's scene width (``ProcessingConfig.crop_width_cm``)."""


@dataclass(frozen=True)
class Measure:
    value: float
    limit: str
    ok: bool
    detail: str = ""


def _at_most(value: float, limit: float, unit: str, detail: str = "") -> Measure:
    ok = math.isfinite(value) and value <= limit
    return Measure(float(value), f"≤ {limit:g} {unit}".rstrip(), ok, detail)


def _at_least(value: float, limit: float, unit: str, detail: str = "") -> Measure:
    ok = math.isfinite(value) and value >= limit
    return Measure(float(value), f"≥ {limit:g} {unit}".rstrip(), ok, detail)


def _missing(limit: str, what: str) -> Measure:
    return Measure(math.nan, limit, False, f"cannot measure: {what}")


def _push_window(ep: Episode) -> tuple[int, int] | None:
    """From the motion's onset (QA's t = 0) to the detected push end."""
    start, end = ep.motion_start_ns, ep.push_end_ns
    if start is None or end is None or end <= start:
        return None
    return start, end


def _push_line(ep: Episode) -> np.ndarray:
    """The commanded push's direction (unit vector in the base frame)."""
    commanded = np.asarray(ep.motion.push_displacement_m, dtype=float)
    return commanded / np.linalg.norm(commanded)


def push_displacement(ep: Episode) -> Measure:
    """|achieved − commanded| along the push line; off the line is the tracking check's."""
    limit = ep.limits.push_displacement_tolerance_m
    window = _push_window(ep)
    if window is None:
        return _missing(f"≤ {limit:g} m", "no push_start/push_end events")
    achieved = ep.position_at(window[1]) - ep.position_at(window[0])
    commanded = float(np.linalg.norm(ep.motion.push_displacement_m))
    along = float(achieved @ _push_line(ep))
    detail = f"achieved {along:.4f} m of {commanded:.4f} m commanded along the push"
    return _at_most(round(abs(along - commanded), 6), limit, "m", detail)


MOTION_BANDWIDTH_HZ = 10.0
"""The hand's path is judged up to this frequency, whatever the state rate (docs/qa.md,
"Motion at any state rate"): a minimum-jerk push has its content well below it, a missed
1 kHz command far above it."""
RESAMPLE_STEP_NS = 1_000_000
"""The uniform grid the path is put on before smoothing: as fine as the finest state rate
(franky's 1 kHz), so no rate loses a sample to it."""


def _smoothed_path(ep: Episode, window: tuple[int, int]) -> tuple[np.ndarray, np.ndarray] | None:
    """The hand's position on a uniform grid over ``window`` (linear between states), low-
    passed by a Gaussian of −3 dB at :data:`MOTION_BANDWIDTH_HZ` (zero phase, no ringing);
    the states up to 4 σ either side are used, beyond them the nearest is held. None with
    fewer than 5 states in the window."""
    sigma_ns = math.sqrt(math.log(2.0)) / (2.0 * math.pi * MOTION_BANDWIDTH_HZ) * 1e9
    half = math.ceil(4.0 * sigma_ns / RESAMPLE_STEP_NS)
    margin_ns = half * RESAMPLE_STEP_NS
    if int(ep.state_mask(*window).sum()) < 5:
        return None
    mask = ep.state_mask(window[0] - margin_ns, window[1] + margin_ns)
    t = ep.inputs.state_time_ns[mask]
    p = ep.inputs.ee_position_m[mask]
    grid = np.arange(window[0] - margin_ns, window[1] + margin_ns + 1, RESAMPLE_STEP_NS)
    offsets = np.arange(-half, half + 1) * RESAMPLE_STEP_NS
    kernel = np.exp(-0.5 * (offsets / sigma_ns) ** 2)
    kernel /= kernel.sum()
    rel_t, rel_grid = (t - grid[0]).astype(np.float64), (grid - grid[0]).astype(np.float64)
    smoothed = np.stack(
        [np.convolve(np.interp(rel_grid, rel_t, p[:, k]), kernel, mode="valid") for k in range(3)],
        axis=1,
    )
    return grid[half:-half], smoothed


def _speeds_and_accelerations(ep: Episode, window: tuple[int, int]) -> tuple[float, float]:
    """Peak speed and acceleration of the low-passed path (:func:`_smoothed_path`) in the
    window: the same push reads the same at 100 Hz and at 1 kHz."""
    path = _smoothed_path(ep, window)
    if path is None:
        return math.nan, math.nan
    step_s = RESAMPLE_STEP_NS * 1e-9
    velocity = np.gradient(path[1], step_s, axis=0)
    acceleration = np.gradient(velocity, step_s, axis=0)
    return float(np.linalg.norm(velocity, axis=1).max()), float(
        np.linalg.norm(acceleration[1:-1], axis=1).max()
    )


def _planned_peaks(ep: Episode) -> tuple[float, float]:
    distance = float(np.linalg.norm(ep.motion.push_displacement_m))
    speed, acceleration, _ = min_jerk_peaks(distance, ep.motion.push_duration_s)
    return speed, acceleration


def _peak_ratio(ep: Episode, which: int, unit: str) -> Measure:
    """Measured peak over the plan's: ``which`` 0 = speed, 1 = acceleration."""
    limits = (ep.limits.peak_speed_ratio, ep.limits.peak_acceleration_ratio)
    limit = limits[which]
    window = _push_window(ep)
    if window is None:
        return _missing(f"≤ {limit:g} × plan", "no push_start/push_end events")
    measured = _speeds_and_accelerations(ep, window)[which]
    planned = _planned_peaks(ep)[which]
    detail = f"peak {measured:.3f} {unit}, plan {planned:.3f} {unit}"
    return _at_most(round(measured / planned, 4), limit, "× plan", detail)


def peak_speed(ep: Episode) -> Measure:
    return _peak_ratio(ep, 0, "m/s")


def peak_acceleration(ep: Episode) -> Measure:
    return _peak_ratio(ep, 1, "m/s²")


def tracking_error(ep: Episode) -> Measure:
    """Largest distance of the hand from the straight push line (the commanded direction
    through where the push started). An impedance-controlled hand lags its time-indexed
    plan by centimetres along the line: that is no error here (the displacement and peak
    checks judge the motion along the line); what is judged is the path leaving the line,
    of which the controller itself gives only the held bottle's sag (docs/qa.md)."""
    limit = ep.limits.tracking_error_m
    window = _push_window(ep)
    if window is None:
        return _missing(f"≤ {limit:g} m", "no push_start/push_end events")
    mask = ep.state_mask(*window)
    if not mask.any():
        return _missing(f"≤ {limit:g} m", "no robot state during the push")
    offsets = ep.inputs.ee_position_m[mask] - ep.position_at(window[0])
    line = _push_line(ep)
    across = offsets - np.outer(offsets @ line, line)
    distance = np.linalg.norm(across, axis=1)
    worst = int(np.argmax(distance))
    detail = (
        f"off the line by ({across[worst][0]:+.4f}, {across[worst][1]:+.4f}, "
        f"{across[worst][2]:+.4f}) m at {offsets[worst] @ line:.3f} m along; "
        f"{_largest_lag_m(ep, window):.3f} m largest lag behind the plan"
    )
    return _at_most(round(float(distance[worst]), 6), limit, "m", detail)


def _largest_lag_m(ep: Episode, window: tuple[int, int]) -> float:
    """How far the hand fell behind the time-indexed minimum-jerk plan along the line
    during the planned duration (for people: a lag is no error)."""
    end = window[0] + int(ep.motion.push_duration_s * 1e9)
    mask = ep.state_mask(window[0], end)
    t_s = (ep.inputs.state_time_ns[mask] - window[0]) * 1e-9
    fraction = np.array([min_jerk_fraction(t / ep.motion.push_duration_s) for t in t_s])
    planned = fraction * float(np.linalg.norm(ep.motion.push_displacement_m))
    along = (ep.inputs.ee_position_m[mask] - ep.position_at(window[0])) @ _push_line(ep)
    return float(np.max(planned - along, initial=0.0))


def settle_still(ep: Episode) -> Measure:
    limit = ep.limits.settle_motion_m
    end, settle = ep.push_end_ns, ep.settle_end_ns
    if end is None or settle is None:
        return _missing(f"≤ {limit:g} m", "no push_end event")
    mask = ep.state_mask(end, settle)
    if not mask.any():
        return _missing(f"≤ {limit:g} m", "no robot state during the settle")
    rest = ep.position_at(end)
    travel = float(np.linalg.norm(ep.inputs.ee_position_m[mask] - rest, axis=1).max())
    return _at_most(round(travel, 6), limit, "m")


def _held_mask(ep: Episode) -> np.ndarray | None:
    """From the grasp closing to the settle end (the ``released`` event comes once the
    fingers have opened, so the hold is judged up to the command to release)."""
    closed, settled = ep.grasp_closed_ns, ep.settle_end_ns
    if closed is None or settled is None:
        return None
    t = ep.inputs.state_time_ns
    return (t >= closed) & (t < settled)


def force_held(ep: Episode) -> Measure:
    required = ep.limits.grasp_force_fraction * ep.motion.grasp_force_n
    mask = _held_mask(ep)
    if mask is None or not mask.any():
        return _missing(f"≥ {required:g} N", "no grasp_closed event")
    force = np.where(ep.inputs.grasped[mask], ep.inputs.grasp_force_n[mask], 0.0)
    lost = int((~ep.inputs.grasped[mask]).sum())
    detail = f"protocol {ep.motion.grasp_force_n:g} N" + (
        f"; not grasped in {lost} samples" if lost else ""
    )
    return _at_least(float(np.nanmin(force)), required, "N", detail)


def gripper_width(ep: Episode) -> Measure:
    limit = ep.limits.grasp_width_change_m
    mask = _held_mask(ep)
    if mask is None or not mask.any():
        return _missing(f"≤ {limit:g} m", "no grasp_closed event")
    width = ep.inputs.gripper_width_m[mask]
    change = float(np.nanmax(np.abs(width - width[0])))
    if width[0] < ep.motion.min_grasped_width_m:
        return Measure(
            change, f"≤ {limit:g} m", False, f"width {width[0]:.4f} m at the grasp: no bottle"
        )
    return _at_most(round(change, 6), limit, "m", f"width {width[0]:.4f} m at the grasp")


def slip(ep: Episode) -> Measure:
    """How far the bottle moved against the hand over the push, in the image plane.

    Image x is compared with base x as magnitudes (a camera on the robot's other side
    mirrors it), image y (down) with base z (up), both through the image scale: a bottle
    sliding down in the fingers shows even when the push along x looks perfect.
    """
    limit = ep.limits.slip_cm
    window = _push_window(ep)
    image_scale = ep.image_scale
    before, after = ep.before_push_position(), ep.after_push_position()
    if window is None or image_scale is None or before is None or after is None:
        return _missing(f"≤ {limit:g} cm", "no fluid before or after the push")
    scale = image_scale.px_per_cm
    hand_m = ep.position_at(window[1]) - ep.position_at(window[0])
    hand_x_cm, hand_up_cm = abs(float(hand_m[0])) * 100, float(hand_m[2]) * 100
    strip_x_cm = abs(after[0] - before[0]) / scale
    strip_up_cm = -(after[1] - before[1]) / scale
    along_cm, vertical_cm = strip_x_cm - hand_x_cm, strip_up_cm - hand_up_cm
    detail = (
        f"fluid moved {strip_x_cm:.2f} cm along, {strip_up_cm:+.2f} cm up; hand {hand_x_cm:.2f} "
        f"cm, {hand_up_cm:+.2f} cm ({image_scale.describe()}): slipped {abs(along_cm):.2f} cm "
        f"{'ahead' if along_cm > 0 else 'behind'}, {abs(vertical_cm):.2f} cm "
        f"{'up' if vertical_cm > 0 else 'down'}"
    )
    return _at_most(round(math.hypot(along_cm, vertical_cm), 4), limit, "cm", detail)


def settle_creep(ep: Episode) -> Measure:
    limit = ep.limits.settle_creep_cm
    scale, end, settle = ep.image_scale, ep.push_end_ns, ep.settle_end_ns
    after = ep.after_push_center()
    if scale is None or end is None or settle is None or after is None:
        return _missing(f"≤ {limit:g} cm", "no fluid after the push")
    last = ep.strip_center(settle - int(0.4e9), settle)
    if last is None:
        return _missing(f"≤ {limit:g} cm", "no fluid at the settle end")
    creep_cm = round(abs(last - after) / scale.px_per_cm, 4)
    return _at_most(creep_cm, limit, "cm", scale.describe())


def _index_gaps(indices: np.ndarray, times_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(indices, kind="stable")
    times = times_ns[order].astype(np.float64)
    return np.diff(indices[order]), np.diff(times)


def _frame_index_gaps(ep: Episode) -> tuple[np.ndarray, np.ndarray]:
    return _index_gaps(ep.inputs.frame_index, ep.inputs.frame_time_ns)


def _dropped(indices: np.ndarray, times_ns: np.ndarray, reported: int, limit: int) -> Measure:
    steps, _ = _index_gaps(indices, times_ns)
    missing = int(np.clip(steps - 1, 0, None).sum())
    dropped = max(missing, reported)
    detail = f"{missing} frame numbers missing, {reported} frame_dropped events"
    return _at_most(dropped, limit, "", detail)


def _jitter(indices: np.ndarray, times_ns: np.ndarray, period_ns: float, limit: float) -> Measure:
    steps, intervals = _index_gaps(indices, times_ns)
    if intervals.size < 2:
        return _missing(f"≤ {limit:g} ms", "fewer than 3 frames")
    deviation_ms = np.abs(intervals - steps * period_ns) * 1e-6
    p99 = float(np.percentile(deviation_ms, 99))
    detail = f"worst {deviation_ms.max():.2f} ms"
    return _at_most(round(p99, 4), limit, "ms", detail)


def _largest_gap(times_ns: np.ndarray, limit: float) -> Measure:
    times = np.sort(times_ns)
    if times.size < 2:
        return _missing(f"≤ {limit:g} s", "fewer than 2 frames")
    gap = float(np.diff(times).max()) * 1e-9
    return _at_most(round(gap, 6), limit, "s")


def _further_prefix(ep: Episode) -> tuple[str, ...]:
    return tuple(f"camera {name}: " for name in ep.inputs.further_cameras)


def frames_dropped(ep: Episode) -> Measure:
    further = _further_prefix(ep)  # a further camera's drops are its own check's
    reported = sum(
        1
        for e in ep.inputs.events
        if e.name == EVENT_FRAME_DROPPED and not (further and e.detail.startswith(further))
    )
    indices = ep.inputs.frame_index
    return _dropped(indices, ep.inputs.frame_time_ns, reported, ep.limits.max_dropped_frames)


def frame_jitter(ep: Episode) -> Measure:
    limit = ep.limits.frame_jitter_p99_ms
    return _jitter(ep.inputs.frame_index, ep.inputs.frame_time_ns, ep.period_ns, limit)


def largest_gap(ep: Episode) -> Measure:
    return _largest_gap(ep.inputs.frame_time_ns, ep.limits.largest_gap_s)


FURTHER_CAMERA_CHECKS = (
    "camera.frames_dropped",
    "camera.frame_jitter",
    "camera.largest_gap",
    "timing.frames_after_push",
)
"""The checks each further camera of an episode gets, as ``<group>.<camera>.<check>``
(``camera.wide.frames_dropped``…), judged with the primary camera's limit and severity
of the same check."""


def further_camera_checks(ep: Episode) -> list[tuple[str, str, Measure]]:
    """Each further camera's timing checks: (its check name, the check whose limit and
    severity it shares, the measure), camera by camera."""
    results: list[tuple[str, str, Measure]] = []
    limits = ep.limits
    for name, frames in ep.inputs.further_cameras.items():
        prefix = f"camera {name}: "
        reported = sum(
            1
            for e in ep.inputs.events
            if e.name == EVENT_FRAME_DROPPED and e.detail.startswith(prefix)
        )
        fps = ep.inputs.metadata.camera_fps_of(name) or ep.fps
        measures = {
            "camera.frames_dropped": _dropped(
                frames.index, frames.time_ns, reported, limits.max_dropped_frames
            ),
            "camera.frame_jitter": _jitter(
                frames.index, frames.time_ns, 1e9 / fps, limits.frame_jitter_p99_ms
            ),
            "camera.largest_gap": _largest_gap(frames.time_ns, limits.largest_gap_s),
            "timing.frames_after_push": _frames_after_push(ep, frames.time_ns),
        }
        for check in FURTHER_CAMERA_CHECKS:
            group, what = check.split(".", 1)
            results.append((f"{group}.{name}.{what}", check, measures[check]))
    return results


def brightness_drift(ep: Episode) -> Measure:
    brightness = np.asarray([f.brightness for f in ep.inputs.frames])
    median = float(np.median(brightness))
    if median <= 0:
        return _missing(f"≤ {ep.limits.brightness_drift_fraction:g}", "every frame is black")
    drift = float(brightness.max() - brightness.min()) / median
    darkest = ep.inputs.frames[int(np.argmin(brightness))].index
    detail = f"mean grey {brightness.min():.1f}-{brightness.max():.1f}, darkest frame {darkest}"
    return _at_most(round(drift, 4), ep.limits.brightness_drift_fraction, "", detail)


def fluid_in_clip(ep: Episode) -> Measure:
    """Every clip frame: fluid found, away from the image edge, narrower than the crop,
    its area within the tolerance of the clip's median (an occluder or the lid shows)."""
    limits = ep.limits
    clip = ep.clip_frames(CLIP_FRAMES)
    if not clip:
        return _missing(f"≤ {limits.max_bad_clip_frames} frames", "no frames after the push")
    areas = [f.strip.area_px for f in clip if f.strip is not None]
    median_area = float(np.median(areas)) if areas else 0.0
    scale = ep.px_per_cm
    crop_px = CROP_WIDTH_CM * scale if scale is not None else math.inf
    problems: dict[str, list[int]] = {}
    for frame in clip:
        strip = frame.strip
        if strip is None:
            reason = "no fluid"
        elif strip.touches_edge:
            reason = "fluid at the image edge"
        elif strip.width_px > crop_px:
            reason = "fluid wider than the crop"
        elif abs(strip.area_px - median_area) > limits.fluid_area_tolerance_fraction * median_area:
            reason = "fluid area off"
        else:
            continue
        problems.setdefault(reason, []).append(frame.index)
    bad = sum(len(v) for v in problems.values())
    detail = "; ".join(
        f"{reason} in {len(frames)} frame(s) from {frames[0]}"
        for reason, frames in problems.items()
    )
    if len(clip) < CLIP_FRAMES:
        detail = f"{len(clip)} clip frames; " + detail
    return _at_most(bad, limits.max_bad_clip_frames, "frames", detail.strip("; "))


def state_rate(ep: Episode) -> Measure:
    t = ep.inputs.state_time_ns
    duration_s = float(t[-1] - t[0]) * 1e-9
    rate = (t.size - 1) / duration_s if duration_s > 0 else math.nan
    return _at_least(round(rate, 3), ep.limits.min_state_rate_hz, "Hz")


def frames_after_push(ep: Episode) -> Measure:
    return _frames_after_push(ep, ep.inputs.frame_time_ns)


def _frames_after_push(ep: Episode, times: np.ndarray) -> Measure:
    limit = ep.limits.min_frames_after_push
    end, settle = ep.push_end_ns, ep.settle_end_ns
    if end is None or settle is None:
        return _missing(f"≥ {limit}", "no push_end event")
    count = int(((times >= end) & (times <= settle)).sum())
    return _at_least(count, limit, "frames")


def _crossing_ns(times_ns: np.ndarray, travel: np.ndarray, level: float) -> float | None:
    """When ``travel`` (rising) first reaches ``level``, linear between samples."""
    above = np.flatnonzero(travel >= level)
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(times_ns[0])
    t0, t1, y0, y1 = float(times_ns[i - 1]), float(times_ns[i]), travel[i - 1], travel[i]
    return t0 + (level - y0) / (y1 - y0) * (t1 - t0) if y1 > y0 else t1


def clock_alignment(ep: Episode) -> Measure:
    """The push start as the robot state and as the image show it (see ONSET_FRACTION).

    The image follows the strip's trailing end, where the fluid piles while the hand
    accelerates: a shallow fill's leading end (or one over a bottle narrowing towards
    it) can run dry and drop out of the mask, which would move the span's middle back."""
    limit = ep.limits.clock_alignment_frames
    window, scale, centre_before = _push_window(ep), ep.px_per_cm, ep.before_push_center()
    still = [] if window is None else ep.strips(window[0] - int(STRIP_WINDOW_S * 1e9), window[0])
    if window is None or scale is None or centre_before is None or not still:
        return _missing(f"≤ {limit:g} frames", "no push or no fluid before it")
    centre_after = ep.after_push_center()
    forward = centre_after is None or centre_after >= centre_before

    def trailing_px(strip: FluidStrip) -> float:
        return float(strip.x_min if forward else strip.x_max)

    before = float(np.median([trailing_px(s) for _, s in still]))
    start = ep.position_at(window[0])
    end_ns = window[1] + int(AFTER_PUSH_S * 1e9)
    achieved_m = float(np.linalg.norm(ep.position_at(window[1]) - start))
    level_cm = ONSET_FRACTION * achieved_m * 100
    mask = ep.state_mask(window[0] - int(0.5e9), end_ns)
    hand_cm = np.linalg.norm(ep.inputs.ee_position_m[mask] - start, axis=1) * 100
    robot_ns = _crossing_ns(ep.inputs.state_time_ns[mask], hand_cm, level_cm)
    strips = ep.strips(window[0] - int(0.5e9), end_ns)
    image_cm = np.asarray([abs(trailing_px(s) - before) / scale for _, s in strips])
    image_ns = _crossing_ns(np.asarray([t for t, _ in strips]), image_cm, level_cm)
    if robot_ns is None or level_cm <= 0:
        return _missing(f"≤ {limit:g} frames", "the push is not seen in the robot state")
    if image_ns is None:  # the fluid did not follow the hand: grasp.slip says so
        return Measure(math.nan, f"≤ {limit:g} frames", True, "not judged: no push in the image")
    offset_frames = (image_ns - robot_ns) / ep.period_ns
    detail = f"image {offset_frames * ep.period_ns * 1e-6:+.1f} ms after the robot state"
    return _at_most(round(abs(offset_frames), 4), limit, "frames", detail)


CHECKS: dict[str, Callable[[Episode], Measure]] = {
    "motion.push_displacement": push_displacement,
    "motion.peak_speed": peak_speed,
    "motion.peak_acceleration": peak_acceleration,
    "motion.tracking_error": tracking_error,
    "motion.settle_still": settle_still,
    "grasp.force_held": force_held,
    "grasp.width": gripper_width,
    "grasp.slip": slip,
    "grasp.settle_creep": settle_creep,
    "camera.frames_dropped": frames_dropped,
    "camera.frame_jitter": frame_jitter,
    "camera.largest_gap": largest_gap,
    "camera.brightness_drift": brightness_drift,
    "camera.fluid_in_clip": fluid_in_clip,
    "timing.state_rate": state_rate,
    "timing.frames_after_push": frames_after_push,
    "timing.clock_alignment": clock_alignment,
}
"""The per-episode checks; ``outlier.sloshing`` needs the session (see outliers.py)."""
