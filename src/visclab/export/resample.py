"""Robot state resampled onto the camera's frame times, with what that costs.

The state is sampled on its own clock (100 Hz in the simulated lab, 1 kHz or the
driver's rate on hardware); a frame has one measured capture time. Each component is
interpolated linearly between the two state samples around that time (a frame outside
the state's span gets the end sample: nothing is extrapolated). The TCP orientation is
a unit quaternion: its two samples are put in the same hemisphere before the linear
step and the result is normalised again.

What the resampling can get wrong is reported, per export, as two numbers: the largest
distance in time from a frame to the nearest state sample, and a leave-one-out estimate
of the interpolation error per component (each interior sample predicted from its two
neighbours, whose span is twice the real one, so the estimate errs on the high side).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from visclab.formats.log_schema import RobotStateArrays

QUATERNION_COLUMNS = slice(10, 14)
"""Where the TCP orientation (x, y, z, w) sits in :func:`state_matrix`'s columns."""


def state_matrix(state: RobotStateArrays) -> np.ndarray:
    """The exported ``observation.state`` components of every sample, (N, 21) float64:
    7 joint positions, TCP position (3) and orientation (4, xyzw), gripper width, force
    (3) and torque (3). The order is :data:`visclab.export.lerobot_format.STATE_NAMES`."""
    return np.column_stack(
        [
            state.joint_positions_rad,
            state.ee_position_m,
            state.ee_orientation_xyzw,
            state.gripper_width_m.reshape(-1, 1),
            state.ee_force_n,
            state.ee_torque_nm,
        ]
    ).astype(np.float64)


@dataclass
class ResampleQuality:
    """The worst the resampling did over the episodes seen so far."""

    largest_gap_s: float = 0.0
    """Largest time from a frame to its nearest state sample."""
    frames_outside_state_s: float = 0.0
    """Largest time a frame lies before the first or after the last state sample."""
    loo_error: np.ndarray | None = None
    """(21,) the leave-one-out interpolation error estimate per component."""
    state_rates_hz: list[float] = field(default_factory=list)

    def merge(self, other: ResampleQuality) -> None:
        self.largest_gap_s = max(self.largest_gap_s, other.largest_gap_s)
        self.frames_outside_state_s = max(self.frames_outside_state_s, other.frames_outside_state_s)
        if other.loo_error is not None:
            self.loo_error = (
                other.loo_error.copy()
                if self.loo_error is None
                else np.fmax(self.loo_error, other.loo_error)
            )
        self.state_rates_hz.extend(other.state_rates_hz)


def resample(
    time_ns: np.ndarray, values: np.ndarray, at_ns: np.ndarray
) -> tuple[np.ndarray, ResampleQuality]:
    """``values`` (N, 21), sampled at ``time_ns`` (N, increasing), at the times ``at_ns``.

    Returns the (M, 21) resampled values and the quality of this one resampling.
    """
    t = time_ns.astype(np.int64)
    at = at_ns.astype(np.int64)
    n = t.shape[0]
    right = np.clip(np.searchsorted(t, at, side="left"), 1, n - 1) if n > 1 else np.zeros_like(at)
    left = right - 1 if n > 1 else right
    span = (t[right] - t[left]).astype(np.float64)
    weight = np.where(span > 0, (at - t[left]) / np.where(span > 0, span, 1.0), 0.0)
    weight = np.clip(weight, 0.0, 1.0)[:, None]
    a, b = values[left].copy(), values[right].copy()
    q = QUATERNION_COLUMNS
    flip = np.sum(a[:, q] * b[:, q], axis=1) < 0
    b[flip, q] = -b[flip, q]
    out = a + (b - a) * weight
    norm = np.linalg.norm(out[:, q], axis=1, keepdims=True)
    out[:, q] = out[:, q] / np.where(norm > 0, norm, 1.0)

    nearest = np.minimum(np.abs(at - t[left]), np.abs(t[right] - at))
    outside = np.maximum(t[0] - at, at - t[-1]).clip(min=0)
    quality = ResampleQuality(
        largest_gap_s=float(nearest.max(initial=0)) * 1e-9,
        frames_outside_state_s=float(outside.max(initial=0)) * 1e-9,
        loo_error=_leave_one_out(t, values),
        state_rates_hz=[_rate_hz(t)],
    )
    return out, quality


def _leave_one_out(t: np.ndarray, values: np.ndarray) -> np.ndarray | None:
    if t.shape[0] < 3:
        return None
    span = (t[2:] - t[:-2]).astype(np.float64)
    weight = ((t[1:-1] - t[:-2]) / np.where(span > 0, span, 1.0))[:, None]
    predicted = values[:-2] + (values[2:] - values[:-2]) * weight
    with np.errstate(invalid="ignore"):
        return np.nanmax(np.abs(predicted - values[1:-1]), axis=0, initial=0.0)


def _rate_hz(t: np.ndarray) -> float:
    if t.shape[0] < 2:
        return float("nan")
    return float((t.shape[0] - 1) / ((t[-1] - t[0]) * 1e-9))
