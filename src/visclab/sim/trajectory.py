"""Commanded Cartesian motions of the simulated hand."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visclab.sim.errors import SimError

PROFILES = ("minimum_jerk", "linear")
MAX_ACCELERATION_M_S2 = 13.0  # Franka Panda Cartesian limit
MAX_SPEED_M_S = 1.7


def minimum_jerk_peak_acceleration_m_s2(distance_m: float, duration_s: float) -> float:
    """Peak acceleration of a rest-to-rest minimum-jerk move: 10/√3 · d / T²."""
    return 10.0 / np.sqrt(3.0) * abs(distance_m) / duration_s**2


@dataclass(frozen=True, slots=True)
class LinearMove:
    """A straight rest-to-rest move from ``start_m`` by ``displacement_m``.

    ``minimum_jerk``: s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (Flash & Hogan); ``linear``: constant speed
    (only for slow positioning moves, its acceleration is impulsive at the ends).
    """

    start_time_s: float
    start_m: np.ndarray
    displacement_m: np.ndarray
    duration_s: float
    profile: str = "minimum_jerk"

    @classmethod
    def plan(
        cls,
        start_time_s: float,
        start_m: np.ndarray,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str,
    ) -> LinearMove:
        if profile not in PROFILES:
            raise SimError(f"unknown motion profile {profile!r}: use one of {', '.join(PROFILES)}")
        if len(displacement_m) != 3 or not np.all(np.isfinite(displacement_m)):
            raise SimError(f"displacement {displacement_m} must be three finite numbers in m")
        if not (np.isfinite(duration_s) and duration_s > 0):
            raise SimError(f"move duration {duration_s} s must be > 0")
        delta = np.asarray(displacement_m, dtype=float)
        distance = float(np.linalg.norm(delta))
        if profile == "minimum_jerk":
            peak_accel = minimum_jerk_peak_acceleration_m_s2(distance, duration_s)
            peak_speed = 1.875 * distance / duration_s
        else:
            peak_accel = 0.0
            peak_speed = distance / duration_s
        if peak_accel > MAX_ACCELERATION_M_S2 or peak_speed > MAX_SPEED_M_S:
            shortest = max(
                np.sqrt(10.0 / np.sqrt(3.0) * distance / MAX_ACCELERATION_M_S2),
                1.875 * distance / MAX_SPEED_M_S,
            )
            raise SimError(
                f"a {distance:.3f} m {profile} move in {duration_s:g} s exceeds the Panda's "
                f"limits (peak {peak_accel:.1f} m/s² ≤ {MAX_ACCELERATION_M_S2:g}, "
                f"{peak_speed:.2f} m/s ≤ {MAX_SPEED_M_S:g}): use a duration ≥ {shortest:.2f} s"
            )
        return cls(
            start_time_s, np.asarray(start_m, dtype=float).copy(), delta, duration_s, profile
        )

    @property
    def end_time_s(self) -> float:
        return self.start_time_s + self.duration_s

    def _phase(self, t_s: float) -> tuple[float, float, float]:
        """Path parameter s, ds/dt, d²s/dt² at time ``t_s``."""
        tau = min(max((t_s - self.start_time_s) / self.duration_s, 0.0), 1.0)
        if self.profile == "linear":
            rate = 1.0 / self.duration_s if 0.0 < tau < 1.0 else 0.0
            return tau, rate, 0.0
        t2 = tau * tau
        s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
        ds = 30.0 * t2 * (1.0 - tau) ** 2 / self.duration_s
        dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / self.duration_s**2
        return s, ds, dds

    def position_m(self, t_s: float) -> np.ndarray:
        s, _, _ = self._phase(t_s)
        return self.start_m + s * self.displacement_m

    def velocity_m_s(self, t_s: float) -> np.ndarray:
        _, ds, _ = self._phase(t_s)
        return ds * self.displacement_m

    def acceleration_m_s2(self, t_s: float) -> np.ndarray:
        _, _, dds = self._phase(t_s)
        return dds * self.displacement_m


@dataclass(frozen=True, slots=True)
class BrakingMove:
    """A stop: constant deceleration at the Panda's Cartesian limit from ``velocity_m_s``.

    The hand halts within |v|²/(2·13 m/s²) (≤ 12 mm from the default push's peak speed)
    instead of in one physics step, which no real arm does and which would shake the
    bottle out of any grasp.
    """

    start_time_s: float
    start_m: np.ndarray
    velocity_m_s: np.ndarray
    deceleration_m_s2: float = MAX_ACCELERATION_M_S2

    @property
    def end_time_s(self) -> float:
        speed = float(np.linalg.norm(self.velocity_m_s))
        return self.start_time_s + speed / self.deceleration_m_s2

    def position_m(self, t_s: float) -> np.ndarray:
        duration = self.end_time_s - self.start_time_s
        tau = min(max(t_s - self.start_time_s, 0.0), duration)
        if duration <= 0:
            return self.start_m
        return self.start_m + self.velocity_m_s * (tau - 0.5 * tau * tau / duration)


@dataclass(frozen=True, slots=True)
class MeasuredSegment:
    """The hand between two measured positions of a real robot, linearly in time; it holds
    ``end_m`` afterwards (the simulated camera filming a real robot's path)."""

    start_time_s: float
    start_m: np.ndarray
    end_time_s: float
    end_m: np.ndarray

    def position_m(self, t_s: float) -> np.ndarray:
        span = self.end_time_s - self.start_time_s
        if span <= 0 or t_s >= self.end_time_s:
            return self.end_m
        tau = max(t_s - self.start_time_s, 0.0) / span
        return self.start_m + (self.end_m - self.start_m) * tau
