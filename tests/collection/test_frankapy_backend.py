"""The frankapy backend against a fake frankapy that enforces the real API's rules."""

from __future__ import annotations

import io
import json
import sys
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


def _quiet() -> Console:
    return Console(file=io.StringIO(), width=120)


def test_fake_enforces_the_real_api_rules(fake_frankapy) -> None:
    from autolab_core import RigidTransform

    arm = fake_frankapy.FrankaArm()
    pose = arm.get_pose()
    wrong = RigidTransform(pose.rotation, pose.translation, from_frame="franka_tool",
                           to_frame="base")
    with pytest.raises(ValueError, match="frame"):
        arm.goto_pose(wrong, block=False)
    with pytest.raises(ValueError, match="gripper width"):
        arm.goto_gripper(0.09)
    outside = RigidTransform(pose.rotation, pose.translation + np.array([0.5, 0, 0]),
                             "franka_tool", "world")
    with pytest.raises(ValueError, match="virtual walls"):
        arm.goto_pose(outside, block=False)
    with pytest.raises(AssertionError):
        arm.goto_pose(pose, force_thresholds=np.zeros(6), block=False)
    target = RigidTransform(pose.rotation, pose.translation + np.array([0.05, 0, 0]),
                            "franka_tool", "world")
    arm.goto_pose(target, duration=0.5, block=False)
    with pytest.raises(ValueError, match="Cannot send another command"):
        arm.goto_pose(target, duration=0.5, block=False)
    arm.goto_gripper(0.0, block=False)  # grasp defaults to False: nothing is held
    arm.stop_skill()


def test_backend_commands_follow_frankapy_rules(fake_frankapy) -> None:
    robot = FrankapyRobot(WallClock())
    robot.connect()
    arm = fake_frankapy.FAKE["instances"][-1]
    robot.grasp(0.0, 60.0, 0.1)
    assert arm.calls[-1] == ("goto_gripper", {"width": 0.0, "grasp": True, "force": 60.0,
                                              "block": False})
    with pytest.raises(RobotError, match=r"x = 0\.907 m is outside"):
        robot.move_linear((0.6, 0.0, 0.0), 1.0)
    assert not any(name == "goto_pose" for name, _ in arm.calls)  # refused before sending
    robot.move_linear((0.05, 0.0, 0.0), 0.3)
    assert arm.calls[-1] == ("goto_pose", {"duration": 0.3, "block": False})
    with pytest.raises(RobotError, match="Cannot send another command"):
        robot.move_linear((0.05, 0.0, 0.0), 0.3)
    state = robot.read_state()
    assert state.joint_positions_rad == pytest.approx(tuple(fake_frankapy.HOME_JOINTS))
    w, x, y, z = arm.get_pose().quaternion
    assert state.ee_orientation_xyzw == pytest.approx((x, y, z, w))
    robot.disconnect()
    assert ("stop_skill", {}) in arm.calls


def test_constructor_timeout_and_missing_install_are_clear_errors(
    fake_frankapy, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_frankapy.FAKE["constructor_delay_s"] = 1.0
    with pytest.raises(CollectionError, match=r"did not connect within 0\.2 s"):
        FrankapyRobot(WallClock(), connect_timeout_s=0.2).connect()
    monkeypatch.setitem(sys.modules, "frankapy", None)  # what a machine without it has
    with pytest.raises(CollectionError, match=r"not on PyPI.*--robot sim"):
        FrankapyRobot(WallClock()).connect()


def test_episode_through_fake_frankapy_and_robot_error_mid_push(
    fake_frankapy, tmp_path: Path, make_protocol, make_video
) -> None:
    video = make_video(tmp_path / "camera.avi", frames=600)
    protocol = make_protocol(repetitions=1)
    fake_frankapy.FAKE["fault_on_skill"] = 1  # skill 0 = homing, 1 = the first push
    result = record_session(
        protocol, robot="frankapy", camera=f"opencv:{video}", out=tmp_path / "s", yes=True,
        resolution=(160, 120), console=_quiet(), session_id="hw",
    )
    assert result.statuses == {"water_000": "failed", "dish_soap_000": "recorded"}
    arm = fake_frankapy.FAKE["instances"][-1]
    names = [name for name, _ in arm.calls]
    assert names.count("stop_skill") >= 1
    first_push_stop = names.index("stop_skill")
    assert names[first_push_stop - 1] in ("goto_pose", "goto_gripper")

    manifest = json.loads((tmp_path / "s" / "hw" / "session.json").read_text())
    failed = manifest["episodes"][0]
    assert "robot error" in failed["reason"] and "cartesian_reflex" in failed["reason"]
    failed_log = EpisodeReader(tmp_path / "s" / "hw" / "episodes" / "water_000.mcap")
    fault_events = [e for e in failed_log.events() if e.name == "fault"]
    assert len(fault_events) == 1 and "cartesian_reflex" in fault_events[0].detail
    assert "push_end" not in [e.name for e in failed_log.events()]

    reader = EpisodeReader(result.episodes[0])
    assert [e.name for e in reader.events()] == list(PHASE_EVENTS)
    assert (reader.metadata.robot_backend, reader.metadata.camera_backend) == (
        "frankapy", f"opencv:{video}"
    )
    assert "monotonic" in reader.metadata.clock
    state = reader.robot_state()
    assert 95 <= len(state) / ((state.time_ns[-1] - state.time_ns[0]) * 1e-9) <= 101
    push_end = reader.event_time_ns("push_end")
    at_end = np.searchsorted(state.time_ns, push_end)
    assert state.ee_position_m[at_end, 0] - state.ee_position_m[0, 0] == pytest.approx(0.3,
                                                                                       abs=0.01)
    assert state.grasped[at_end] and state.grasp_force_n[at_end] == 60.0
    assert np.sum(reader.frame_times_ns() >= push_end) >= 150


def test_stop_on_error_stops_the_session(
    fake_frankapy, tmp_path: Path, make_protocol, make_video
) -> None:
    video = make_video(tmp_path / "camera.avi", frames=200)
    fake_frankapy.FAKE["fault_on_skill"] = 1
    with pytest.raises(CollectionError, match=r"--stop-on-error.*water_000 failed.*reflex"):
        record_session(
            make_protocol(repetitions=1), robot="frankapy", camera=f"opencv:{video}",
            out=tmp_path, yes=True, resolution=(160, 120), console=_quiet(),
            stop_on_error=True, session_id="stop",
        )
    manifest = json.loads((tmp_path / "stop" / "session.json").read_text())
    assert [e["status"] for e in manifest["episodes"]] == ["failed", "pending"]
