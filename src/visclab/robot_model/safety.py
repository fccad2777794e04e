"""Safety limits of the Franka Panda + Franka Hand, and the checks a protocol must pass.

The checks run before any motion (when a protocol is loaded) and again on the real robot
before each move, against the state the robot actually reports. Every violation names the
field, the value and the limit, so the protocol author knows what to change.

Sources (read at frankapy 4ba2872, franka-interface c18b96e; files the index only holds
at another commit are named with theirs):

* frankapy's client-side virtual walls are strict: a target with any coordinate ``<=``
  the lowest or ``>=`` the highest wall is refused (``franka_arm.py:406-409``,
  ``WORKSPACE_WALLS`` in ``franka_constants.py``).
* franka-interface stops a running skill when any of the frames Joint2 … Flange comes
  closer than 7–11 cm to one of six planes (``termination_handler.h:79-94``,
  ``termination_handler.cpp`` ``check_terminate_virtual_wall_collisions``, which uses the
  absolute distance to each plane).
* ``goto_pose(use_impedance=True)`` (frankapy's default, the mode visclab uses) runs
  franka-interface's min-jerk pose generator under Cartesian impedance; nothing clamps it.
  ``use_impedance=False`` runs the CartesianPoseSkill, which limits every axis to
  ``safety_factor`` 0.1 × the datasheet velocity, acceleration and jerk
  (``cartesian_pose_skill.h:55,62-68``): a move faster than that is executed slower and
  shorter than planned, so it is refused instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

MAX_GRASP_FORCE_N = 70.0
"""Franka Hand continuous grasp force (frankapy itself caps ``close_gripper`` at 60 N)."""

MAX_GRIPPER_WIDTH_M = 0.08
"""frankapy refuses gripper widths outside [0, 0.08] m."""

MAX_GRIPPER_SPEED_M_S = 0.1
"""Franka Hand maximum finger speed."""

MAX_CARTESIAN_SPEED_M_S = 1.7
MAX_CARTESIAN_ACCEL_M_S2 = 13.0
MAX_CARTESIAN_JERK_M_S3 = 6500.0
"""Franka Panda Cartesian translational limits (datasheet; ``cartesian_pose_skill.h``)."""

Box = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]

VIRTUAL_WALLS_M: Box = ((-0.41, 0.75), (-0.46, 0.46), (-0.05, 1.0))
"""frankapy's client-side virtual walls in the base frame (x, y, z), metres (strict)."""

RUNTIME_WALL_PLANES: tuple[tuple[str, int, float], ...] = (
    ("front", 0, 0.75),
    ("side +y", 1, 0.47),
    ("side -y", 1, -0.47),
    ("bottom", 2, -0.015),
    ("top", 2, 1.25),
    ("back", 0, -0.46),
)
"""franka-interface's runtime walls: (name, axis, coordinate of the plane)."""

RUNTIME_WALL_FRAMES: tuple[tuple[str, float], ...] = (
    ("joint2", 0.11),
    ("joint3", 0.11),
    ("joint4", 0.08),
    ("joint5", 0.08),
    ("joint6", 0.07),
    ("joint7", 0.07),
    ("flange", 0.10),
)
"""The frames franka-interface checks against its walls and the distance each must keep."""

PANDA_DH: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
    (0.0, 0.107, 0.0),
    (0.0, 0.1034, 0.0),
)
"""Modified DH (a, d, alpha) of the Panda joints 1–7, the flange and the Franka Hand's
end effector (``DH_PARAMS`` in frankapy's ``franka_constants.py``)."""

HAND_DOWN_FRAME_OFFSETS_M: dict[str, tuple[float, float, float]] = {
    "joint6": (-0.088, 0.0, 0.2104),
    "joint7": (0.0, 0.0, 0.2104),
    "flange": (0.0, 0.0, 0.1034),
}
"""Wrist frames relative to the end effector with the hand pointing down as in frankapy's
home pose (from :func:`panda_frame_positions` at the home joints). Joint7 and the flange
are fixed to the hand; joint6 sits 0.088 m from the joint-7 axis, behind it at home."""


def _strictly_inside(value: float, low: float, high: float) -> bool:
    return low < value < high


def _margin_box(frame: str, offset_m: Sequence[float]) -> Box:
    margin = dict(RUNTIME_WALL_FRAMES)[frame]
    walls = {name: coordinate for name, _, coordinate in RUNTIME_WALL_PLANES}
    low = (walls["back"] + margin, walls["side -y"] + margin, walls["bottom"] + margin)
    high = (walls["front"] - margin, walls["side +y"] - margin, walls["top"] - margin)
    return tuple(  # type: ignore[return-value]
        (lo - o, hi - o) for lo, hi, o in zip(low, high, offset_m, strict=True)
    )


def _intersect(*boxes: Box) -> Box:
    return tuple(  # type: ignore[return-value]
        (max(b[axis][0] for b in boxes), min(b[axis][1] for b in boxes)) for axis in range(3)
    )


SAFE_HAND_DOWN_BOX_M: Box = _intersect(
    VIRTUAL_WALLS_M,
    *(_margin_box(frame, offset) for frame, offset in HAND_DOWN_FRAME_OFFSETS_M.items()),
)
"""Where the end effector may be (hand pointing down) so that frankapy's walls and
franka-interface's runtime walls with their margins all hold: x ∈ (-0.302, 0.65),
y ∈ (-0.37, 0.37), z ∈ (-0.0184, 0.9696) m."""

DEFAULT_WORKSPACE_M: Box = ((-0.30, 0.64), (-0.36, 0.36), (0.0, 0.96))
"""The protocols' default workspace: :data:`SAFE_HAND_DOWN_BOX_M` rounded inward to the cm."""

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class SkillLimits:
    """The limits of the path one frankapy skill really executes.

    ``per_axis``: the limits apply to each axis separately (the CartesianPoseSkill's
    clamp) rather than to the norm of the motion.
    """

    name: str
    speed_m_s: float
    accel_m_s2: float
    jerk_m_s3: float
    per_axis: bool
    limit_name: str
    consequence: str = ""


IMPEDANCE_MIN_JERK = SkillLimits(
    "goto_pose(use_impedance=True): min-jerk under Cartesian impedance",
    MAX_CARTESIAN_SPEED_M_S,
    MAX_CARTESIAN_ACCEL_M_S2,
    MAX_CARTESIAN_JERK_M_S3,
    per_axis=False,
    limit_name="the Franka limit",
)
CARTESIAN_POSE_SKILL = SkillLimits(
    "goto_pose(use_impedance=False): CartesianPoseSkill",
    0.1 * MAX_CARTESIAN_SPEED_M_S,
    0.1 * MAX_CARTESIAN_ACCEL_M_S2,
    0.1 * MAX_CARTESIAN_JERK_M_S3,
    per_axis=True,
    limit_name="the CartesianPoseSkill's clamp (0.1 × the datasheet)",
    consequence=": the skill would move slower and shorter than planned",
)

# Peak |v|, |a|, |j| of a minimum-jerk point-to-point move of length D in time T are
# these constants times D/T, D/T², D/T³ (s(τ) = 10τ³ − 15τ⁴ + 6τ⁵).
MIN_JERK_PEAK_SPEED = 1.875
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)
MIN_JERK_PEAK_JERK = 60.0


def min_jerk_peaks(distance_m: float, duration_s: float) -> tuple[float, float, float]:
    """Peak speed (m/s), acceleration (m/s²) and jerk (m/s³) of a minimum-jerk move."""
    rate = abs(distance_m) / duration_s  # divided step by step: duration_s**3 can underflow
    return (
        MIN_JERK_PEAK_SPEED * rate,
        MIN_JERK_PEAK_ACCEL * rate / duration_s,
        MIN_JERK_PEAK_JERK * rate / duration_s / duration_s,
    )


def min_jerk_fraction(tau: float) -> float:
    """Fraction of the distance covered at normalised time ``tau`` ∈ [0, 1]."""
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def motion_violations(
    field: str,
    displacement_m: Sequence[float],
    duration_s: float,
    limits: SkillLimits = IMPEDANCE_MIN_JERK,
) -> list[str]:
    """Violations of ``limits`` by one minimum-jerk linear move."""
    if limits.per_axis:
        parts = [(f"{axis} ", abs(float(c))) for axis, c in zip(AXES, displacement_m, strict=True)]
    else:
        parts = [("", math.hypot(*(float(c) for c in displacement_m)))]  # no overflow
    problems = []
    for label, distance_m in parts:
        speed, accel, jerk = min_jerk_peaks(distance_m, duration_s)
        context = (
            f"{distance_m:.3g} m {label.strip() + ' ' if label else ''}in {duration_s:.3g} s, "
            f"minimum-jerk, {limits.name}"
        )
        for what, value, limit, unit in (
            ("speed", speed, limits.speed_m_s, "m/s"),
            ("acceleration", accel, limits.accel_m_s2, "m/s²"),
            ("jerk", jerk, limits.jerk_m_s3, "m/s³"),
        ):
            if value > limit:
                problems.append(
                    f"{field}: peak {label}{what} {value:.3g} {unit} ({context}) exceeds "
                    f"{limits.limit_name} {limit:.3g} {unit}{limits.consequence}; "
                    "lengthen the duration"
                )
    return problems


def pose_violations(
    field: str,
    position_m: Sequence[float],
    box_m: Sequence[Sequence[float]] = VIRTUAL_WALLS_M,
    box_name: str = "frankapy virtual walls",
) -> list[str]:
    """Violations of the workspace box by one position (one message per axis).

    The bounds are strict, as frankapy's wall check is: a value on a wall is outside.
    """
    problems = []
    for axis, value, (low, high) in zip(AXES, position_m, box_m, strict=True):
        if not _strictly_inside(float(value), float(low), float(high)):
            problems.append(
                f"{field}: {axis} = {value:.3f} m is outside the workspace "
                f"{axis} ∈ ({low}, {high}) m ({box_name}, bounds excluded)"
            )
    return problems


def panda_frame_positions(joints_rad: Sequence[float]) -> dict[str, np.ndarray]:
    """Positions (base frame, m) of the frames franka-interface checks, and of the end
    effector (``"ee"``), from measured joint angles."""
    transform = np.eye(4)
    frames: list[np.ndarray] = []
    for index, (a, d, alpha) in enumerate(PANDA_DH):
        theta = float(joints_rad[index]) if index < 7 else 0.0
        ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
        step = np.array(
            [
                [ct, -st, 0.0, a],
                [st * ca, ct * ca, -sa, -d * sa],
                [st * sa, ct * sa, ca, d * ca],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        transform = transform @ step
        frames.append(transform[:3, 3].copy())
    names = ["joint1", *(name for name, _ in RUNTIME_WALL_FRAMES), "ee"]
    return dict(zip(names, frames, strict=True))


def runtime_wall_violations(field: str, frame_positions_m: dict[str, Sequence[float]]) -> list[str]:
    """Frames closer to a franka-interface runtime wall than their margin, or beyond it
    (one message per frame: the first wall it breaks)."""
    margins = dict(RUNTIME_WALL_FRAMES)
    problems = []
    for frame, position in frame_positions_m.items():
        if frame not in margins:
            continue
        for wall, axis, coordinate in RUNTIME_WALL_PLANES:
            # Signed: franka-interface's absolute distance only ever sees a frame that
            # came from the base's side of the plane, so beyond the wall is inside it.
            offset_m = coordinate - float(position[axis])
            distance_m = offset_m if coordinate > 0 else -offset_m
            if not distance_m > margins[frame]:
                problems.append(
                    f"{field}: the {frame} frame would be {distance_m:.3f} m from "
                    f"franka-interface's {wall} wall ({AXES[axis]} = {coordinate} m), closer "
                    f"than its {margins[frame]} m margin: the robot would stop the skill "
                    "mid-motion"
                )
                break
    return problems


def hand_down_frames(ee_position_m: Sequence[float]) -> dict[str, list[float]]:
    """The wrist frames for an end-effector position with the hand pointing down."""
    return {
        frame: [float(p) + o for p, o in zip(ee_position_m, offset, strict=True)]
        for frame, offset in HAND_DOWN_FRAME_OFFSETS_M.items()
    }
