"""The frankapy backend against the real frankapy (``../shared/vendor/frankapy``) over the
ROS 1 stand-in and the simulated Control PC (``tests/ros1/``). Each defect of issue 37
that frankapy's own code or the Control PC's rules expose has a test here."""

from __future__ import annotations

import io
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from visclab.collection import CollectionError, record_session
from visclab.collection import frankapy_backend as backend
from visclab.collection.clock import WallClock
from visclab.collection.frankapy_backend import FrankapyRobot
from visclab.collection.robot import RobotError
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader
from visclab.robot_model.kinematics import jacobian

PUSH = ("motion.push_duration_s", (0.3, 0.0, 0.0), 1.0)
GRAVITY_M_S2 = 9.81


def _quiet() -> Console:
    return Console(file=io.StringIO(), width=120)


def _connected(**kwargs: object) -> FrankapyRobot:
    robot = FrankapyRobot(WallClock(), connect_timeout_s=2.0, **kwargs)  # type: ignore[arg-type]
    robot.connect()
    return robot


def _wait(robot: FrankapyRobot, timeout_s: float = 10.0, tick_s: float = 0.01) -> None:
    deadline = time.monotonic() + timeout_s
    while not robot.is_motion_done():
        assert time.monotonic() < deadline, "the command never finished"
        robot.read_state()
        time.sleep(tick_s)


def _grasp(robot: FrankapyRobot) -> None:
    robot.grasp(0.0, 60.0, 0.05)
    _wait(robot)


# -- defect 1: targets in the frame goto_pose accepts ---------------------------------------


def test_push_runs_through_the_real_goto_pose_and_lags_its_plan(control_pc) -> None:
    robot = _connected()
    start = np.array(robot.read_state().ee_position_m)
    robot.move_linear((0.3, 0.0, 0.0), 1.0)  # frankapy's goto_pose refused franka_tool_base
    _wait(robot)
    end = np.array(robot.read_state().ee_position_m)
    assert end - start == pytest.approx([0.3, 0.0, 0.0], abs=0.005)
    assert robot.last_achieved_m is not None
    skill = control_pc.skills[-1]
    assert skill.description == "GoToPose" and skill.run_time_s == 1.0
    lag_m = max(float(np.linalg.norm(planned - executed)) for _, executed, planned in skill.path)
    assert 0.02 < lag_m < 0.08  # K = 600 N/m, D = 2√K on the hand velocity: ~5 cm behind
    assert 0.1 <= skill.started_s - skill.received_s <= 0.25  # the run loop's pickup
    robot.disconnect()


# -- defects 4, 5, 6: signs, external torques, stamps ---------------------------------------


@pytest.mark.scene(object_mass_kg=0.8)
def test_held_bottle_weight_is_a_downward_load_and_efforts_are_external(control_pc) -> None:
    robot = _connected()
    _grasp(robot)
    assert control_pc.grasped
    robot.move_linear((0.0, 0.0, 0.01), 0.5)  # an impedance skill: the weight now shows
    _wait(robot)
    sample = robot.read_state()
    weight_n = 0.8 * GRAVITY_M_S2
    assert sample.ee_force_n[2] == pytest.approx(-weight_n, abs=0.5)  # on the hand: down
    expected = jacobian(sample.joint_positions_rad)[:3].T @ np.array(sample.ee_force_n)
    assert np.array(sample.joint_efforts_nm) == pytest.approx(expected, abs=0.05)
    robot.disconnect()


def test_states_are_stamped_with_the_robots_time(control_pc) -> None:
    robot = _connected()
    robot.move_linear((0.05, 0.0, 0.0), 1.0)
    stamps, robot_times = [], []
    deadline = time.monotonic() + 1.2
    rng = np.random.default_rng(0)
    while time.monotonic() < deadline:
        sample = robot.read_state()
        if not stamps or sample.time_ns != stamps[-1]:
            stamps.append(sample.time_ns)
            robot_times.append(control_pc.state_message.robot_time)
        time.sleep(float(rng.uniform(0.0, 0.02)))  # an uneven caller: stamps must not care
    steps_ms = np.diff(np.array(stamps)) * 1e-6
    assert len(steps_ms) > 20
    # the robot advances in whole milliseconds; arrival times would spread over 0-25 ms
    assert np.allclose(steps_ms, np.round(steps_ms), atol=0.01)
    _wait(robot)
    robot.disconnect()


def test_a_stalled_control_pc_is_a_fault_within_a_tenth_of_a_second(
    control_pc, monkeypatch
) -> None:
    monkeypatch.setattr(backend, "STALE_STATE_S", 0.1)  # the backend's own threshold
    robot = _connected()
    robot.read_state()
    control_pc.frozen.set()
    time.sleep(0.05)
    started = time.monotonic()
    with pytest.raises(RobotError, match="no new robot state"):
        while time.monotonic() - started < 1.0:
            robot.read_state()
            time.sleep(0.01)
    assert time.monotonic() - started < 0.2
    control_pc.frozen.clear()
    robot.disconnect()


# -- defects 9, 10, 11: the gripper and the stop ---------------------------------------------


@pytest.mark.scene(gripper_start_delay_s=0.6)
def test_a_gripper_command_is_not_settled_before_the_fingers_move(control_pc) -> None:
    robot = _connected()
    _grasp(robot)
    state = robot.read_state()
    assert state.grasped and state.gripper_width_m == pytest.approx(0.06, abs=1e-3)
    robot.disconnect()


def test_stop_keeps_a_held_bottle_and_stops_a_running_gripper_command(control_pc) -> None:
    robot = _connected()
    _grasp(robot)
    robot.move_linear((0.1, 0.0, 0.0), 1.0)
    time.sleep(0.3)
    robot.stop()
    assert robot.wait_until_stopped(5.0)
    assert control_pc.grasped
    assert "stop" not in [name for name, _ in control_pc.gripper_commands]
    assert robot.read_state().grasped
    robot.open_gripper(0.08, 0.05)
    robot.stop()  # mid-command: the gripper is stopped, nothing is held any more
    assert robot.wait_until_stopped(5.0)
    assert "stop" in [name for name, _ in control_pc.gripper_commands]
    assert not robot.read_state().grasped
    robot.disconnect()


@pytest.mark.scene(answers_preempt=False)
def test_a_stop_that_never_ends_is_fatal_to_the_session(control_pc, monkeypatch) -> None:
    monkeypatch.setattr(backend, "STOP_TIMEOUT_S", 0.5)
    robot = _connected()
    robot.move_linear((0.05, 0.0, 0.0), 10.0)
    time.sleep(0.4)
    robot.stop()  # frankapy's stop_skill now waits for a result that is not coming
    with pytest.raises(CollectionError, match=r"still stopping.*no timeout"):
        robot.home()


# -- defects 12, 13: connecting ---------------------------------------------------------------


@pytest.mark.scene(gripper_servers_reachable=False)
def test_connect_gives_up_on_servers_that_never_answer(control_pc) -> None:
    def hung(signum: int, frame: object) -> None:
        raise TimeoutError("connect hung")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.setitimer(signal.ITIMER_REAL, 5.0)
    try:
        started = time.monotonic()
        with pytest.raises(CollectionError, match=r"franka_gripper_1/homing did not answer"):
            FrankapyRobot(WallClock(), connect_timeout_s=0.5).connect()
        assert time.monotonic() - started < 2.0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def test_ctrl_c_while_frankapy_connects_is_an_interrupt_not_a_clean_exit(control_pc) -> None:
    control_pc.is_ready = False  # FrankaArm() now waits in wait_for_franka_interface
    previous = signal.getsignal(signal.SIGINT)
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    with pytest.raises(KeyboardInterrupt):  # frankapy's handler calls sys.exit(0)
        FrankapyRobot(WallClock(), connect_timeout_s=2.0).connect()
    timer.join()
    assert signal.getsignal(signal.SIGINT) is previous


def test_a_second_node_of_the_same_name_does_not_shut_visclab_down(control_pc) -> None:
    import rospy

    robot = _connected()
    rospy.MASTER.register_node("/visclab_recorder", lambda reason: None)  # robot check, say
    assert not rospy.is_shutdown()
    robot.read_state()
    robot.move_linear((0.0, 0.0, 0.01), 0.5)
    _wait(robot)
    robot.disconnect()


def test_connect_restores_visclab_signal_handlers(control_pc) -> None:
    def mine(signum: int, frame: object) -> None:
        return None

    saved = {s: signal.signal(s, mine) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        robot = _connected()
        assert all(signal.getsignal(s) is mine for s in saved)
        robot.disconnect()
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)


def test_connect_on_a_worker_thread_is_refused(control_pc) -> None:
    errors: list[BaseException] = []

    def run() -> None:
        try:
            FrankapyRobot(WallClock(), connect_timeout_s=0.5).connect()
        except BaseException as error:
            errors.append(error)

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    assert isinstance(errors[0], CollectionError) and "main thread" in str(errors[0])


def test_a_missing_control_pc_piece_is_named(control_pc) -> None:
    control_pc.shutdown()
    with pytest.raises(CollectionError, match=r"franka_interface.*start_control_pc\.sh -r 1"):
        FrankapyRobot(WallClock(), connect_timeout_s=0.3).connect()


def test_no_master_says_where_roscore_runs(control_pc) -> None:
    import rospy

    rospy.MASTER.running = False
    with pytest.raises(CollectionError, match="run roscore on this workstation"):
        FrankapyRobot(WallClock(), connect_timeout_s=0.3).connect()


def test_protocol_the_skill_would_clamp_is_refused_at_connect(control_pc) -> None:
    robot = FrankapyRobot(WallClock(), motions=[PUSH], use_impedance=False)
    with pytest.raises(CollectionError, match="CartesianPoseSkill"):
        robot.connect()
    assert control_pc.skills == []


# -- walls and faults -------------------------------------------------------------------------


def test_targets_past_the_walls_are_refused_before_frankapy_sees_them(control_pc) -> None:
    robot = _connected()
    with pytest.raises(RobotError, match="not moving"):
        robot.move_linear((0.5, 0.0, 0.0), 2.0)
    assert control_pc.skills[-1:] == [] or control_pc.skills[-1].description != "GoToPose"
    robot.disconnect()


def test_a_virtual_wall_hit_is_a_fault_even_after_it_clears(control_pc, monkeypatch) -> None:
    monkeypatch.setattr(backend, "runtime_wall_violations", lambda *args: [])  # as if unchecked
    robot = _connected(workspace_m=((-1.0, 1.0), (-1.0, 1.0), (-1.0, 2.0)))
    # inside frankapy's walls (x < 0.75) but the flange enters franka-interface's margin
    robot.move_linear((0.36, 0.0, 0.0), 1.5)
    with pytest.raises(RobotError):
        _wait(robot, tick_s=0.05)
    assert control_pc.errors == ["Robot is in collision with virtual walls!"]
    time.sleep(0.3)
    assert control_pc.is_ready  # recovered: the error cleared
    robot.disconnect()


# -- whole episodes ---------------------------------------------------------------------------


@pytest.mark.realtime  # the Control PC's controllers are Python threads, paced by the clock
def test_episode_on_the_simulated_control_pc_passes_qa(
    control_pc, tmp_path: Path, make_protocol
) -> None:
    """A whole episode: frankapy on the simulated Control PC, filmed by the simulated
    camera whose bottle follows the measured hand; QA passes with the controller's lag."""
    from visclab.qa import check_episode

    result = record_session(
        make_protocol(repetitions=1),
        SessionOptions(
            robot="frankapy",
            camera="sim",
            out=tmp_path / "s",
            yes=True,
            resolution=(320, 240),
            console=_quiet(),
            session_id="hw",
            only=["water"],
        ),
    )
    manifest = (tmp_path / "s" / "hw" / "session.json").read_text()
    assert result.statuses == {"water_000": "recorded"}, manifest
    reader = EpisodeReader(result.episodes[0])
    names = [e.name for e in reader.events()]
    assert names.index("push_start") < names.index("push_onset") < names.index("push_end")
    state = reader.robot_state()
    assert np.all(np.diff(state.time_ns) > 0)
    rate_hz = len(state) / ((state.time_ns[-1] - state.time_ns[0]) * 1e-9)
    assert 50 <= rate_hz <= 101
    push_end = next(e for e in reader.events() if e.name == "push_end")
    at_end = np.searchsorted(state.time_ns, push_end.time_ns)
    assert state.grasped[at_end] and state.grasp_force_n[at_end] == 60.0
    assert state.ee_force_n[at_end][2] < -1.0  # the bottle's weight on the hand
    report = check_episode(result.episodes[0])
    # the state rate depends on this machine's load (the Control PC is Python threads here)
    judged = [c for c in report.checks if not c.name.startswith("timing.")]
    failed = {c.name: (c.value, c.limit, c.detail) for c in judged if c.verdict != "pass"}
    assert failed == {}, failed  # the controller's ~5 cm lag and the sag are no faults
    assert {c.name.split(".")[0] for c in judged} >= {"motion", "grasp"}


def test_a_state_service_that_fails_at_connect_is_one_message(control_pc) -> None:
    import rospy

    def broken(request: object) -> object:
        raise RuntimeError("shared memory not attached")

    name = "/get_current_robot_state_server_node_1/get_current_robot_state_server"
    rospy.MASTER.register_service(name, "/get_current_robot_state_server_node_1", broken)
    with pytest.raises(CollectionError, match="robot-state service failed"):
        FrankapyRobot(WallClock(), connect_timeout_s=1.0).connect()
