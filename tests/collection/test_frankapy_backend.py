"""The frankapy backend against a fake frankapy/rospy/Control PC that does what the real
sources do (``tests/collection/fake_frankapy/``, issue 17)."""

from __future__ import annotations

import io
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from visclab.collection import CollectionError, record_session
from visclab.collection.clock import WallClock
from visclab.collection.frankapy_backend import FrankapyRobot
from visclab.collection.robot import RobotError
from visclab.logging import EpisodeReader
from visclab.logging.schema import PHASE_EVENTS

PUSH = ("motion.push_duration_s", (0.3, 0.0, 0.0), 1.0)


def _quiet() -> Console:
    return Console(file=io.StringIO(), width=120)


def _connected(**kwargs: object) -> FrankapyRobot:
    robot = FrankapyRobot(WallClock(), connect_timeout_s=1.0, **kwargs)  # type: ignore[arg-type]
    robot.connect()
    return robot


def _wait(robot: FrankapyRobot, timeout_s: float = 8.0, tick_s: float = 0.01) -> None:
    deadline = time.monotonic() + timeout_s
    while not robot.is_motion_done():
        assert time.monotonic() < deadline, "the command never finished"
        robot.read_state()
        time.sleep(tick_s)


# -- the fake enforces the real rules ---------------------------------------------------------


def test_fake_arm_rules(fake_frankapy) -> None:
    from autolab_core import RigidTransform

    with pytest.raises(TypeError):
        fake_frankapy.FrankaArm(init_rosnode=True)
    errors: list[BaseException] = []
    thread = threading.Thread(target=lambda: _catch(errors, fake_frankapy.FrankaArm))
    thread.start()
    thread.join()
    assert isinstance(errors[0], ValueError) and "main thread" in str(errors[0])
    previous = signal.getsignal(signal.SIGINT)
    arm = fake_frankapy.FrankaArm()
    assert signal.getsignal(signal.SIGINT) is not previous  # frankapy replaced it
    signal.signal(signal.SIGINT, previous)
    with pytest.raises(TypeError):
        arm.reset_joints(use_impedance=False)
    pose = arm.get_pose()
    with pytest.raises(AssertionError, match="duration"):
        arm.goto_pose(pose, duration=np.float64(1.0), block=False)
    with pytest.raises(ValueError, match="frame"):
        arm.goto_pose(RigidTransform(pose.rotation, pose.translation, "franka_tool", "base"))
    on_wall = RigidTransform(pose.rotation, np.array([0.75, 0.0, 0.4]), "franka_tool", "world")
    with pytest.raises(ValueError, match="virtual walls"):
        arm.goto_pose(on_wall, block=False)  # strict: on the wall is outside
    state = arm.get_robot_state()
    assert state["gripper_width"] == 0.0 and state["gripper_is_grasped"] is False


def _catch(errors: list[BaseException], function) -> None:
    try:
        function()
    except BaseException as error:
        errors.append(error)


def test_fake_skills_clamp_walls_reflex_and_blocking_stops(fake_frankapy) -> None:
    from autolab_core import RigidTransform

    arm = fake_frankapy.FrankaArm()
    signal.signal(signal.SIGINT, signal.default_int_handler)
    pc = fake_frankapy.fake_control_pc.PC
    pose = arm.get_pose()
    start_x = pose.translation[0]
    target = RigidTransform(
        pose.rotation, pose.translation + np.array([0.3, 0.0, 0.0]), "franka_tool", "world"
    )
    arm.goto_pose(target, duration=1.0, use_impedance=False)
    assert 0.17 < arm.get_pose().translation[0] - start_x < 0.22  # ~0.2 m of the 0.3 m
    assert np.all(np.diff(pc.skill["path"][:, 0]) <= 0.17 * 0.001 + 1e-9)
    arm.goto_pose(
        RigidTransform(
            pose.rotation, pose.translation + np.array([0.39, 0.0, 0.0]), "franka_tool", "world"
        ),
        duration=1.0,
    )
    assert arm.get_pose().translation[0] < 0.65  # franka-interface's runtime wall stopped it
    started = time.monotonic()
    arm.reset_joints()
    assert time.monotonic() - started >= 5.0
    pc.config["fault_on_skill"] = pc.skill_count
    arm.goto_pose(target, duration=1.0, block=False)
    time.sleep(0.35)
    with pytest.raises(fake_frankapy.FrankaArmException, match="reflex"):
        arm.is_skill_done(ignore_errors=False)
    time.sleep(0.12)
    assert arm.is_skill_done(ignore_errors=False)  # the error cleared by itself
    started = time.monotonic()
    arm.stop_gripper()
    assert time.monotonic() - started >= 2.0


# -- connect ---------------------------------------------------------------------------------


def test_connect_builds_on_main_thread_and_restores_visclab_handlers(fake_frankapy) -> None:
    def handler(signum, frame):
        return None

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        for sig in saved:
            signal.signal(sig, handler)
        robot = _connected()
        assert all(signal.getsignal(sig) is handler for sig in saved)
        import rospy

        assert rospy.NODE["init_calls"] == [{"name": "visclab_recorder", "disable_signals": True}]
        robot.disconnect()
    finally:
        for sig, previous in saved.items():
            signal.signal(sig, previous)
    errors: list[BaseException] = []
    thread = threading.Thread(target=lambda: _catch(errors, _connected))
    thread.start()
    thread.join()
    assert isinstance(errors[0], CollectionError) and "main thread" in str(errors[0])


@pytest.mark.parametrize(
    ("setting", "value", "expected"),
    [
        ("master_up", False, "ROS_MASTER_URI"),
        ("gripper_node_up", False, "franka_gripper node for robot 1.*old_gripper=0"),
        ("franka_ros_interface_up", False, "franka_ros_interface for robot 1"),
        ("robot_num", 2, "start_control_pc.sh -r 1"),
    ],
)
def test_connect_wait_is_bounded_with_a_message_per_setting(
    fake_frankapy, setting: str, value: object, expected: str
) -> None:
    fake_frankapy.fake_control_pc.PC.config[setting] = value
    started = time.monotonic()
    with pytest.raises(CollectionError, match=expected):
        FrankapyRobot(WallClock(), connect_timeout_s=0.5).connect()
    assert time.monotonic() - started < 2.0
    assert fake_frankapy.INSTANCES == []  # FrankaArm (and its endless waits) never built


def test_protocol_the_skill_would_clamp_is_refused_at_connect(fake_frankapy, monkeypatch) -> None:
    with pytest.raises(CollectionError, match=r"CartesianPoseSkill's clamp.*0\.17 m/s"):
        FrankapyRobot(WallClock(), motions=[PUSH], use_impedance=False).connect()
    assert fake_frankapy.INSTANCES == []
    import sys

    monkeypatch.setitem(sys.modules, "frankapy", None)  # what a machine without it has
    with pytest.raises(CollectionError, match=r"not on PyPI.*--robot sim"):
        FrankapyRobot(WallClock()).connect()


# -- gripper, push, faults, stop, state -----------------------------------------------------


def test_gripper_width_comes_from_the_gripper_topic_and_grasp_is_inferred(fake_frankapy) -> None:
    robot = _connected()
    arm = fake_frankapy.INSTANCES[-1]
    robot.grasp(0.0, 60.0, 0.1)
    assert arm.calls[-1] == (
        "goto_gripper",
        {"width": 0.0, "grasp": True, "force": 60.0, "block": False},
    )
    _wait(robot)
    state = robot.read_state()
    assert arm.get_robot_state()["gripper_width"] == 0.0  # franka_interface with_gripper=0
    assert state.gripper_width_m == pytest.approx(0.05, abs=1e-3)
    assert state.grasped and state.grasp_force_n == 60.0
    robot.open_gripper(0.08, 0.1)
    _wait(robot)
    assert not robot.read_state().grasped
    fake_frankapy.fake_control_pc.PC.config["object_width_m"] = 0.0
    robot.grasp(0.0, 60.0, 0.1)
    _wait(robot)
    assert not robot.read_state().grasped  # closed on nothing
    robot.open_gripper(0.08, 0.1)
    _wait(robot)
    fake_frankapy.fake_control_pc.PC.config["gripper_fails"] = True
    robot.grasp(0.0, 60.0, 0.1)
    _wait(robot)
    robot.open_gripper(0.08, 0.1)
    with pytest.raises(RobotError, match="instead of opening"):
        _wait(robot)
    robot.disconnect()


def test_push_uses_impedance_min_jerk_and_walls_are_checked(fake_frankapy) -> None:
    robot = _connected(motions=[PUSH])
    arm = fake_frankapy.INSTANCES[-1]
    with pytest.raises(RobotError, match=r"flange frame.*front wall"):
        robot.move_linear((0.36, 0.0, 0.0), 2.0)  # x = 0.667 m: inside frankapy's walls
    with pytest.raises(RobotError, match=r"CartesianPoseSkill|Franka limit"):
        robot.move_linear((0.3, 0.0, 0.0), 0.2)
    assert not any(name == "goto_pose" for name, _ in arm.calls)
    start = robot.read_state().ee_position_m
    robot.move_linear((0.3, 0.0, 0.0), 1.0)
    assert arm.calls[-1] == (
        "goto_pose",
        {"duration": 1.0, "use_impedance": True, "block": False, "ignore_errors": False},
    )
    with pytest.raises(RobotError, match="Cannot send another command"):
        robot.move_linear((0.01, 0.0, 0.0), 0.5)
    _wait(robot)
    end = robot.read_state().ee_position_m
    assert end[0] - start[0] == pytest.approx(0.3, abs=0.002)
    assert robot.last_achieved_m[0] == pytest.approx(0.3, abs=0.002)
    robot.disconnect()


def test_transient_reflex_is_caught_even_with_slow_polls(fake_frankapy) -> None:
    pc = fake_frankapy.fake_control_pc.PC
    robot = _connected()
    pc.config["fault_on_skill"] = pc.skill_count
    robot.move_linear((0.3, 0.0, 0.0), 1.0)
    with pytest.raises(RobotError, match="reflex"):
        _wait(robot, tick_s=0.01)
    robot.stop()
    assert robot.wait_until_stopped(5.0)
    pc.config["fault_on_skill"] = pc.skill_count
    robot.move_linear((-0.05, 0.0, 0.0), 1.0)
    time.sleep(1.0)  # nobody polled while the error showed: it has cleared
    with pytest.raises(RobotError, match=r"ended .* from its target"):
        robot.is_motion_done()
    robot.disconnect()


def test_stop_runs_in_the_background_while_state_is_read(fake_frankapy) -> None:
    robot = _connected()
    arm = fake_frankapy.INSTANCES[-1]
    robot.move_linear((0.2, 0.0, 0.0), 1.0)
    started = time.monotonic()
    robot.stop()
    assert time.monotonic() - started < 0.1
    readings = 0
    while not robot.is_stop_done():
        robot.read_state()
        readings += 1
        time.sleep(0.01)
        assert time.monotonic() - started < 5.0
    assert readings > 100  # ≥ 2 s of stop_gripper, never blind
    threads = {call[1].get("thread") for call in arm.calls if call[0].startswith("stop_")}
    assert threads == {"frankapy-stop"}
    robot.disconnect()


def test_resent_states_are_the_same_sample(fake_frankapy) -> None:
    robot = _connected()
    first = robot.read_state()
    assert robot.read_state() is first  # within the 10 ms the server resends
    time.sleep(0.02)
    assert robot.read_state() is not first
    robot.disconnect()


# -- whole episodes --------------------------------------------------------------------------


def test_episode_on_fake_hardware_logs_true_rate_and_achieved_push(
    fake_frankapy, tmp_path: Path, make_protocol, make_video
) -> None:
    video = make_video(tmp_path / "camera.avi", frames=600)
    started = time.monotonic()
    result = record_session(
        make_protocol(repetitions=1),
        robot="frankapy",
        camera=f"opencv:{video}",
        out=tmp_path / "s",
        yes=True,
        resolution=(160, 120),
        console=_quiet(),
        session_id="hw",
        only=["water"],
    )
    assert time.monotonic() - started > 5.0  # homing is reset_joints' 5 s
    assert result.statuses == {"water_000": "recorded"}
    reader = EpisodeReader(result.episodes[0])
    assert [e.name for e in reader.events()] == list(PHASE_EVENTS)
    state = reader.robot_state()
    assert np.all(np.diff(state.time_ns) > 0)
    rate_hz = len(state) / ((state.time_ns[-1] - state.time_ns[0]) * 1e-9)
    assert 50 <= rate_hz <= 101
    push_end = next(e for e in reader.events() if e.name == "push_end")
    assert re.search(r"achieved \(0\.(29[89]|30[01])\d, 0\.0000, 0\.0000\) m", push_end.detail)
    at_end = np.searchsorted(state.time_ns, push_end.time_ns)
    assert state.grasped[at_end] and state.grasp_force_n[at_end] == 60.0
    assert state.gripper_width_m[at_end] == pytest.approx(0.05, abs=1e-3)


def test_fault_mid_push_keeps_recording_while_stopping(
    fake_frankapy, tmp_path: Path, make_protocol, make_video
) -> None:
    video = make_video(tmp_path / "camera.avi", frames=600)
    fake_frankapy.fake_control_pc.PC.config["fault_on_skill"] = 1  # 0 homing, 1 the push
    with pytest.raises(CollectionError, match=r"--stop-on-error.*water_000 failed.*reflex"):
        record_session(
            make_protocol(repetitions=1),
            robot="frankapy",
            camera=f"opencv:{video}",
            out=tmp_path,
            yes=True,
            resolution=(160, 120),
            console=_quiet(),
            stop_on_error=True,
            session_id="stop",
            only=["water"],
        )
    log = next((tmp_path / "stop" / "episodes").glob("water_000*.mcap"))
    reader = EpisodeReader(log)
    fault = [e for e in reader.events() if e.name == "fault"]
    assert len(fault) == 1 and "reflex" in fault[0].detail
    state = reader.robot_state()
    assert np.sum(state.time_ns > fault[0].time_ns) >= 50  # ≥ 0.5 s logged during the stop
