"""``visclab robot check``: a lab's first-day check of a real robot.

It connects (checking the Control-PC settings visclab needs), reads the state, opens and
closes the gripper and reports what it found. The arm moves only when asked for with
``move_test``: 1 cm up and back, so that a move the driver refuses shows before a session.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from visclab.collection.clock import WallClock
from visclab.collection.errors import CollectionError
from visclab.collection.frankapy_backend import FrankapyRobot
from visclab.collection.franky_backend import FrankyRobot, parse_robot_spec
from visclab.collection.robot import Robot, RobotError
from visclab.robot_model.safety import MAX_GRIPPER_WIDTH_M

GRIPPER_WAIT_S = 8.0
STATE_SAMPLE_S = 1.0
MOVE_TEST_M = (0.0, 0.0, 0.01)
MOVE_TEST_S = 1.0
MOVE_TEST_TOLERANCE_M = 0.005
"""How far the hand may end from where the move test asked (the impedance skill lags and
sags under load, it does not stop short)."""


@dataclass
class RobotCheckReport:
    """What the check found, one line per finding."""

    robot: str
    lines: list[str] = field(default_factory=list)


def _wait(robot: Robot, what: str, timeout_s: float = GRIPPER_WAIT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not robot.is_motion_done():
        if time.monotonic() > deadline:
            robot.stop()
            raise CollectionError(f"{what} did not finish within {timeout_s:g} s")
        robot.read_state()
        time.sleep(0.01)


def _connect(robot_name: str, connect_timeout_s: float, realtime: str) -> tuple[Robot, str]:
    """The connected robot and the line that says what answered."""
    if robot_name.partition(":")[0] == "franky":
        host = parse_robot_spec(robot_name)
        franky = FrankyRobot(WallClock(), host, realtime=realtime)
        franky.min_sample_spacing_ms = 0.0  # every new state: the rate the robot sends
        franky.connect()
        return franky, f"connected: FCI at {host} (robot and Franka Hand), realtime {realtime}"
    if robot_name != "frankapy":
        raise CollectionError(
            f"robot check supports --robot frankapy or franky:<host>, not {robot_name!r}"
        )

    robot = FrankapyRobot(WallClock(), connect_timeout_s=connect_timeout_s)
    robot.connect()
    return (
        robot,
        "connected: ROS master, franka_interface, skill server and gripper node all answer",
    )


def check_robot(
    robot_name: str,
    *,
    connect_timeout_s: float = 30.0,
    move_test: bool = False,
    realtime: str = "enforce",
) -> RobotCheckReport:
    """Connect to ``robot_name``, read its state, open and close its gripper, and with
    ``move_test`` move the hand 1 cm up and back. franky (``franky:<host>``, ``realtime``
    as for ``visclab record``) also reports the measured state rate and homes the gripper.

    Raises:
        CollectionError: the robot cannot be reached or a step failed (the message says
            which and what to check).
    """
    report = RobotCheckReport(robot_name)
    robot, connected = _connect(robot_name, connect_timeout_s, realtime)
    franky = robot.name == "franky"
    try:
        report.lines.append(connected)
        first = robot.read_state()
        samples, started = {id(first): first}, time.monotonic()
        while time.monotonic() - started < STATE_SAMPLE_S:
            state = robot.read_state()
            samples[id(state)] = state
            time.sleep(0.0 if franky else 0.005)  # a franky read waits for the next state
        x, y, z = first.ee_position_m
        report.lines.append(
            f"hand at ({x:.3f}, {y:.3f}, {z:.3f}) m; joints "
            + ", ".join(f"{q:.2f}" for q in first.joint_positions_rad)
            + " rad"
        )
        if franky:
            span_s = (state.time_ns - first.time_ns) * 1e-9
            rate_hz = (len(samples) - 1) / span_s if span_s > 0 else 0.0
            report.lines.append(
                f"robot state: {len(samples)} distinct states in {STATE_SAMPLE_S:g} s, "
                f"{rate_hz:.0f} Hz measured on the robot's clock (the robot sends 1 kHz; "
                "the recorder logs 100 Hz)"
            )
        else:
            report.lines.append(
                f"robot state: {len(samples)} distinct states in "
                f"{STATE_SAMPLE_S:g} s (the server publishes ≤ 100 Hz)"
            )
        report.lines.append(f"gripper width {first.gripper_width_m * 1000:.1f} mm")
        try:
            if franky:
                if not robot.homing_gripper():  # type: ignore[attr-defined]
                    raise CollectionError("the gripper homing failed: check the Franka Hand")
                homed = robot.read_state().gripper_width_m
                report.lines.append(f"gripper homed: width {homed * 1000:.1f} mm")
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
        if move_test:
            report.lines.extend(_move_test(robot))
        else:
            report.lines.append("the arm was not moved (--move-test moves it 1 cm up and back)")
    finally:
        robot.disconnect()
    return report


def _move_test(robot: Robot) -> list[str]:
    """1 cm up and back, each leg measured from the state."""
    lines = []
    for name, sign in (("up", 1.0), ("back", -1.0)):
        before = np.array(robot.read_state().ee_position_m)
        step = tuple(sign * c for c in MOVE_TEST_M)
        try:
            robot.move_linear(step, MOVE_TEST_S)  # type: ignore[arg-type]
            _wait(robot, f"the move test ({name})", MOVE_TEST_S + GRIPPER_WAIT_S)
        except RobotError as error:
            raise CollectionError(f"the move test ({name}) failed: {error}") from None
        moved = np.array(robot.read_state().ee_position_m) - before
        miss = float(np.linalg.norm(moved - np.array(step)))
        if miss > MOVE_TEST_TOLERANCE_M:
            raise CollectionError(
                f"the move test ({name}) ended {miss * 1000:.1f} mm from where it was sent "
                f"(moved {moved[2] * 1000:+.1f} mm in z)"
            )
        lines.append(f"moved {name}: {moved[2] * 1000:+.1f} mm in z ({miss * 1000:.1f} mm off)")
    return lines
