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

Prints one table; figures go to ``benchmarks/README.md`` with the date and the load.
"""

from __future__ import annotations

import argparse
import os
import resource
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SERVER = REPO / "tests" / "collection" / "franky_sim_server.py"
SMOKE = REPO / "protocols" / "smoke.yaml"
VISCLAB = str(Path(sys.executable).with_name("visclab"))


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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--resolution", default="640x480")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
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


if __name__ == "__main__":
    main()
