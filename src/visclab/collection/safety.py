"""Safety limits of the Franka Panda + Franka Hand, and the checks a protocol must pass.

The checks run before any motion (when a protocol is loaded) and again on the real robot
before each move, against the pose the robot actually reports. Every violation names the
field, the value and the limit, so the protocol author knows what to change.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

MAX_GRASP_FORCE_N = 70.0
"""Franka Hand continuous grasp force (frankapy itself caps ``close_gripper`` at 60 N)."""

MAX_GRIPPER_WIDTH_M = 0.08
"""frankapy refuses gripper widths outside [0, 0.08] m."""

MAX_GRIPPER_SPEED_M_S = 0.1
"""Franka Hand maximum finger speed."""

MAX_CARTESIAN_SPEED_M_S = 1.7
MAX_CARTESIAN_ACCEL_M_S2 = 13.0
MAX_CARTESIAN_JERK_M_S3 = 6500.0
"""Franka Panda Cartesian translational limits (datasheet)."""

VIRTUAL_WALLS_M: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
    (-0.41, 0.75),
    (-0.46, 0.46),
    (-0.05, 1.0),
)
"""frankapy's client-side virtual walls in the base frame (x, y, z), metres."""

AXES = ("x", "y", "z")

# Peak |v|, |a|, |j| of a minimum-jerk point-to-point move of length D in time T are
# these constants times D/T, D/T², D/T³ (s(τ) = 10τ³ − 15τ⁴ + 6τ⁵).
MIN_JERK_PEAK_SPEED = 1.875
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)
MIN_JERK_PEAK_JERK = 60.0


def min_jerk_peaks(distance_m: float, duration_s: float) -> tuple[float, float, float]:
    """Peak speed (m/s), acceleration (m/s²) and jerk (m/s³) of a minimum-jerk move."""
    d = abs(distance_m)
    return (
        MIN_JERK_PEAK_SPEED * d / duration_s,
        MIN_JERK_PEAK_ACCEL * d / duration_s**2,
        MIN_JERK_PEAK_JERK * d / duration_s**3,
    )


def min_jerk_fraction(tau: float) -> float:
    """Fraction of the distance covered at normalised time ``tau`` ∈ [0, 1]."""
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def motion_violations(
    field: str, displacement_m: Sequence[float], duration_s: float
) -> list[str]:
    """Violations of the Cartesian limits by one minimum-jerk linear move."""
    distance_m = math.sqrt(sum(float(c) ** 2 for c in displacement_m))
    speed, accel, jerk = min_jerk_peaks(distance_m, duration_s)
    problems = []
    if speed > MAX_CARTESIAN_SPEED_M_S:
        problems.append(
            f"{field}: peak speed {speed:.3g} m/s ({distance_m:.3g} m in {duration_s:.3g} s, "
            f"minimum-jerk) exceeds the Franka limit {MAX_CARTESIAN_SPEED_M_S} m/s; "
            "lengthen the duration"
        )
    if accel > MAX_CARTESIAN_ACCEL_M_S2:
        problems.append(
            f"{field}: peak acceleration {accel:.3g} m/s² ({distance_m:.3g} m in "
            f"{duration_s:.3g} s, minimum-jerk) exceeds the Franka limit "
            f"{MAX_CARTESIAN_ACCEL_M_S2} m/s²; lengthen the duration"
        )
    if jerk > MAX_CARTESIAN_JERK_M_S3:
        problems.append(
            f"{field}: peak jerk {jerk:.3g} m/s³ exceeds the Franka limit "
            f"{MAX_CARTESIAN_JERK_M_S3} m/s³; lengthen the duration"
        )
    return problems


def pose_violations(
    field: str,
    position_m: Sequence[float],
    box_m: Sequence[Sequence[float]] = VIRTUAL_WALLS_M,
    box_name: str = "frankapy virtual walls",
) -> list[str]:
    """Violations of the workspace box by one position (one message per axis)."""
    problems = []
    for axis, value, (low, high) in zip(AXES, position_m, box_m, strict=True):
        if not low <= value <= high:
            problems.append(
                f"{field}: {axis} = {value:.3f} m is outside the workspace "
                f"{axis} ∈ [{low}, {high}] m ({box_name})"
            )
    return problems
