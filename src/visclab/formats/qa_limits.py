"""The QA limits: one record, defaults measured on clean simulated episodes.

A protocol's ``qa:`` block overrides any of them (``visclab.formats.protocol``); a
processing config's ``qa_limits`` overrides them again for a dataset build. Every field
is a limit in the unit its name says; ``severity`` turns a check into a warning or off.
How each default was chosen is written down in ``docs/qa.md``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from visclab.formats.base import FrozenRecord

Severity = Literal["fail", "warn", "off"]

CHECK_NAMES = (
    "motion.push_displacement",
    "motion.peak_speed",
    "motion.peak_acceleration",
    "motion.tracking_error",
    "motion.settle_still",
    "grasp.force_held",
    "grasp.width",
    "grasp.slip",
    "grasp.settle_creep",
    "camera.frames_dropped",
    "camera.frame_jitter",
    "camera.largest_gap",
    "camera.brightness_drift",
    "camera.fluid_in_clip",
    "timing.state_rate",
    "timing.frames_after_push",
    "timing.clock_alignment",
    "outlier.sloshing",
)
"""Every check, in report order."""

DEFAULT_SEVERITY: dict[str, Severity] = {name: "fail" for name in CHECK_NAMES} | {
    "outlier.sloshing": "warn"
}


class QaLimits(FrozenRecord):
    """Limits of every QA check. Unknown fields are refused; numbers must be finite."""

    push_displacement_tolerance_m: float = Field(0.01, gt=0, le=0.5)
    """|achieved − commanded| push displacement along the push line (30 cm ± 1 cm)."""
    peak_speed_ratio: float = Field(1.15, gt=1, le=10)
    """Measured peak hand speed during the push / the plan's peak."""
    peak_acceleration_ratio: float = Field(1.5, gt=1, le=10)
    """Measured peak hand acceleration during the push / the plan's peak."""
    tracking_error_m: float = Field(0.012, gt=0, le=0.5)
    """Largest distance of the hand from the straight push line (a lag along it is no
    error). The sag of a 0.5 kg bottle on franka-interface's default Cartesian impedance,
    with the controller's ringing, and a margin: see docs/qa.md."""
    settle_motion_m: float = Field(0.002, gt=0, le=0.5)
    """Largest hand travel during the settle, from where the push ended."""
    grasp_force_fraction: float = Field(0.95, gt=0, le=1)
    """The grasp force must stay at ≥ this share of the protocol's from grasp to release."""
    grasp_width_change_m: float = Field(0.002, gt=0, le=0.08)
    """Largest change of the finger width while holding (the bottle squeezed or lost)."""
    slip_cm: float = Field(1.0, gt=0, le=30)
    """|fluid strip displacement in the image − hand displacement| over the push."""
    settle_creep_cm: float = Field(0.5, gt=0, le=30)
    """Fluid strip displacement in the image during the settle."""
    max_dropped_frames: int = Field(2, ge=0, le=10_000)
    frame_jitter_p99_ms: float = Field(5.0, gt=0, le=1000)
    """99th percentile of |frame interval − nominal| (a dropped frame's slot excluded)."""
    largest_gap_s: float = Field(0.1, gt=0, le=60)
    brightness_drift_fraction: float = Field(0.1, gt=0, le=1)
    """(brightest − darkest) / median of the frames' mean brightness."""
    fluid_area_tolerance_fraction: float = Field(0.15, gt=0, le=1)
    """A clip frame's fluid area may differ from the clip's median by this share."""
    max_bad_clip_frames: int = Field(0, ge=0, le=10_000)
    """Clip frames allowed without the fluid, touching the crop's edge or off in area."""
    min_state_rate_hz: float = Field(95.0, gt=0, le=10_000)
    min_frames_after_push: int = Field(150, ge=1, le=100_000)
    clock_alignment_frames: float = Field(1.0, gt=0, le=1000)
    """Push start in the image vs in the robot state, in frame periods."""
    outlier_iqr_factor: float = Field(1.5, gt=0, le=100)
    """Tukey's rule: outside [Q1 − k·IQR, Q3 + k·IQR] of the sample's repetitions."""
    outlier_min_spread_fraction: float = Field(0.5, gt=0, le=100)
    """The IQR of a ratio metric counts as at least log(1 + this) (see outliers.py)."""
    outlier_frequency_floor_hz: float = Field(0.4, gt=0, le=100)
    """The IQR of the dominant frequency counts as at least this (two FFT bins of a
    150-frame clip at 30 fps)."""
    outlier_metrics: tuple[Literal["frequency_hz", "decay_ratio", "early_amplitude"], ...] = (
        "frequency_hz",
        "early_amplitude",
    )
    """The sloshing metrics judged (all three are stored). The decay ratio is left out by
    default: on clean simulated repetitions of one sample it varies tenfold."""
    outlier_min_siblings: int = Field(4, ge=3, le=1000)
    """Repetitions of a sample (this one included) needed before outliers are judged."""
    severity: dict[str, Severity] = Field(default_factory=dict)
    """Per check name: ``fail`` (default), ``warn`` or ``off``."""

    def severity_of(self, check: str) -> Severity:
        return self.severity.get(check, DEFAULT_SEVERITY.get(check, "fail"))

    @field_validator("severity")
    @classmethod
    def _known_checks(cls, value: dict[str, Severity]) -> dict[str, Severity]:
        unknown = sorted(set(value) - set(CHECK_NAMES))
        if unknown:
            raise ValueError(f"unknown check(s) {unknown}; known: {', '.join(CHECK_NAMES)}")
        return value
