"""Push-end detection from measured (noisy) hand positions of a minimum-jerk push."""

from __future__ import annotations

import numpy as np
import pytest

from visclab.collection.push_end import PushEndDetector
from visclab.robot_model.safety import min_jerk_fraction, min_jerk_peaks


def _feed(detector: PushEndDetector, noise_m: float, stall_at_s: float | None = None) -> None:
    rng = np.random.default_rng(1)
    start_ns, distance, duration = 10**18, 0.30, 1.0
    for i in range(400):  # 4 s at 100 Hz: 0.5 s still, 1 s push, then still
        t_s = i * 0.01
        tau = (t_s - 0.5) / duration
        if stall_at_s is not None:
            tau = min(tau, (stall_at_s - 0.5) / duration)
        x = 0.31 + distance * min_jerk_fraction(tau) + rng.normal(0, noise_m)
        if detector.update(start_ns + round(t_s * 1e9), (x, 0.0, 0.2 + rng.normal(0, noise_m))):
            return


@pytest.mark.parametrize("noise_m", [0.0, 2e-5])
def test_push_end_is_where_the_hand_stops_not_at_the_start(noise_m: float) -> None:
    detector = PushEndDetector(0.01, 0.1, planned_distance_m=0.30)
    _feed(detector, noise_m)
    assert detector.push_end_ns is not None
    end_s = (detector.push_end_ns - 10**18) * 1e-9
    assert 1.45 <= end_s <= 1.55  # the planned end of motion is 1.5 s
    assert detector.travel_m == pytest.approx(0.30, abs=0.002)
    assert detector.peak_speed_m_s == pytest.approx(min_jerk_peaks(0.3, 1.0)[0], rel=0.05)


def test_a_stalled_push_ends_early_with_its_short_travel() -> None:
    detector = PushEndDetector(0.01, 0.1, planned_distance_m=0.30)
    _feed(detector, 0.0, stall_at_s=0.9)  # the hand stops abruptly after 0.4 s
    assert detector.push_end_ns is not None
    assert detector.travel_m < 0.15  # the orchestrator fails such an episode


def test_no_motion_no_push_end() -> None:
    detector = PushEndDetector(0.01, 0.1, planned_distance_m=0.30)
    for i in range(300):
        assert not detector.update(i * 10_000_000, (0.31, 0.0, 0.2))
    assert detector.push_end_ns is None and not detector.moving
