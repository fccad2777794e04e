"""The motion checks on synthetic hand paths put into a recorded episode: the lag of an
impedance-controlled hand behind its plan is no tracking error, a path off the line is."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

from visclab.collection.push_end import PushEndDetector, PushOnsetDetector
from visclab.formats.log_schema import (
    EVENT_PUSH_END,
    EVENT_PUSH_ONSET,
    EVENT_PUSH_START,
    EpisodeEvent,
)
from visclab.qa.checks import CHECKS, Measure
from visclab.qa.episode import Episode
from visclab.qa.inputs import read_qa_inputs
from visclab.qa.run import limits_for

STIFFNESS_N_M = 600.0
"""franka-interface's default translational stiffness (D = 2√K on the hand's velocity)."""
HAND_MASS_KG = 3.0
"""The apparent mass of the hand, as the simulated Control PC (tests/ros1) takes it."""
MOTION = (
    "motion.push_displacement",
    "motion.peak_speed",
    "motion.peak_acceleration",
    "motion.tracking_error",
    "motion.settle_still",
)
Offset = Callable[[np.ndarray], np.ndarray]


def impedance_path(
    t_s: np.ndarray,
    displacement_m: np.ndarray,
    duration_s: float,
    load_kg: float = 0.0,
    plan_offset: Offset | None = None,
) -> np.ndarray:
    """The hand's displacement at ``t_s`` (s after its motion began; at rest before) under
    −K(x − plan) − D·v and the held load's weight, integrated at 1 kHz on one mass.
    ``plan_offset(fraction)`` bends the plan (m, per sample) away from the straight line."""
    dt = 1e-3
    steps = math.ceil(max(float(t_s.max()), 0.0) / dt) + 2
    damping = 2.0 * math.sqrt(STIFFNESS_N_M)
    weight = np.array([0.0, 0.0, -load_kg * 9.81])
    x, v = np.zeros(3), np.zeros(3)
    times, path = np.arange(steps) * dt, np.zeros((steps, 3))
    for i in range(1, steps):
        tau = min(times[i] / duration_s, 1.0)
        fraction = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        plan = fraction * displacement_m
        if plan_offset is not None:
            plan = plan + plan_offset(np.array(fraction))
        force = -STIFFNESS_N_M * (x - plan) - damping * v + weight
        v = v + force / (HAND_MASS_KG + load_kg) * dt
        x = x + v * dt
        path[i] = x
    return np.stack([np.interp(np.clip(t_s, 0, None), times, path[:, k]) for k in range(3)], 1)


@pytest.fixture(scope="module")
def clean_inputs(smoke_episode):
    return read_qa_inputs(smoke_episode("clean"))


def with_hand_path(
    inputs,
    delay_s: float = 0.0,
    load_kg: float = 0.0,
    plan_offset: Offset | None = None,
    logged: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Episode:
    """The recorded episode with the hand following :func:`impedance_path` from
    ``delay_s`` after push_start, its onset and push end found again on it by the
    recorder's detectors (the measured hand, as in ``collection/episode.py``).
    ``logged(positions)`` turns the path into what a log would hold (missed commands,
    the wire's float32)."""
    episode, _ = limits_for(inputs)
    m = episode.motion
    start_ns = inputs.event_ns(EVENT_PUSH_START)
    t_s = (inputs.state_time_ns - start_ns) * 1e-9 - delay_s
    rest = episode.position_at(start_ns)
    push = np.asarray(m.push_displacement_m, dtype=float)
    positions = rest + impedance_path(t_s, push, m.push_duration_s, load_kg, plan_offset)
    if logged is not None:
        positions = logged(positions)
    detector = PushEndDetector(m.push_end_speed_m_s, m.push_end_hold_s, float(np.linalg.norm(push)))
    onset = PushOnsetDetector(start_ns, tuple(rest))
    for time_ns, position in zip(inputs.state_time_ns, positions, strict=True):
        if time_ns >= start_ns:
            onset.update(int(time_ns), tuple(position))
            if detector.update(int(time_ns), tuple(position)):
                break
    assert detector.push_end_ns is not None and onset.onset_ns is not None
    found = {EVENT_PUSH_END: detector.push_end_ns, EVENT_PUSH_ONSET: onset.onset_ns}
    events = [EpisodeEvent(found.get(e.name, e.time_ns), e.name, e.detail) for e in inputs.events]
    changed = dataclasses.replace(inputs, ee_position_m=positions, events=events)
    return limits_for(changed)[0]


def motion_checks(episode: Episode) -> dict[str, Measure]:
    return {name: CHECKS[name](episode) for name in MOTION}


def _largest_lag_m(episode: Episode) -> float:
    """How far the hand falls behind the time-indexed plan, along the push."""
    m = episode.motion
    start = episode.push_start_ns
    assert start is not None
    t = (episode.inputs.state_time_ns - start) * 1e-9
    tau = np.clip(t / m.push_duration_s, 0, 1)
    plan = (tau**3 * (10 - 15 * tau + 6 * tau**2)) * m.push_displacement_m[0]
    x = episode.inputs.ee_position_m[:, 0] - episode.position_at(start)[0]
    return float(np.abs(plan - x)[(t >= 0) & (t <= m.push_duration_s)].max())


def test_a_hand_lagging_its_plan_by_5_cm_on_a_straight_line_passes(clean_inputs) -> None:
    episode = with_hand_path(clean_inputs)
    assert 0.04 < _largest_lag_m(episode) < 0.06  # the real controller's lag
    measures = motion_checks(episode)
    assert all(m.ok for m in measures.values()), measures
    assert measures["motion.tracking_error"].value < 1e-6


def test_a_held_bottle_sagging_the_hand_passes(clean_inputs) -> None:
    # 0.5 kg on K = 600 N/m: the hand sinks m·g/K = 8.2 mm, a little more while it rings
    episode = with_hand_path(clean_inputs, load_kg=0.5)
    sag = -float((episode.inputs.ee_position_m[:, 2] - episode.inputs.ee_position_m[0, 2]).min())
    assert 0.008 < sag < 0.011
    measures = motion_checks(episode)
    assert all(m.ok for m in measures.values()), measures
    assert measures["motion.tracking_error"].value == pytest.approx(sag, abs=1e-4)


@pytest.mark.parametrize("axis", [1, 2])
def test_a_path_that_leaves_the_line_fails(clean_inputs, axis: int) -> None:
    # the plan bows 2 cm sideways (y) or down (z) mid-push and comes back to the line
    def bow(fraction: np.ndarray) -> np.ndarray:
        offset = np.zeros(3)
        offset[axis] = (1 if axis == 1 else -1) * 0.02 * math.sin(math.pi * float(fraction))
        return offset

    measures = motion_checks(with_hand_path(clean_inputs, plan_offset=bow))
    tracking = measures["motion.tracking_error"]
    assert not tracking.ok and tracking.value > 0.015, tracking
    assert measures["motion.push_displacement"].ok  # it still arrives where it should


def test_push_end_is_found_on_the_executed_path_not_the_plan(clean_inputs) -> None:
    plan_end_ns = clean_inputs.event_ns(EVENT_PUSH_START) + int(1.0e9)
    episode = with_hand_path(clean_inputs)
    assert episode.push_end_ns is not None and episode.push_end_ns > plan_end_ns + int(0.1e9)
    assert CHECKS["motion.push_displacement"](episode).value < 0.002


FULL_RATE_STEP_NS = 1_000_000
"""franky's ``--state-rate full``: every 1 ms state of the robot's control loop."""


def at_full_rate(inputs):
    """The recorded episode's state arrays on the robot's 1 ms grid (the gripper's values
    held from the nearest earlier 100 Hz sample), as a ``--state-rate full`` log has them."""
    t = inputs.state_time_ns
    grid = np.arange(int(t[0]), int(t[-1]) + 1, FULL_RATE_STEP_NS, dtype=np.int64)
    earlier = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)
    return dataclasses.replace(
        inputs,
        state_time_ns=grid,
        ee_position_m=inputs.ee_position_m[earlier],
        gripper_width_m=inputs.gripper_width_m[earlier],
        grasp_force_n=inputs.grasp_force_n[earlier],
        grasped=inputs.grasped[earlier],
    )


def missed_commands(share: float, seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """A 1 kHz pose as franky logs it on a machine without a real-time kernel: ``share``
    of the control steps miss their command and the pose stands still for that 1 ms
    (franky-sim holds the last command: franky_sim/franka_robot_server.py
    ``_post_process_commands`` re-applies ``__current_control_command``), then is back on
    its path; stored as the float32 the libfranka protocol carries
    (franky_sim/franka_robot_state.py ``pack_state``, ``struct.pack("<16f", *O_T_EE)``)."""

    def log(positions: np.ndarray) -> np.ndarray:
        held = positions.copy()
        for i in np.flatnonzero(np.random.default_rng(seed).random(len(held)) < share):
            held[i] = held[i - 1]
        return held.astype(np.float32).astype(np.float64)

    return log


def true_peaks(episode: Episode) -> tuple[float, float]:
    """The simulated hand's own peak speed and acceleration during the push, from the
    1 kHz integration itself (no log, nothing missed)."""
    m = episode.motion
    t_s = np.arange(0.0, 3.0 * m.push_duration_s, 1e-3)
    path = impedance_path(t_s, np.asarray(m.push_displacement_m, dtype=float), m.push_duration_s)
    velocity = np.gradient(path, t_s, axis=0)
    acceleration = np.gradient(velocity, t_s, axis=0)
    return (
        float(np.linalg.norm(velocity, axis=1).max()),
        float(np.linalg.norm(acceleration, axis=1).max()),
    )


def test_the_peaks_of_one_push_read_the_same_at_100_hz_and_at_full_rate(clean_inputs) -> None:
    slow = with_hand_path(clean_inputs)
    full = with_hand_path(at_full_rate(clean_inputs), logged=missed_commands(0.02))
    assert np.diff(full.inputs.state_time_ns).max() == FULL_RATE_STEP_NS
    speed_m_s, acceleration_m_s2 = true_peaks(slow)
    for episode in (slow, full):
        measures = motion_checks(episode)
        assert all(m.ok for m in measures.values()), measures
        speed = measures["motion.peak_speed"].value * _plan_speed(episode)
        acceleration = measures["motion.peak_acceleration"].value * _plan_acceleration(episode)
        assert speed == pytest.approx(speed_m_s, rel=0.02), measures["motion.peak_speed"]
        assert acceleration == pytest.approx(acceleration_m_s2, rel=0.05), measures[
            "motion.peak_acceleration"
        ]


def test_a_jerk_at_full_rate_still_fails_the_acceleration_check(clean_inputs) -> None:
    # the hand stops dead for 30 ms mid-push and jumps back onto its path: no quantisation
    def stall(positions: np.ndarray) -> np.ndarray:
        held = positions.copy()
        start_ns = clean_inputs.event_ns(EVENT_PUSH_START) + int(0.4e9)
        index = int(np.searchsorted(full_rate.state_time_ns, start_ns))
        held[index : index + 30] = held[index]
        return held

    full_rate = at_full_rate(clean_inputs)
    measure = motion_checks(with_hand_path(full_rate, logged=stall))["motion.peak_acceleration"]
    assert not measure.ok, measure


def _plan_speed(episode: Episode) -> float:
    m = episode.motion
    return 1.875 * float(np.linalg.norm(m.push_displacement_m)) / m.push_duration_s


def _plan_acceleration(episode: Episode) -> float:
    m = episode.motion
    return 10 / math.sqrt(3) * float(np.linalg.norm(m.push_displacement_m)) / m.push_duration_s**2
