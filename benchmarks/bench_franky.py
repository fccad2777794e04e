"""franky against franky-sim: the state rate it reaches, and the recorder's CPU per frame
with ``--robot franky:<host>`` against ``--robot sim`` (both filmed by the sim camera).

    python benchmarks/bench_franky.py [--resolution 640x480] [--rounds 2]

1. **State rate.** A ``FrankyRobot`` reads the state in a tight loop for 5 s: the distinct
   states per second of wall time and on the robot's clock, and how fast franky-sim's
   clock runs against the wall (a loaded machine runs it behind real time).
2. **Recorder.** The smoke protocol's water episode recorded by ``visclab record`` in a
   child process, once per robot backend and round (franky twice: ``--state-rate tick``
   and ``full``): the child's CPU seconds per frame, dropped frames, the logged state
   rate over the episode's span and over the push (push_start to push_end, robot clock),
   and the streamed states dropped (``state_dropped`` events). The sim
   camera renders each frame on the recorder's thread, so the resolution is lowered (the
   simulated lab renders a 1920 × 1440 frame in ~90 ms, see ``bench_record.py``).
3. **Full-rate stream at a real 1 kHz** (``--case stream``). franky-sim runs behind real
   time on a loaded machine, so case 2 never offers a real 1000 states/s. Here real
   franky ``RobotState`` objects are first captured from franky-sim (1 cm moves up and
   down, full-rate stream). Then they are offered again, in order, through the backend's
   own motion callback at a wall-clock 1 kHz from a thread, as franky's executor would.
   Meanwhile the main thread does the recorder's tick every 10 ms: the backend's
   ``take_streamed_states``, each sample to a real ``EpisodeSink``, and a camera frame at
   ``--fps`` (pre-rendered sim frames at ``--resolution``, JPEG-encoded by the sink's
   writer thread, as a camera that sends raw pixels). It reports the states offered,
   refused by the stream (``states_dropped``), logged, the frames dropped, and how late
   the producer and the tick ran. Check it quickly with
   ``--case stream --stream-seconds 1 --resolution 320x240``.

Prints one table; figures go to ``benchmarks/README.md`` with the date and the load.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import select
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SERVER = REPO / "tests" / "collection" / "franky_sim_server.py"
SMOKE = REPO / "protocols" / "smoke.yaml"
VISCLAB = str(Path(sys.executable).with_name("visclab"))
TICK_S = 0.01
"""The recorder's tick (100 Hz), as in ``collection/episode.py``."""
STREAM_FRAMES = 30
"""Distinct sim frames rendered for the stream case, cycled."""


def start_server() -> tuple[subprocess.Popen, str]:
    process = subprocess.Popen(
        [sys.executable, str(SERVER), "--object"], stdout=subprocess.PIPE, text=True
    )
    ready, _, _ = select.select([process.stdout], [], [], 60)
    line = process.stdout.readline() if ready else ""  # type: ignore[union-attr]
    if not line.startswith("READY "):
        process.kill()
        raise SystemExit(f"franky-sim did not start: {line!r}")
    return process, line.split()[1]


def state_rate(host: str, seconds: float = 5.0) -> dict[str, float]:
    from visclab.collection.clock import WallClock
    from visclab.collection.franky_backend import FrankyRobot

    robot = FrankyRobot(WallClock(), host, realtime="ignore")
    robot.min_sample_spacing_ms = 0.0
    robot.connect()
    try:
        first = last = robot.read_state()
        distinct, started = 1, time.monotonic()
        while time.monotonic() - started < seconds:
            state = robot.read_state()
            if state is not last:
                distinct, last = distinct + 1, state
        wall_s = time.monotonic() - started
    finally:
        robot.disconnect()
    robot_s = (last.time_ns - first.time_ns) * 1e-9
    return {
        "distinct_per_wall_s": distinct / wall_s,
        "distinct_per_robot_s": (distinct - 1) / robot_s,
        "sim_speed": robot_s / wall_s,
    }


def record(robot: str, resolution: str, out: Path) -> dict[str, float]:
    from visclab.episode_log.reader import EpisodeReader
    from visclab.formats.log_schema import EVENT_PUSH_END, EVENT_PUSH_START, EVENT_STATE_DROPPED

    robot, _, state_rate = robot.partition(" ")
    command = [VISCLAB, "record", str(SMOKE), "--robot", robot, "--camera", "sim", "--yes"]
    command += ["--only", "water", "--repetitions", "1", "--resolution", resolution]
    command += ["--out", str(out)]
    if robot != "sim":
        command += ["--realtime", "ignore", "--state-rate", state_rate or "tick"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    logs = sorted(out.glob("*/episodes/*.mcap"))
    if result.returncode != 0 or not logs:
        raise SystemExit(f"{robot}: record failed\n{result.stdout}\n{result.stderr}")
    reader = EpisodeReader(logs[0])
    state = reader.robot_state()
    span_s = (state.time_ns[-1] - state.time_ns[0]) * 1e-9
    dropped = sum(1 for e in reader.events() if e.name == "frame_dropped")
    states_dropped = sum(
        int(e.detail.split()[0]) for e in reader.events() if e.name == EVENT_STATE_DROPPED
    )
    start_ns = reader.event_time_ns(EVENT_PUSH_START) or 0
    end_ns = reader.event_time_ns(EVENT_PUSH_END) or 0
    push_ns = state.time_ns[(state.time_ns >= start_ns) & (state.time_ns <= end_ns)]
    push_span_s = (push_ns[-1] - push_ns[0]) * 1e-9 if push_ns.size > 1 else float("nan")
    return {
        "frames": reader.frame_count,
        "cpu_ms_per_frame": 1e3 * cpu_s / reader.frame_count,
        "dropped": dropped,
        "state_hz": (len(state) - 1) / span_s,
        "push_state_hz": (push_ns.size - 1) / push_span_s,
        "states": len(state),
        "states_dropped": states_dropped,
    }


def capture_states(robot: Any, count: int) -> list[Any]:
    """``count`` real franky states in robot-time order, from 1 cm moves up and down
    with the backend's full-rate stream (taken every 5 ms, so none is refused)."""
    states: list[Any] = []
    direction = 1.0
    while len(states) < count:
        robot.move_linear((0.0, 0.0, 0.01 * direction), 1.0)
        deadline = time.monotonic() + 60
        while not robot.is_motion_done():
            states += robot._stream.take_all()
            if time.monotonic() > deadline:
                raise SystemExit("franky-sim did not finish a 1 cm move within 60 s")
            time.sleep(0.005)
        states += robot._stream.take_all()
        direction = -direction
    if direction < 0:  # back where it started
        robot.move_linear((0.0, 0.0, -0.01), 1.0)
        while not robot.is_motion_done():
            time.sleep(0.005)
        robot._stream.take_all()
    ordered, newest_ms = [], -float("inf")
    for state in states:  # a motion's first state can repeat its predecessor's last
        time_ms = float(state.time.to_msec())
        if time_ms > newest_ms:
            ordered.append(state)
            newest_ms = time_ms
    return ordered[:count]


def _frames(resolution: str) -> list[np.ndarray]:
    from visclab.sim.config import SimConfig
    from visclab.sim.lab import SimLab

    width, height = (int(v) for v in resolution.split("x"))
    lab = SimLab(SimConfig(width_px=width, height_px=height, fps=30.0))
    lab.command_gripper(0.0, 60.0, 0.1, grasp=True)
    lab.advance_to(lab.time_ns + 500_000_000)
    lab.command_linear_move((0.3, 0.0, 0.0), 1.0)
    images = []
    for _ in range(STREAM_FRAMES):
        lab.advance_to(lab.time_ns + round(1e9 / STREAM_FRAMES))
        images.append(lab.render())
    return images


def stream_at_real_rate(
    host: str, seconds: float, resolution: str, fps: float, out: Path
) -> dict[str, float]:
    """Case 3: captured franky states offered at a wall-clock 1 kHz through the backend's
    callback, taken and logged by a recorder-like 100 Hz tick with frames at ``fps``."""
    from bench_record import _metadata as bench_record_metadata  # this folder's sibling
    from visclab.collection.camera import CapturedFrame
    from visclab.collection.clock import WallClock
    from visclab.collection.franky_backend import FrankyRobot
    from visclab.collection.sink import EpisodeSink
    from visclab.episode_log import EpisodeWriter
    from visclab.episode_log.reader import EpisodeReader

    count = max(int(seconds * 1000), 1)
    images = _frames(resolution)
    robot = FrankyRobot(WallClock(), host, realtime="ignore", full_rate_state=True)
    robot.connect()
    try:
        states = capture_states(robot, count)
        robot._newest_streamed_ms = -float("inf")  # the replay is new to the backend
        dropped_before = robot.states_dropped
        late_ms: list[float] = []

        def offer() -> None:
            start = time.perf_counter()
            for index, state in enumerate(states):
                wait_s = start + index * 1e-3 - time.perf_counter()
                if wait_s > 0:
                    time.sleep(wait_s)
                else:
                    late_ms.append(-wait_s * 1e3)
                robot._on_step(state)

        metadata = dataclasses.replace(bench_record_metadata("stream"), camera_fps=fps)
        log = out / "stream.mcap"
        sink = EpisodeSink(EpisodeWriter(log, metadata), drop_when_full=True)
        producer = threading.Thread(target=offer, name="franky-callback-replay", daemon=True)
        clock = WallClock()
        cpu_start = time.process_time()
        started = time.perf_counter()
        producer.start()
        tick_late_ms, frame_index, logged = 0.0, 0, 0
        next_tick, next_frame = started, started
        while producer.is_alive() or len(robot._stream):
            now = time.perf_counter()
            tick_late_ms = max(tick_late_ms, (now - next_tick) * 1e3)
            for sample in robot.take_streamed_states():
                sink.state(sample)
                logged += 1
            if now >= next_frame:
                image = images[frame_index % len(images)]
                sink.frame(CapturedFrame(image, clock.now_ns(), frame_index))
                frame_index += 1
                next_frame += 1.0 / fps
            next_tick += TICK_S
            time.sleep(max(next_tick - time.perf_counter(), 0.0))
        producer.join()
        sink.close()
        wall_s = time.perf_counter() - started
        cpu_s = time.process_time() - cpu_start
        stream_dropped = robot.states_dropped - dropped_before
    finally:
        robot.disconnect()
    reader = EpisodeReader(log)
    return {
        "offered": len(states),
        "offered_per_s": len(states) / wall_s,
        "stream_dropped": stream_dropped,
        "logged": logged,
        "in_log": len(reader.robot_state()),
        "frames": sink.frames_written,
        "frames_dropped": sink.frames_dropped,
        "producer_late_max_ms": max(late_ms, default=0.0),
        "producer_late_share": len(late_ms) / len(states),
        "tick_late_max_ms": tick_late_ms,
        "cpu_share": cpu_s / wall_s,
    }


def print_stream(figures: dict[str, float], resolution: str, fps: float) -> None:
    f = figures
    print(
        f"full-rate stream at a real 1 kHz, frames {resolution} @ {fps:g} fps: "
        f"{f['offered']:.0f} states offered ({f['offered_per_s']:.0f}/s), "
        f"{f['stream_dropped']:.0f} refused by the stream, {f['logged']:.0f} logged "
        f"({f['in_log']:.0f} in the log); {f['frames']:.0f} frames, "
        f"{f['frames_dropped']:.0f} dropped; producer late by up to "
        f"{f['producer_late_max_ms']:.1f} ms ({100 * f['producer_late_share']:.1f} % of "
        f"offers), tick late by up to {f['tick_late_max_ms']:.1f} ms; "
        f"process CPU {100 * f['cpu_share']:.0f} % of one core"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--resolution", default="640x480")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--case", choices=("all", "record", "stream"), default="all")
    parser.add_argument("--stream-seconds", type=float, default=10.0)
    parser.add_argument("--fps", type=float, default=30.0)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if args.case == "stream":
        server, host = start_server()
        try:
            with tempfile.TemporaryDirectory() as tmp:
                figures = stream_at_real_rate(
                    host, args.stream_seconds, args.resolution, args.fps, Path(tmp)
                )
        finally:
            server.terminate()
            server.wait(10)
        print_stream(figures, args.resolution, args.fps)
        return
    server, host = start_server()
    try:
        rate = state_rate(host)
        print(
            f"state: {rate['distinct_per_wall_s']:.0f} distinct/s of wall time, "
            f"{rate['distinct_per_robot_s']:.0f}/s on the robot's clock; franky-sim runs at "
            f"{rate['sim_speed']:.2f} x real time"
        )
        rows: dict[str, list[dict[str, float]]] = {
            "sim": [],
            f"franky:{host} tick": [],
            f"franky:{host} full": [],
        }
        with tempfile.TemporaryDirectory() as tmp:
            for round_index in range(args.rounds):
                for robot in rows:
                    out = Path(tmp) / f"{robot.replace(':', '_').replace(' ', '_')}-{round_index}"
                    rows[robot].append(record(robot, args.resolution, out))
            if args.case == "all":
                stream = stream_at_real_rate(
                    host, args.stream_seconds, args.resolution, args.fps, Path(tmp)
                )
    finally:
        server.terminate()
        server.wait(10)
    print(f"recorder at {args.resolution}, sim camera, {args.rounds} rounds (median):")
    for robot, runs in rows.items():
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        print(
            f"  {robot:23s} {med['cpu_ms_per_frame']:6.1f} ms CPU/frame  "
            f"{med['frames']:.0f} frames  {med['dropped']:.0f} dropped  "
            f"state {med['state_hz']:.1f} Hz ({med['states']:.0f} states), push "
            f"{med['push_state_hz']:.1f} Hz, {med['states_dropped']:.0f} states dropped"
        )
    if args.case == "all":
        print_stream(stream, args.resolution, args.fps)


if __name__ == "__main__":
    main()
