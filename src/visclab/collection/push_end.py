"""Detect the end of the push from the measured hand position (never from a timer).

The push has ended when the hand, having moved, is slower than a threshold and stays
slower for a hold time; the push end is the first sample of that slow stretch. Speed is
a finite difference over a few samples (~30 ms at 100 Hz), which tames quantisation and
jitter of measured positions without adding much latency.
"""

from __future__ import annotations

import math
from collections import deque


class PushEndDetector:
    """Args:
    threshold_m_s: the speed below which the hand counts as stopped.
    hold_s: how long it must stay below.
    planned_distance_m: the commanded push length; the hand counts as moving once it
        is faster than 3 × threshold or has covered half of this distance.
    span: samples between the two positions of a speed estimate.
    """

    def __init__(
        self, threshold_m_s: float, hold_s: float, planned_distance_m: float, span: int = 3
    ) -> None:
        self.threshold_m_s = threshold_m_s
        self.hold_ns = int(hold_s * 1e9)
        self.planned_distance_m = planned_distance_m
        self._history: deque[tuple[int, tuple[float, float, float]]] = deque(maxlen=span + 1)
        self._start: tuple[float, float, float] | None = None
        self.moving = False
        self.peak_speed_m_s = 0.0
        self.speed_m_s = 0.0
        self._below_since_ns: int | None = None
        self.push_end_ns: int | None = None
        self.travel_m = 0.0

    def update(self, time_ns: int, position_m: tuple[float, float, float]) -> bool:
        """Feed one measured sample; True once the push end has been found."""
        if self.push_end_ns is not None:
            return True
        if self._start is None:
            self._start = position_m
        self._history.append((time_ns, position_m))
        self.travel_m = math.dist(position_m, self._start)
        if len(self._history) < 2:
            return False
        (t0, p0), (t1, p1) = self._history[0], self._history[-1]
        if t1 <= t0:
            return False
        self.speed_m_s = math.dist(p0, p1) / ((t1 - t0) * 1e-9)
        self.peak_speed_m_s = max(self.peak_speed_m_s, self.speed_m_s)
        if not self.moving:
            self.moving = (
                self.speed_m_s > 3 * self.threshold_m_s
                or self.travel_m > 0.5 * self.planned_distance_m
            )
            return False
        if self.speed_m_s >= self.threshold_m_s:
            self._below_since_ns = None
            return False
        if self._below_since_ns is None:
            self._below_since_ns = time_ns
        if time_ns - self._below_since_ns >= self.hold_ns:
            self.push_end_ns = self._below_since_ns
            return True
        return False


ONSET_TRAVEL_M = 0.001
"""The hand has begun the push once it is this far from where it rested at push_start."""
ONSET_REST_M = 0.0001
"""The onset is stamped at the last sample still this close to the rest position."""


class PushOnsetDetector:
    """When the measured hand began to move after the push command returned.

    A driver may start the motion well after its command returns (franka-interface picks
    a new skill up to 100 ms late and sleeps 100 ms more), so ``push_start`` is not when
    the hand left. Found once the hand is ``ONSET_TRAVEL_M`` from ``rest_m`` (clear of
    noise), stamped at its last sample within ``ONSET_REST_M`` (the motion's start, not
    the millimetre's).
    """

    def __init__(self, rest_time_ns: int, rest_m: tuple[float, float, float]) -> None:
        self.rest_m = rest_m
        self._last_rest_ns = rest_time_ns
        self.onset_ns: int | None = None

    def update(self, time_ns: int, position_m: tuple[float, float, float]) -> bool:
        """Feed one measured sample; True once the onset has been found."""
        if self.onset_ns is not None:
            return True
        travel = math.dist(position_m, self.rest_m)
        if travel <= ONSET_REST_M:
            self._last_rest_ns = time_ns
        elif travel > ONSET_TRAVEL_M:
            self.onset_ns = self._last_rest_ns
        return self.onset_ns is not None
