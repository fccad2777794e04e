"""The franky backend end to end: the real franky client against a real franky-sim server.

Each server is its own process (``franky_sim_server.py``) on a loopback address, headless,
and is stopped afterwards; every wait is bounded. The episodes are recorded by the
``visclab`` command itself and judged from the files it writes: the MCAP log opened with
the project's reader, ``visclab qa``, the push measured from the logged state.
"""

from __future__ import annotations

import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "franky", reason="franky-control is not installed (pip install visclab[franky])"
)
pytest.importorskip("franky_sim", reason="franky-sim is not installed (the franky-test extra)")

from visclab.collection.session import SessionOptions
from visclab.episode_log.reader import EpisodeReader
from visclab.formats.log_schema import (
    EVENT_ABORTED,
    EVENT_FAULT,
    EVENT_PUSH_END,
    EVENT_PUSH_ONSET,
    EVENT_PUSH_START,
    EVENT_SETTLE_END,
    EVENT_STATE_DROPPED,
)
from visclab.formats.protocol import load_protocol
from visclab.qa import check_episode
from visclab.robot_model.kinematics import tcp_pose
from visclab.robot_model.safety import min_jerk_fraction, min_jerk_peaks

# franky-sim serves libfranka's 1 kHz protocol in real time: a starved server skips ticks
pytestmark = pytest.mark.realtime

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
SERVER = HERE / "franky_sim_server.py"
SMOKE = REPO / "protocols" / "smoke.yaml"
VISCLAB = [str(Path(sys.executable).with_name("visclab"))]
SERVER_START_TIMEOUT_S = 60.0
RECORD_TIMEOUT_S = 240.0


@contextmanager
def franky_sim(*args: str) -> Iterator[str]:
    """A franky-sim server process; yields its loopback address, kills it afterwards."""
    process = subprocess.Popen(
        [sys.executable, str(SERVER), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        ready, _, _ = select.select([process.stdout], [], [], SERVER_START_TIMEOUT_S)
        line = process.stdout.readline() if ready else ""  # type: ignore[union-attr]
        if not line.startswith("READY "):
            pytest.fail(f"franky-sim did not start within {SERVER_START_TIMEOUT_S:g} s: {line!r}")
        yield line.split()[1]
    finally:
        process.terminate()
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)


@pytest.fixture(scope="module")
def held_object_host() -> Iterator[str]:
    """A server whose hand starts at the smoke protocol's start around a sprung block."""
    with franky_sim("--object") as host:
        yield host


def record(
    host: str, out: Path, *extra: str, protocol: Path = SMOKE
) -> subprocess.CompletedProcess:
    command = [*VISCLAB, "record", str(protocol), "--robot", f"franky:{host}", "--camera", "sim"]
    command += ["--realtime", "ignore", "--yes", "--resolution", "160x120", "--only", "water"]
    command += ["--repetitions", "1", "--out", str(out), *extra]
    return subprocess.run(
        command, capture_output=True, text=True, timeout=RECORD_TIMEOUT_S, cwd=REPO
    )


def only_log(out: Path) -> Path:
    logs = sorted(out.glob("*/episodes/*.mcap"))
    assert len(logs) == 1, logs
    return logs[0]


def hand_positions_m(joint_positions_rad: np.ndarray) -> np.ndarray:
    """The simulated hand itself: the TCP of the logged joints. franky-sim's ``O_T_EE`` (the
    log's ``ee_position_m``) is the TCP of its *desired* joints, ahead of the hand by up to
    5 cm mid-motion (docs/franky.md, "franky-sim's O_T_EE is the desired pose")."""
    return np.array([tcp_pose(q)[0] for q in joint_positions_rad])


def push_figures(reader: EpisodeReader) -> dict[str, float]:
    """The push as logged: distance and the duration of the best-fitting minimum-jerk
    profile started at push_start. On franky-sim this is the profile the backend
    commanded (its ``O_T_EE`` is the desired pose), not the simulated hand."""
    state = reader.robot_state()
    start_ns = reader.event_time_ns(EVENT_PUSH_START)
    end_ns = reader.event_time_ns(EVENT_PUSH_END)
    assert start_ns is not None and end_ns is not None
    t_s = (state.time_ns - start_ns) * 1e-9
    before = state.ee_position_m[t_s <= 0][-1]
    after = state.ee_position_m[state.time_ns >= end_ns][0]
    distance_m = float(np.linalg.norm(after - before))
    window = (t_s >= 0) & (state.time_ns <= end_ns)
    travel = np.linalg.norm(state.ee_position_m[window] - before, axis=1)
    durations = np.arange(0.5, 1.5, 0.001)
    errors = [
        np.abs(
            travel - distance_m * np.array([min_jerk_fraction(t / d) for t in t_s[window]])
        ).max()
        for d in durations
    ]
    return {
        "distance_m": distance_m,
        "duration_s": float(durations[int(np.argmin(errors))]),
    }


LOADED_MACHINE_QA = """
qa:
  peak_acceleration_ratio: 8.0
"""
"""Without a real-time kernel (``--realtime ignore``) on a loaded CI machine franky's
control loop misses a command now and then; franky-sim then holds the last one and the
hand jerks for a tick, which QA's acceleration, differentiated from the raw 100 Hz states,
read as a 3-8 × peak (about one episode in four here). QA now low-passes at 10 Hz, but a
100 Hz sample that catches a held state still counts for 10 ms: kept, not re-measured
(docs/franky.md, "Under load"). Every other check keeps its limit."""


def test_smoke_episode_end_to_end(held_object_host: str, tmp_path: Path) -> None:
    protocol = tmp_path / "smoke.yaml"
    protocol.write_text(SMOKE.read_text() + LOADED_MACHINE_QA)
    result = record(held_object_host, tmp_path / "s", protocol=protocol)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "--realtime ignore" in result.stdout  # the warning that it is for simulators
    log = only_log(tmp_path / "s")
    reader = EpisodeReader(log)
    assert reader.close_status == "complete"
    assert reader.frame_count >= 150
    assert reader.message_count("/tf") > 0
    figures = push_figures(reader)
    steps_ns = np.diff(reader.robot_state().time_ns)
    assert np.all(steps_ns % 1_000_000 == 0)  # the robot's own 1 kHz clock, not arrival times
    assert steps_ns.min() >= 5_000_000  # at most one sample per 5 ms
    planned_s = load_protocol(SMOKE).motion.push_duration_s
    speed_m_s, _, _ = min_jerk_peaks(0.30, planned_s)
    # The peak speed as QA reads it, over the plan's: on the low-passed path, since a control
    # cycle franky runs late holds the pose for 1 ms, which a difference between the logged
    # states reads as a spike (docs/franky.md).
    peak = check_episode(log).check("motion.peak_speed")
    assert peak is not None
    figures["peak_speed_m_s"] = peak.value * speed_m_s
    assert abs(figures["distance_m"] - 0.30) <= 0.002, figures
    assert abs(figures["duration_s"] - planned_s) <= 0.05, figures
    assert abs(figures["peak_speed_m_s"] - speed_m_s) <= 0.1 * speed_m_s, figures
    # the simulated hand (the logged joints' TCP) trails that profile by franky-sim's joint
    # controller lag and arrives: the whole 0.30 m by the end of the log, within 2 mm
    state = reader.robot_state()
    hand_m = hand_positions_m(state.joint_positions_rad)
    start_ns = reader.event_time_ns(EVENT_PUSH_START)
    assert start_ns is not None
    rest_m = hand_m[state.time_ns <= start_ns][-1]
    settled_ns = reader.event_time_ns(EVENT_SETTLE_END)
    assert settled_ns is not None
    settled_m = hand_m[state.time_ns <= settled_ns][-1]
    assert abs(float(np.linalg.norm(settled_m - rest_m)) - 0.30) <= 0.002, settled_m - rest_m
    qa = subprocess.run([*VISCLAB, "qa", str(log)], capture_output=True, text=True, timeout=120)
    assert qa.returncode == 0, qa.stdout + qa.stderr


def test_robot_check_reads_the_rate_homes_the_gripper_and_moves_1_cm(
    held_object_host: str,
) -> None:
    command = [*VISCLAB, "robot", "check", "--robot", f"franky:{held_object_host}"]
    command += ["--realtime", "ignore", "--move-test"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=REPO)
    assert result.returncode == 0, result.stdout + result.stderr
    out = " ".join(result.stdout.split())
    rate_hz = float(out.split(" Hz measured")[0].rsplit(" ", 1)[1])
    assert rate_hz > 500  # franky-sim sends 1 kHz; a loaded machine runs it a little slower
    assert "gripper homed" in out and "holds something" in out
    # franky-sim reports its desired pose, so the move reads exactly 10.0 mm there; a real
    # hand reads its tracking error more or less: judged to 1 mm
    up_mm = float(out.split("moved up: ")[1].split(" mm")[0])
    back_mm = float(out.split("moved back: ")[1].split(" mm")[0])
    assert abs(up_mm - 10.0) <= 1.0 and abs(back_mm + 10.0) <= 1.0, out


def test_realtime_enforce_by_default_says_what_is_missing(held_object_host: str) -> None:
    command = [*VISCLAB, "robot", "check", "--robot", f"franky:{held_object_host}"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=REPO)
    out = " ".join((result.stdout + result.stderr).split())
    assert "Traceback" not in out
    assert "warning: --realtime ignore" not in out
    if result.returncode == 0:  # a machine with real-time priority connects as it should
        assert "realtime enforce" in out
    else:
        assert "no real-time priority for the control loop" in out
        assert "PREEMPT_RT" in out


@pytest.mark.parametrize("state_rate", ["tick", "full"])
def test_ctrl_c_mid_push_stops_the_arm_and_closes_the_log(tmp_path: Path, state_rate: str) -> None:
    pid_file = tmp_path / "pid"
    with franky_sim("--object", "--die-at", "0.05", "--signal-file", str(pid_file)) as host:
        command = [*VISCLAB, "record", str(SMOKE), "--robot", f"franky:{host}", "--camera"]
        command += ["sim", "--realtime", "ignore", "--yes", "--resolution", "160x120"]
        command += ["--only", "water", "--repetitions", "1", "--out", str(tmp_path / "s")]
        command += ["--state-rate", state_rate]
        process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO
        )
        pid_file.write_text(str(process.pid))
        stdout, stderr = process.communicate(timeout=RECORD_TIMEOUT_S)
    assert process.returncode == 128 + signal.SIGINT, stdout + stderr
    assert "Traceback" not in stderr
    reader = EpisodeReader(only_log(tmp_path / "s"))
    aborted_ns = reader.event_time_ns(EVENT_ABORTED)
    assert aborted_ns is not None
    state = reader.robot_state()
    assert (state.time_ns > aborted_ns).sum() >= 5  # the log kept receiving state
    if state_rate == "full":  # every state of the stop motion
        assert np.diff(state.time_ns[state.time_ns > aborted_ns]).max() <= 2_000_000
    # the stop motion has ended: franky-sim's O_T_EE, its desired pose, stands still ...
    last_40_ms = state.time_ns >= state.time_ns[-1] - 40_000_000
    assert np.ptp(state.ee_position_m[last_40_ms], axis=0).max() < 0.0005
    # ... and the hand itself (not that pose) stopped short of the push end, closing in on
    # where the stop ended: franky-sim's joint controller trails by 0.1 s (docs/franky.md)
    hand_m = hand_positions_m(state.joint_positions_rad)
    assert hand_m[:, 0].max() < 0.31 + 0.25, hand_m[:, 0].max()  # not pushed through
    assert np.linalg.norm(hand_m[-1] - state.ee_position_m[-1]) < 0.02


def test_server_killed_mid_push_fails_the_episode_readably(tmp_path: Path) -> None:
    with franky_sim("--object", "--die-at", "0.1") as host:
        result = record(host, tmp_path, "--repetitions", "2")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    logs = sorted(tmp_path.glob("*/episodes/*.mcap"))
    assert len(logs) == 1  # the second episode never started
    reader = EpisodeReader(logs[0])
    faults = [e.detail for e in reader.events() if e.name == EVENT_FAULT]
    hand_m = hand_positions_m(reader.robot_state().joint_positions_rad)
    assert hand_m[:, 0].max() > 0.31 + 0.09  # the hand was logged until the server died
    assert faults and "robot error" in faults[0], faults
    assert "not connected (or lost)" in result.stdout + result.stderr


def connect_within(robot, timeout_s: float = 60.0) -> None:
    """``robot.connect()`` on a helper thread, waited for at most ``timeout_s`` (franky's
    connect waits without a limit for a server that does not take the client)."""
    import threading

    errors: list[BaseException] = []

    def connect() -> None:
        try:
            robot.connect()
        except BaseException as error:  # handed to the test thread
            errors.append(error)

    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(timeout_s)
    assert not thread.is_alive(), f"connect did not return within {timeout_s:g} s"
    if errors:
        raise errors[0]


def test_a_reflex_mid_push_fails_the_episode_and_only_recovery_clears_it(tmp_path: Path) -> None:
    from visclab.collection.clock import WallClock
    from visclab.collection.errors import CollectionError
    from visclab.collection.franky_backend import FrankyRobot

    with franky_sim("--object", "--reflex-at", "0.1") as host:
        result = record(host, tmp_path)
        assert result.returncode == 1, result.stdout + result.stderr
        assert "Traceback" not in result.stderr
        reader = EpisodeReader(only_log(tmp_path))  # readable
        faults = [e for e in reader.events() if e.name == EVENT_FAULT]
        assert faults and "ControlException" in faults[0].detail, faults
        assert "aborted by reflex" in faults[0].detail and "cartesian_reflex" in faults[0].detail
        state = reader.robot_state()
        # the robot braked by itself; the stop motion it refuses ends the stop at once,
        # after the state at the fault has been logged
        assert (state.time_ns >= faults[0].time_ns).sum() >= 1
        hand_m = hand_positions_m(state.joint_positions_rad)
        assert 0.31 + 0.09 < hand_m[:, 0].max() < 0.31 + 0.2  # stopped at the reflex
        # the robot stays in its reflex: `robot check` says so in one line ...
        command = [*VISCLAB, "robot", "check", "--robot", f"franky:{host}", "--realtime"]
        check = subprocess.run(
            [*command, "ignore"], capture_output=True, text=True, timeout=120, cwd=REPO
        )
        assert check.returncode != 0 and "Traceback" not in check.stderr
        assert "in a reflex or has errors" in " ".join((check.stdout + check.stderr).split())
        # ... a connect without motion.auto_error_recovery is refused and lets go of the
        # robot (the refused backend still exists) ...
        refused = FrankyRobot(WallClock(), host, realtime="ignore")
        with pytest.raises(CollectionError, match="in a reflex or has errors"):
            connect_within(refused)
        # ... and one with it recovers at connect, and the arm moves again
        robot = FrankyRobot(WallClock(), host, realtime="ignore", auto_error_recovery=True)
        connect_within(robot)
        try:
            robot.move_linear((0.0, 0.0, 0.01), 0.5)
            deadline = time.monotonic() + 60
            while not robot.is_motion_done():
                assert time.monotonic() < deadline
                time.sleep(0.01)
        finally:
            robot.disconnect()


def test_the_state_at_a_stop_is_logged_whatever_the_state_spacing() -> None:
    """A stop takes the robot's newest state at once, inside the polling's spacing: after a
    reflex the arm sends no newer one, and the episode must log the state it faulted in."""
    from visclab.collection.clock import WallClock
    from visclab.collection.franky_backend import FrankyRobot

    with franky_sim() as host:
        robot = FrankyRobot(WallClock(), host, realtime="ignore")
        robot.min_sample_spacing_ms = 60_000.0  # the polling would take no second state
        connect_within(robot)
        try:
            before = robot.read_state()
            deadline = time.monotonic() + 5
            while robot.episode_clock.now_ns() <= before.time_ns:  # the robot's time moves on
                assert time.monotonic() < deadline
                time.sleep(0.001)
            assert robot.read_state().time_ns == before.time_ns  # the spacing holds ...
            robot.stop()
            at_stop = robot.read_state()
            assert at_stop.time_ns > before.time_ns  # ... except for the state at the stop
            assert robot.read_state().time_ns == at_stop.time_ns  # once
        finally:
            robot.disconnect()


def test_push_into_a_wall_stops_at_the_force_limit(tmp_path: Path) -> None:
    with franky_sim("--object", "--wall-at", "0.12") as host:
        result = record(host, tmp_path)
    assert result.returncode == 1, result.stdout + result.stderr
    reader = EpisodeReader(only_log(tmp_path))
    faults = [e.detail for e in reader.events() if e.name == EVENT_FAULT]
    state = reader.robot_state()
    assert faults and "contact force exceeded" in faults[0], faults
    assert state.ee_position_m[:, 0].max() < 0.31 + 0.25  # stopped well short of the push end
    # franky-sim's logged O_T_EE is the commanded pose mid-motion (docs/franky.md, "Why the
    # wall test stops 6 cm late"): the hand itself, from the logged joints, has stopped
    # within 2 cm of the wall at +0.12 m 50 ms after the force crossed the limit
    trip_ns = state.time_ns[np.argmax(np.linalg.norm(state.ee_force_n, axis=1) > 20.0)]
    braked = np.searchsorted(state.time_ns, trip_ns + 50_000_000)
    hand_x_m = tcp_pose(state.joint_positions_rad[braked])[0][0]
    assert hand_x_m < 0.31 + 0.12 + 0.02, hand_x_m
    force_n = np.linalg.norm(state.ee_force_n, axis=1)
    assert force_n.max() > 20.0  # the schema's sign: the wall pushes the hand back (−x)
    assert state.ee_force_n[int(np.argmax(force_n)), 0] < 0


def test_homing_from_franky_sims_pose_then_a_grasp_on_nothing_fails_before_the_push(
    tmp_path: Path,
) -> None:
    with franky_sim("--stock-start") as host:
        result = record(host, tmp_path)
    assert result.returncode == 1, result.stdout + result.stderr
    reader = EpisodeReader(only_log(tmp_path))
    names = [e.name for e in reader.events()]
    faults = [e.detail for e in reader.events() if e.name == EVENT_FAULT]
    state = reader.robot_state()
    assert EVENT_PUSH_START not in names
    assert faults and "grasp failed" in faults[0], faults
    hand_m = hand_positions_m(state.joint_positions_rad)
    assert np.ptp(hand_m[:, 0]) < 0.002  # the arm never moved in the episode
    assert np.abs(hand_m[0] - (0.31, 0.0, 0.49)).max() < 0.005  # homed there


def test_a_host_that_does_not_answer_is_one_message(tmp_path: Path) -> None:
    result = record("127.0.0.250", tmp_path)
    assert result.returncode != 0
    assert "does not answer on the FCI port 1337" in result.stderr + result.stdout
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.iterdir())  # refused before the session folder was made


def test_franky_without_a_host_is_refused(tmp_path: Path) -> None:
    command = [*VISCLAB, "record", str(SMOKE), "--robot", "franky", "--yes", "--out", str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=REPO)
    assert result.returncode != 0
    assert "--robot franky:<host>" in result.stderr + result.stdout
    assert "Traceback" not in result.stderr


def test_full_rate_state_logs_the_push_at_the_robots_1_khz_without_drops(
    held_object_host: str, tmp_path: Path
) -> None:
    result = record(held_object_host, tmp_path, "--state-rate", "full")
    assert result.returncode == 0, result.stdout + result.stderr
    reader = EpisodeReader(only_log(tmp_path))
    assert reader.close_status == "complete"
    assert [e.detail for e in reader.events() if e.name == EVENT_STATE_DROPPED] == []
    state = reader.robot_state()
    start_ns = reader.event_time_ns(EVENT_PUSH_START)
    end_ns = reader.event_time_ns(EVENT_PUSH_END)
    assert start_ns is not None and end_ns is not None
    push_ns = state.time_ns[(state.time_ns >= start_ns) & (state.time_ns <= end_ns)]
    rate_hz = (push_ns.size - 1) / ((push_ns[-1] - push_ns[0]) * 1e-9)
    assert rate_hz >= 900, rate_hz  # on the robot's clock: every state of the motion
    onset_ns = reader.event_time_ns(EVENT_PUSH_ONSET)  # franky starts a motion ms after move()
    assert onset_ns is not None
    moving_ns = push_ns[push_ns >= onset_ns]
    # Without a real-time kernel (--realtime ignore) a control cycle can run late, and
    # libfranka then reads only the newest state: a rare 2–3 ms step on the robot's clock
    # (docs/franky.md). What the recorder loses shows as a drop event (above) or a stretch.
    steps_ns = np.diff(moving_ns)
    assert steps_ns.max() <= 5_000_000  # no stretch of the motion left out
    assert np.mean(steps_ns == 1_000_000) >= 0.99, np.unique(steps_ns, return_counts=True)
    assert np.all(np.diff(state.time_ns) % 1_000_000 == 0)  # the robot's own stamps
    assert abs(push_figures(reader)["distance_m"] - 0.30) <= 0.002
    # QA judges the 1 kHz log as it judges 100 Hz: its default limits, peaks included
    log = only_log(tmp_path)
    qa = subprocess.run([*VISCLAB, "qa", str(log)], capture_output=True, text=True, timeout=120)
    assert qa.returncode == 0, qa.stdout + qa.stderr


def test_a_full_state_stream_drops_and_counts_and_the_motion_runs_on(
    held_object_host: str,
) -> None:
    from visclab.collection.clock import WallClock
    from visclab.collection.franky_backend import FrankyRobot
    from visclab.collection.state_stream import StateStream

    robot = FrankyRobot(WallClock(), held_object_host, realtime="ignore", full_rate_state=True)
    robot.connect()
    try:
        robot._stream = StateStream(capacity=5)  # a recorder that never takes: full at once
        start_ns = robot.read_state().time_ns
        robot.move_linear((0.0, 0.0, 0.01), 0.5)
        deadline = time.monotonic() + 60
        while not robot.is_motion_done():  # the motion ends on its own: nothing waited
            assert time.monotonic() < deadline
            time.sleep(0.01)
        end_ns = robot.read_state().time_ns
        taken = robot.take_streamed_states()
        assert len(taken) == 5
        assert robot.states_dropped == robot._stream.offered - 5
        assert robot.states_dropped >= 0.8 * (end_ns - start_ns) * 1e-6 - 5  # ~every 1 ms
        robot.move_linear((0.0, 0.0, -0.01), 0.5)  # back where the next test expects it
        while not robot.is_motion_done():
            assert time.monotonic() < deadline
            time.sleep(0.01)
    finally:
        robot.disconnect()


def test_a_recorder_behind_the_stream_logs_state_dropped_and_records_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a server of its own: franky-sim serves one client at a time, and this test's
    in-process connect must not wait on the previous test's in-process client."""
    import functools
    import io

    from rich.console import Console

    from visclab.collection import franky_backend
    from visclab.collection.session import record_session
    from visclab.collection.state_stream import StateStream

    # room for one state: the recorder takes the stream every 10 ms, franky offers every 1 ms
    monkeypatch.setattr(franky_backend, "StateStream", functools.partial(StateStream, capacity=1))
    with franky_sim("--object") as host:
        record_session(
            SMOKE,
            SessionOptions(
                robot=f"franky:{host}",
                camera="sim",
                out=tmp_path,
                only=["water"],
                repetitions=1,
                yes=True,
                resolution=(160, 120),
                realtime="ignore",
                state_rate="full",
                console=Console(file=io.StringIO()),
            ),
        )
    reader = EpisodeReader(only_log(tmp_path))
    assert reader.close_status == "complete"
    drops = [e.detail for e in reader.events() if e.name == EVENT_STATE_DROPPED]
    counts = [int(detail.split()[0]) for detail in drops]
    assert counts and min(counts) >= 1, drops
    total = int(drops[-1].split("(")[-1].split()[0])  # "(N in this episode)"
    assert total == sum(counts) >= 500, drops  # most of the ~2 s of motion at 1 kHz
    assert EVENT_PUSH_END in [e.name for e in reader.events()]  # the episode went on
