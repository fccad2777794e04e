"""Recorder throughput: 60 s at 1920 × 1440, 30 fps, 100 Hz state — drops and CPU cost.

The simulated lab renders a 1920 × 1440 frame in ~90 ms on this machine, far from 30 fps,
so frames are pre-rendered by the sim (a short loop of real sloshing images) and
delivered at 30 fps by a Camera on its own thread, stamped on the wall clock — as a real
camera would. The robot is a scripted arm (minimum-jerk push in wall time) whose state
costs what a driver poll costs, so the figure is the recorder's own cost: the 100 Hz
tick, the frame queue, JPEG encoding and MCAP writing. ``--with-sim`` drives the real
simulated lab (pymunk + sloshing physics) instead, to show what the physics adds.

The reference is a bare loop over the same frames in the same process: JPEG encode +
``EpisodeWriter.write_frame``, nothing else. Target: recorder CPU per frame ≤ 1.25 × that.

    .venv/bin/python benchmarks/bench_record.py            # ~90 s
    .venv/bin/python benchmarks/bench_record.py --duration-s 10 --resolution 640x480
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from visclab.collection import parse_protocol
from visclab.collection.camera import Camera, CapturedFrame
from visclab.collection.clock import Clock, WallClock
from visclab.collection.episode import EpisodeRecorder, record_episode
from visclab.collection.robot import Robot
from visclab.collection.safety import min_jerk_fraction
from visclab.collection.sink import EpisodeSink, encode_jpeg
from visclab.logging import EpisodeWriter, inspect_log
from visclab.logging.schema import EpisodeMetadata, RobotStateSample

LOOP_FRAMES = 30


class PrerenderedCamera(Camera):
    """Delivers a loop of images at ``fps`` from a thread, stamped when delivered."""

    name = "prerendered"

    def __init__(self, images: list[np.ndarray], clock: Clock, fps: float) -> None:
        self._images = images
        self._clock = clock
        self._fps = fps
        self._lock = threading.Lock()
        self._buffer: list[CapturedFrame] = []
        self._latest: CapturedFrame | None = None
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    def connect(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        start_s, index = time.monotonic(), 0
        while self._running.is_set():
            delay_s = start_s + index / self._fps - time.monotonic()
            if delay_s > 0:
                time.sleep(delay_s)
            frame = CapturedFrame(self._images[index % len(self._images)],
                                  self._clock.now_ns(), index)
            with self._lock:
                self._buffer.append(frame)
                self._latest = frame
            index += 1

    def disconnect(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join()

    @property
    def fps(self) -> float:
        return self._fps

    @property
    def resolution(self) -> tuple[int, int]:
        height, width = self._images[0].shape[:2]
        return width, height

    def drain(self) -> list[CapturedFrame]:
        with self._lock:
            frames, self._buffer = self._buffer, []
        return frames

    def latest(self) -> CapturedFrame | None:
        return self._latest


class ScriptedRobot(Robot):
    """A hand that moves in wall time with minimum-jerk timing and holds what it grasps."""

    name = "scripted"

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._position = np.array([0.31, 0.0, 0.2])
        self._move: tuple[float, float, np.ndarray, np.ndarray] | None = None
        self._width = 0.08
        self._gripper_until_s = 0.0

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    @property
    def is_connected(self) -> bool:
        return True

    def home(self) -> None:
        pass

    def grasp(self, width_m: float, force_n: float, speed_m_s: float) -> None:
        self._width, self._gripper_until_s = 0.05, time.monotonic() + 0.3

    def open_gripper(self, width_m: float, speed_m_s: float) -> None:
        self._width, self._gripper_until_s = width_m, time.monotonic() + 0.3

    def move_linear(self, displacement_m, duration_s, profile="minimum_jerk") -> None:
        start = self._now_position()
        self._move = (time.monotonic(), duration_s, start, start + np.asarray(displacement_m))

    def _now_position(self) -> np.ndarray:
        if self._move is None:
            return self._position
        t0, duration_s, start, end = self._move
        fraction = min_jerk_fraction((time.monotonic() - t0) / duration_s)
        self._position = start + fraction * (end - start)
        return self._position

    def is_motion_done(self) -> bool:
        now_s = time.monotonic()
        arm_done = self._move is None or now_s >= self._move[0] + self._move[1]
        return arm_done and now_s >= self._gripper_until_s

    def stop(self) -> None:
        self._move = None

    def read_state(self) -> RobotStateSample:
        x, y, z = (float(v) for v in self._now_position())
        return RobotStateSample(
            time_ns=self._clock.now_ns(),
            joint_positions_rad=(0.0, -0.78, 0.0, -2.36, 0.0, 1.57, 0.78),
            joint_velocities_rad_s=(0.0,) * 7,
            joint_efforts_nm=(0.5,) * 7,
            finger_positions_m=(self._width / 2, self._width / 2),
            ee_position_m=(x, y, z),
            ee_orientation_xyzw=(1.0, 0.0, 0.0, 0.0),
            ee_force_n=(0.0, 0.0, -3.0),
            ee_torque_nm=(0.0, 0.0, 0.0),
            gripper_width_m=self._width,
            grasp_force_n=60.0 if self._width < 0.08 else 0.0,
            grasped=self._width < 0.08,
        )


def _protocol(duration_s: float, width: int, height: int, fps: float):
    fixed_s = 0.5 + 0.3 + 1.0 + 0.3  # pre-roll, grasp, push, release
    settle_s = max(150 / fps + 0.2, duration_s - fixed_s)
    text = f"""
name: bench
samples: [{{name: water, fluid: water}}]
motion: {{pre_roll_s: 0.5, settle_s: {settle_s}, return_to_start: false}}
camera: {{fps: {fps}, width_px: {width}, height_px: {height}, jpeg_quality: 90}}
"""
    return parse_protocol(text, "bench")


def _metadata(name: str) -> EpisodeMetadata:
    return EpisodeMetadata(episode_id=f"bench/{name}", session_id="bench", sample="water",
                           repetition=0, fluid_class="water", viscosity_cp=1.0,
                           viscosity_provenance="benchmark", camera_fps=30.0)


def _render_loop(width: int, height: int, fps: float) -> list[np.ndarray]:
    from visclab.sim.config import SimConfig
    from visclab.sim.lab import SimLab

    lab = SimLab(SimConfig(width_px=width, height_px=height, fps=fps))
    lab.command_gripper(0.0, 60.0, 0.1, grasp=True)
    lab.advance_to(lab.time_ns + 500_000_000)
    lab.command_linear_move((0.3, 0.0, 0.0), 1.0)
    images = []
    for _ in range(LOOP_FRAMES):  # frames of the push and the sloshing after it
        lab.advance_to(lab.time_ns + round(2e9 / LOOP_FRAMES))
        images.append(lab.render())
    return images


def bare_loop(images: list[np.ndarray], frames: int, folder: Path, quality: int) -> float:
    """CPU seconds per frame of JPEG encode + write_frame, nothing else."""
    from visclab.logging.schema import CameraFrame

    writer = EpisodeWriter(folder / "bare.mcap", _metadata("bare"))
    height, width = images[0].shape[:2]
    start_cpu, t0 = time.process_time(), time.time_ns()
    for index in range(frames):
        jpeg = encode_jpeg(images[index % len(images)], quality)
        writer.write_frame(CameraFrame(jpeg, t0 + round(index * 1e9 / 30), index, width, height))
    writer.close()
    return (time.process_time() - start_cpu) / frames


def recorder_run(images, protocol, folder: Path, with_sim: bool) -> dict:
    clock: Clock = WallClock()
    rig = None
    if with_sim:
        from visclab.collection.sim_backend import SimRig, SimRobot
        from visclab.sim.config import SimConfig

        c = protocol.camera
        rig = SimRig(SimConfig(width_px=c.width_px, height_px=c.height_px, fps=c.fps),
                     paced=True, render_frames=False)
        clock, robot = rig.clock, SimRobot(rig)
    else:
        robot = ScriptedRobot(clock)
    camera = PrerenderedCamera(images, clock, protocol.camera.fps)
    writer = EpisodeWriter(folder / "recorded.mcap", _metadata("recorded"), clock=clock.now_ns)
    sink = EpisodeSink(writer, jpeg_quality=protocol.camera.jpeg_quality, drop_when_full=True)
    recorder = EpisodeRecorder(protocol, robot, camera, clock, sink)
    camera.connect()
    start_cpu, start_wall = time.process_time(), time.monotonic()
    outcome = record_episode(recorder)
    cpu_s, wall_s = time.process_time() - start_cpu, time.monotonic() - start_wall
    camera.disconnect()
    summary = inspect_log(outcome.path) if outcome.path else None
    return {
        "status": outcome.status,
        "reason": outcome.reason,
        "wall_s": wall_s,
        "cpu_s": cpu_s,
        "frames": outcome.stats.frames,
        "dropped": outcome.stats.frames_dropped,
        "states": outcome.stats.states,
        "state_rate_hz": summary.state_rate_hz if summary else math.nan,
        "largest_frame_gap_s": summary.largest_frame_gap_s if summary else math.nan,
        "log_dropped_frames": summary.dropped_frames if summary else -1,
        "file_mb": (summary.file_bytes / 1e6) if summary else math.nan,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0)
    parser.add_argument("--resolution", default="1920x1440")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--with-sim", action="store_true", help="drive the simulated lab")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    protocol = _protocol(args.duration_s, width, height, args.fps)
    print(f"pre-rendering {LOOP_FRAMES} sim frames at {width}x{height} ...", flush=True)
    images = _render_loop(width, height, args.fps)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print(f"recording ~{args.duration_s:g} s at {args.fps:g} fps, 100 Hz state ...",
              flush=True)
        run = recorder_run(images, protocol, folder, args.with_sim)
        bare_s = bare_loop(images, max(run["frames"], 1), folder, protocol.camera.jpeg_quality)
    recorder_ms = run["cpu_s"] / max(run["frames"], 1) * 1e3
    ratio = recorder_ms / (bare_s * 1e3)
    figures = {
        **run,
        "resolution": f"{width}x{height}",
        "robot": "sim (pymunk physics)" if args.with_sim else "scripted",
        "recorder_cpu_ms_per_frame": recorder_ms,
        "bare_cpu_ms_per_frame": bare_s * 1e3,
        "ratio": ratio,
    }
    print(json.dumps(figures, indent=2))
    ok = run["status"] == "recorded" and run["dropped"] == 0 and ratio <= 1.25
    print(
        f"{'PASS' if ok else 'FAIL'}: {run['frames']} frames in {run['wall_s']:.1f} s, "
        f"{run['dropped']} dropped, state {run['state_rate_hz']:.1f} Hz; recorder "
        f"{recorder_ms:.2f} ms CPU/frame vs bare encode+write {bare_s * 1e3:.2f} ms "
        f"= {ratio:.2f}x (target <= 1.25x)"
    )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
