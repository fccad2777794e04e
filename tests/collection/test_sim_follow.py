"""The simulated camera filming another robot (``sim_follow``): its frames begin where the
robot's first state is, never as a backlog of the time it took to build the lab."""

from __future__ import annotations

import numpy as np

from visclab.collection.sim_backend import SimRig, SimRobot, SimView
from visclab.collection.sim_follow import FollowingRobot
from visclab.sim.config import SimConfig

T0_NS = 1_798_000_000_000_000_000
BUILD_S = 0.6
"""How long building the lab and starting the episode took: not filmed."""
PERIOD_NS = round(1e9 / 30)


def _rig(start_ns: int, views: list[SimView] | None = None) -> SimRig:
    config = SimConfig(width_px=64, height_px=48, fps=30.0, start_time_ns=start_ns)
    return SimRig(config, paced=False, render_frames=True, views=views)


def test_the_first_state_starts_the_film_without_a_backlog() -> None:
    wide = SimView("wide", "wide", 30.0, 64, 48)
    filming = _rig(T0_NS, views=[wide])
    robot_rig = _rig(T0_NS + round(BUILD_S * 1e9))  # the robot's clock is already there
    robot = FollowingRobot(SimRobot(robot_rig), filming)
    first = robot.read_state()
    robot_rig.advance_to(first.time_ns + 100_000_000)
    robot.read_state()
    frames = list(filming.frames)
    views = list(filming.views["wide"].frames)
    for drained in (frames, views):
        times = np.array([f.capture_time_ns for f in drained])
        indices = np.array([f.frame_index for f in drained])
        assert 3 <= len(drained) <= 4, len(drained)  # 0.1 s at 30 fps, not 0.7 s
        assert times[0] >= first.time_ns and times[0] - first.time_ns < PERIOD_NS
        assert np.all(np.diff(indices) == 1)  # consecutive from there: no gap to count


def test_states_from_before_the_lab_began_are_not_followed() -> None:
    filming = _rig(T0_NS)
    robot_rig = _rig(T0_NS - 200_000_000)  # a state of a move before the episode's lab
    robot = FollowingRobot(SimRobot(robot_rig), filming)
    earlier = robot.read_state()
    assert earlier.time_ns < filming.lab.time_ns and len(filming.frames) == 1  # frame 0 only
    robot_rig.advance_to(T0_NS + 100_000_000)
    later = robot.read_state()
    times = [f.capture_time_ns for f in filming.frames]
    assert filming.lab.time_ns == later.time_ns
    assert all(t >= T0_NS + 100_000_000 - PERIOD_NS for t in times) and len(times) <= 2
