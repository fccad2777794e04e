"""``visclab robot check``: a lab's first-day check of a real robot, without moving the arm.

It connects (checking the Control-PC settings visclab needs), reads the state, opens and
closes the gripper (the fingers move; the arm never does) and reports what it found.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from visclab.collection.clock import WallClock
from visclab.collection.errors import CollectionError
from visclab.collection.robot import Robot, RobotError
from visclab.collection.safety import MAX_GRIPPER_WIDTH_M

GRIPPER_WAIT_S = 8.0
STATE_SAMPLE_S = 1.0


@dataclass
class RobotCheckReport:
    """What the check found, one line per finding."""

    robot: str
    lines: list[str] = field(default_factory=list)


def _wait(robot: Robot, what: str) -> None:
    deadline = time.monotonic() + GRIPPER_WAIT_S
    while not robot.is_motion_done():
        if time.monotonic() > deadline:
            robot.stop()
            raise CollectionError(f"{what} did not finish within {GRIPPER_WAIT_S:g} s")
        robot.read_state()
        time.sleep(0.01)


def check_robot(robot_name: str, *, connect_timeout_s: float = 30.0) -> RobotCheckReport:
    """Connect to ``robot_name``, read its state, open and close its gripper.

    Raises:
        CollectionError: the robot cannot be reached or a step failed (the message says
            which and what to check).
    """
    if robot_name != "frankapy":
        raise CollectionError(f"robot check supports --robot frankapy, not {robot_name!r}")
    from visclab.collection.frankapy_backend import FrankapyRobot

    report = RobotCheckReport(robot_name)
    robot = FrankapyRobot(WallClock(), connect_timeout_s=connect_timeout_s)
    robot.connect()
    try:
        report.lines.append(
            "connected: ROS master, franka_interface, skill server and gripper node all answer"
        )
        first = robot.read_state()
        samples, started = {id(first): first}, time.monotonic()
        while time.monotonic() - started < STATE_SAMPLE_S:
            state = robot.read_state()
            samples[id(state)] = state
            time.sleep(0.005)
        x, y, z = first.ee_position_m
        report.lines.append(
            f"hand at ({x:.3f}, {y:.3f}, {z:.3f}) m; joints "
            + ", ".join(f"{q:.2f}" for q in first.joint_positions_rad)
            + " rad"
        )
        report.lines.append(
            f"robot state: {len(samples)} distinct states in "
            f"{STATE_SAMPLE_S:g} s (the server publishes ≤ 100 Hz)"
        )
        report.lines.append(f"gripper width {first.gripper_width_m * 1000:.1f} mm")
        try:
            robot.open_gripper(MAX_GRIPPER_WIDTH_M, 0.05)
            _wait(robot, "opening the gripper")
            opened = robot.read_state().gripper_width_m
            report.lines.append(f"gripper opened to {opened * 1000:.1f} mm")
            robot.grasp(0.0, 20.0, 0.05)
            _wait(robot, "closing the gripper")
            closed = robot.read_state()
            held = "holds something" if closed.grasped else "empty"
            report.lines.append(
                f"gripper closed to {closed.gripper_width_m * 1000:.1f} mm ({held})"
            )
            robot.open_gripper(MAX_GRIPPER_WIDTH_M, 0.05)
            _wait(robot, "reopening the gripper")
        except RobotError as error:
            raise CollectionError(f"the gripper check failed: {error}") from None
        report.lines.append("the arm was not moved")
    finally:
        robot.disconnect()
    return report
