"""Recorder throughput: 60 s at 1920 × 1440, 30 fps, 100 Hz state — drops and CPU cost.

The simulated lab renders a 1920 × 1440 frame in ~90 ms on this machine, far from 30 fps,
so frames are pre-rendered by the sim (a short loop of real sloshing images) and
delivered at 30 fps by a Camera on its own thread, stamped on the wall clock — as a real
camera would. The robot is a scripted arm (minimum-jerk push in wall time) whose state
costs what a driver poll costs, so the figure is the recorder's own cost: the 100 Hz
tick, the frame queue, JPEG encoding and MCAP writing. ``--with-sim`` drives the real
simulated lab (pymunk + sloshing physics) instead, to show what the physics adds.

The reference is a bare loop over the same frames in the same process: JPEG encode +
``EpisodeWriter.write_frame``, nothing else, run twice per round right after the
recording: **paced** (each frame handled when it would arrive at the camera's fps, as
any real-time recorder must) and **back-to-back** (as fast as possible). On this VM the
very same loop costs 1.04–1.37 × more per frame when paced than back to back — every sleep
and wake-up of a thread costs ~0.1 ms of CPU here, and the encoder starts cold after
each one — so the paced loop is the reference that isolates what the recorder adds.
Target: recorder CPU per frame ≤ 1.25 × the paced bare loop, median over the rounds;
the back-to-back ratio is printed beside it.

CPU is split per thread (tick loop, writer thread, the harness camera thread), and the
writer thread's time into frames (encode + write: the bare loop's work, measured at the
same moments, so immune to the machine's drift between segments), state samples, and
the rest; the recorder's total over that in-run encode + write is printed too.

The 3D scene (issue 14): what forward kinematics of each state sample, its ``/tf``
encoding and writing cost is metered inside the same recording (thread CPU around
``EpisodeWriter._write_tf``, exactly that work), so "with" and "without" differ by that
figure alone, free of the machine's drift between two recordings. Target: ≤ 2 % of the
recorder's CPU per frame.

    .venv/bin/python benchmarks/bench_record.py            # 3 rounds, ~7 min
    .venv/bin/python benchmarks/bench_record.py --encoding # pass-through vs re-encode
    .venv/bin/python benchmarks/bench_record.py --duration-s 10 --rounds 1 --resolution 640x480
    .venv/bin/python benchmarks/bench_record.py --two-cameras     # two cameras at once, 60 s
    .venv/bin/python benchmarks/bench_record.py --two-cameras --duration-s 5 --rounds 1
    .venv/bin/python benchmarks/bench_record.py --rounds 1 --live   # with the --live view
    .venv/bin/python benchmarks/bench_record.py --rounds 1 --live --model runs/NAME  # + estimate

Two cameras at once (issue 41 items 4 and 5, ``--two-cameras``): one recording of
``--duration-s`` (60 s by default) with two cameras, each on its own capture thread at the
protocol's resolution and rate, both sending JPEG as MJPG cameras do (stored as sent:
pass-through; ``--raw`` sends pixels instead, each frame then encoded by the writer
thread). Dropped frames are counted per camera, three ways: by the sink (its queue
full), in the log (frame numbers and times missing) and in the episode's stats. Target:
0 dropped frames.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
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
from visclab.collection.sink import EpisodeSink, encode_jpeg
from visclab.episode_log import EpisodeWriter, inspect_log
from visclab.formats.log_schema import EpisodeMetadata, RobotStateSample
from visclab.robot_model.safety import min_jerk_fraction

LOOP_FRAMES = 30


class PrerenderedCamera(Camera):
    """Delivers a loop of images at ``fps`` from a thread, stamped when delivered."""

    name = "prerendered"

    def __init__(
        self,
        images: list[np.ndarray],
        clock: Clock,
        fps: float,
        jpegs: list[bytes] | None = None,
    ) -> None:
        """``jpegs``: send these (the images as an MJPG camera sends them) instead."""
        self._images = images
        self._jpegs = jpegs
        self._clock = clock
        self._fps = fps
        self._lock = threading.Lock()
        self._buffer: list[CapturedFrame] = []
        self._latest: CapturedFrame | None = None
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self.thread_cpu_s = math.nan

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
            if self._jpegs is not None:
                jpeg = self._jpegs[index % len(self._jpegs)]
                frame = CapturedFrame(None, self._clock.now_ns(), index, jpeg=jpeg)
            else:
                frame = CapturedFrame(
                    self._images[index % len(self._images)], self._clock.now_ns(), index
                )
            with self._lock:
                self._buffer.append(frame)
                self._latest = frame
            index += 1
        self.thread_cpu_s = time.thread_time()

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
    """A hand that moves in wall time with minimum-jerk timing and holds what it grasps.

    Plain floats, no numpy: a driver hands over a state it already has, and on this VM a
    few numpy calls after each 10 ms sleep cost ~0.15 ms — harness cost that would be
    billed to the recorder."""

    name = "scripted"

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._position = (0.31, 0.0, 0.2)
        self._move: tuple[float, float, tuple[float, ...], tuple[float, ...]] | None = None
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
        end = tuple(p + float(d) for p, d in zip(start, displacement_m, strict=True))
        self._move = (time.monotonic(), duration_s, start, end)

    def _now_position(self) -> tuple[float, ...]:
        if self._move is None:
            return self._position
        t0, duration_s, start, end = self._move
        fraction = min_jerk_fraction((time.monotonic() - t0) / duration_s)
        self._position = tuple(a + fraction * (b - a) for a, b in zip(start, end, strict=True))
        if fraction >= 1.0:
            self._move = None
        return self._position

    def is_motion_done(self) -> bool:
        now_s = time.monotonic()
        arm_done = self._move is None or now_s >= self._move[0] + self._move[1]
        return arm_done and now_s >= self._gripper_until_s

    def stop(self) -> None:
        self._move = None

    def read_state(self) -> RobotStateSample:
        x, y, z = self._now_position()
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


def _metadata(name: str, cameras: str | None = None, fps: float = 30.0) -> EpisodeMetadata:
    extra = {"camera.second.fps": f"{fps:g}"} if cameras else {}
    return EpisodeMetadata(
        episode_id=f"bench/{name}",
        session_id="bench",
        sample="water",
        repetition=0,
        fluid_class="water",
        viscosity_cp=1.0,
        viscosity_provenance="benchmark",
        camera_fps=fps,
        cameras=cameras,
        extra=extra,
    )


def _two_camera_protocol(duration_s: float, width: int, height: int, fps: float):
    fixed_s = 0.5 + 0.3 + 1.0 + 0.3  # pre-roll, grasp, push, release
    settle_s = max(150 / fps + 0.2, duration_s - fixed_s)
    camera = f"fps: {fps}, width_px: {width}, height_px: {height}, jpeg_quality: 90"
    text = f"""
name: bench-two-cameras
samples: [{{name: water, fluid: water}}]
motion: {{pre_roll_s: 0.5, settle_s: {settle_s}, return_to_start: false}}
cameras:
  - {{name: first, {camera}}}
  - {{name: second, backend: "opencv:0", {camera}}}
"""
    return parse_protocol(text, "bench-two-cameras")


def two_camera_run(
    images: list[np.ndarray], duration_s: float, fps: float, path: Path, raw: bool
) -> dict:
    """One recording with two cameras at once (see the module docstring): frames and
    drops per camera, CPU per frame of both."""
    height, width = images[0].shape[:2]
    protocol = _two_camera_protocol(duration_s, width, height, fps)
    jpegs = None if raw else [encode_jpeg(image, 90) for image in images]
    clock: Clock = WallClock()
    robot = ScriptedRobot(clock)
    first = PrerenderedCamera(images, clock, fps, jpegs)
    second = PrerenderedCamera(images[::-1], clock, fps, jpegs[::-1] if jpegs else None)
    writer = EpisodeWriter(path, _metadata(path.stem, "first,second", fps), clock=clock.now_ns)
    sink = EpisodeSink(writer, jpeg_quality=90, drop_when_full=True)
    recorder = EpisodeRecorder(
        protocol, robot, first, clock, sink, further_cameras={"second": second}
    )
    first.connect()
    second.connect()
    start_cpu, start_wall = time.process_time(), time.monotonic()
    outcome = record_episode(recorder)
    cpu_s, wall_s = time.process_time() - start_cpu, time.monotonic() - start_wall
    first.disconnect()
    second.disconnect()
    summary = inspect_log(outcome.path) if outcome.path else None
    cameras = summary.cameras if summary else {}
    by_sink = sink.frames_dropped_by_camera
    per_camera = {
        name: {
            "frames": cameras[name].frames if name in cameras else 0,
            "dropped_in_log": cameras[name].dropped_frames if name in cameras else -1,
            "dropped_by_sink": by_sink.get(None if name == "first" else name, 0),
            "largest_gap_s": cameras[name].largest_gap_s if name in cameras else math.nan,
        }
        for name in ("first", "second")
    }
    frames = sum(c["frames"] for c in per_camera.values())
    dropped = sum(max(c["dropped_in_log"], 0) + c["dropped_by_sink"] for c in per_camera.values())
    return {
        "status": outcome.status,
        "reason": outcome.reason,
        "resolution": f"{width}x{height}",
        "fps": fps,
        "stored": "encoded from pixels" if raw else "as sent (pass-through)",
        "duration_s": wall_s,
        "cameras": per_camera,
        "frames": frames,
        "dropped": dropped + outcome.stats.frames_dropped,
        "cpu_ms_per_frame": cpu_s * 1e3 / max(frames, 1),
        "file_mb": (summary.file_bytes / 1e6) if summary else math.nan,
    }


def two_cameras(images: list[np.ndarray], args: argparse.Namespace) -> None:
    """``--two-cameras``: ``args.rounds`` recordings, the verdict: 0 dropped frames."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for index in range(args.rounds):
            print(
                f"round {index + 1}/{args.rounds}: two cameras at once for "
                f"~{args.duration_s:g} s at {args.fps:g} fps ...",
                flush=True,
            )
            run = two_camera_run(
                images, args.duration_s, args.fps, Path(tmp) / f"two-{index}.mcap", args.raw
            )
            runs.append(run)
            cameras = "; ".join(
                f"{name}: {c['frames']} frames, {c['dropped_in_log']} missing in the log, "
                f"{c['dropped_by_sink']} dropped by the sink, largest gap "
                f"{c['largest_gap_s']:.3f} s"
                for name, c in run["cameras"].items()
            )
            print(
                f"  {run['status']} ({run['stored']}): {cameras}; "
                f"{run['cpu_ms_per_frame']:.2f} ms CPU per frame",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps({"two_cameras": runs}, indent=2))
    dropped = sum(r["dropped"] for r in runs)
    ok = all(r["status"] == "recorded" for r in runs) and dropped == 0
    print(
        f"{'PASS' if ok else 'FAIL'}: two cameras at once, {len(runs)} recording(s) of "
        f"~{args.duration_s:g} s, {sum(r['frames'] for r in runs)} frames, {dropped} dropped "
        "(target 0)"
    )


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


def bare_loop(
    images: list[np.ndarray], frames: int, path: Path, quality: int, fps: float | None
) -> float:
    """CPU seconds per frame of JPEG encode + write_frame, nothing else.

    ``fps`` paces the loop like frames arriving from a camera; None runs it back to back.
    """
    from visclab.formats.log_schema import CameraFrame

    writer = EpisodeWriter(path, _metadata(path.stem))
    height, width = images[0].shape[:2]
    start_cpu, t0, start_s = time.process_time(), time.time_ns(), time.monotonic()
    for index in range(frames):
        if fps is not None:
            delay_s = start_s + index / fps - time.monotonic()
            if delay_s > 0:
                time.sleep(delay_s)
        jpeg = encode_jpeg(images[index % len(images)], quality)
        writer.write_frame(CameraFrame(jpeg, t0 + round(index * 1e9 / 30), index, width, height))
    writer.close()
    return (time.process_time() - start_cpu) / frames


class MeteredWriter(EpisodeWriter):
    """The product's writer, metering (thread CPU) what the 3D scene adds to each state
    sample: forward kinematics, the ``/tf`` encoding and writing that message."""

    tf_cpu_s = 0.0
    tf_messages = 0

    def _write_tf(self, sample: RobotStateSample, log_ns: int, seq: int) -> None:
        start_s = time.thread_time()
        try:
            super()._write_tf(sample, log_ns, seq)
        finally:
            self.tf_cpu_s += time.thread_time() - start_s
            self.tf_messages += 1


class MeteredSink(EpisodeSink):
    """The product's sink, metering its writer thread: CPU spent on frames (JPEG encode +
    write, the bare loop's work, at the same moments), on state samples, and in all."""

    writer_thread_cpu_s = math.nan
    frame_cpu_s = 0.0
    state_cpu_s = 0.0

    def _run(self) -> None:
        try:
            super()._run()
        finally:
            self.writer_thread_cpu_s = time.thread_time()

    def _write(self, item) -> None:
        start_s = time.thread_time()
        try:
            super()._write(item)
        finally:
            spent_s = time.thread_time() - start_s
            if isinstance(item, CapturedFrame):
                self.frame_cpu_s += spent_s
            elif isinstance(item, RobotStateSample):
                self.state_cpu_s += spent_s


def recorder_run(
    images, protocol, path: Path, with_sim: bool, live: bool = False, model: Path | None = None
) -> dict:
    clock: Clock = WallClock()
    rig = None
    if with_sim:
        from visclab.collection.sim_backend import SimRig, SimRobot
        from visclab.sim.config import SimConfig

        c = protocol.camera
        rig = SimRig(
            SimConfig(width_px=c.width_px, height_px=c.height_px, fps=c.fps),
            paced=True,
            render_frames=False,
        )
        clock, robot = rig.clock, SimRobot(rig)
    else:
        robot = ScriptedRobot(clock)
    camera = PrerenderedCamera(images, clock, protocol.camera.fps)
    writer = MeteredWriter(path, _metadata(path.stem), clock=clock.now_ns)
    live_view = None
    if live:
        from visclab.collection.live import LiveView
        from visclab.models.live_estimate import source as live_source

        live_view = LiveView(
            path.parent / f"{path.stem}-live",
            estimate=live_source(model) if model is not None else None,
            info=lambda _: None,
        )
        live_view.start()
        live_view.episode(_metadata(path.stem), "bench", protocol.motion.settle_s + 2.0)
    sink = MeteredSink(
        writer,
        jpeg_quality=protocol.camera.jpeg_quality,
        drop_when_full=True,
        tap=live_view.log_tap(path, _metadata(path.stem)) if live_view is not None else None,
    )
    recorder = EpisodeRecorder(protocol, robot, camera, clock, sink, live=live_view)
    camera.connect()
    start_cpu, start_wall, start_main = time.process_time(), time.monotonic(), time.thread_time()
    outcome = record_episode(recorder)
    estimate = None
    if live_view is not None:
        estimate = live_view.final_estimate(f"bench/{path.stem}", timeout_s=120.0)
        live_view.close()
    latency = live_view.estimator.final_latency_s if live_view and live_view.estimator else {}
    cpu_s, wall_s = time.process_time() - start_cpu, time.monotonic() - start_wall
    main_s = time.thread_time() - start_main
    camera.disconnect()
    summary = inspect_log(outcome.path) if outcome.path else None
    frames = max(outcome.stats.frames, 1)
    per_frame_ms = {
        "tick_loop": main_s / frames * 1e3,
        "writer_thread": sink.writer_thread_cpu_s / frames * 1e3,
        "camera_thread": camera.thread_cpu_s / frames * 1e3,
    }
    if live_view is not None:  # the live view's own threads, outside the recording threads
        per_frame_ms["live_view_thread"] = live_view.thread_cpu_s / frames * 1e3
        if live_view.estimator is not None:
            per_frame_ms["estimate_thread"] = live_view.estimator.thread_cpu_s / frames * 1e3
    per_frame_ms["other"] = cpu_s / frames * 1e3 - sum(per_frame_ms.values())
    writer_ms = {
        "frames_encode_write": sink.frame_cpu_s / frames * 1e3,
        "state_writes": sink.state_cpu_s / frames * 1e3,
    }
    writer_ms["queue_and_wakeups"] = per_frame_ms["writer_thread"] - sum(writer_ms.values())
    tf_ms = writer.tf_cpu_s / frames * 1e3  # inside state_writes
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
        "cpu_ms_per_frame_by_thread": per_frame_ms,
        "writer_thread_ms_per_frame": writer_ms,
        "tf_ms_per_frame": tf_ms,
        "tf_us_per_state_sample": writer.tf_cpu_s / max(writer.tf_messages, 1) * 1e6,
        "tf_share_of_recorder_cpu": tf_ms / (cpu_s / frames * 1e3),
        "live_logged": live_view.logged if live_view else None,
        "live_dropped": live_view.dropped if live_view else None,
        "live_estimate": estimate.model_dump() if estimate is not None else None,
        "settle_end_to_final_answer_s": latency.get(f"bench/{path.stem}"),
    }


def measure_round(
    images,
    protocol,
    folder: Path,
    index: int,
    with_sim: bool,
    live: bool,
    model: Path | None = None,
) -> dict:
    """One recording, then the paced and the back-to-back bare loops over as many frames."""
    run = recorder_run(images, protocol, folder / f"recorded-{index}.mcap", with_sim, live, model)
    frames = max(run["frames"], 1)
    quality = protocol.camera.jpeg_quality
    paced_s = bare_loop(
        images, frames, folder / f"paced-{index}.mcap", quality, protocol.camera.fps
    )
    tight_s = bare_loop(images, frames, folder / f"tight-{index}.mcap", quality, None)
    recorder_ms = run["cpu_s"] / frames * 1e3
    threads = run["cpu_ms_per_frame_by_thread"]
    # the recording threads alone (and the harness camera), without the live view's own
    # threads and what the process spends elsewhere (the Rerun SDK's threads with --live)
    recording_ms = threads["tick_loop"] + threads["writer_thread"] + threads["camera_thread"]
    return {
        **run,
        "recording_threads_ms_per_frame": recording_ms,
        "ratio_recording_threads_vs_paced": recording_ms / (paced_s * 1e3),
        "recorder_cpu_ms_per_frame": recorder_ms,
        "bare_paced_cpu_ms_per_frame": paced_s * 1e3,
        "bare_back_to_back_cpu_ms_per_frame": tight_s * 1e3,
        "ratio_vs_paced": recorder_ms / (paced_s * 1e3),
        "ratio_vs_in_run_encode_write": recorder_ms
        / run["writer_thread_ms_per_frame"]["frames_encode_write"],
        "ratio_vs_back_to_back": recorder_ms / (tight_s * 1e3),
    }


def encoding_run(video: Path, out: Path, encoding: str, fps: float, size: tuple[int, int]) -> dict:
    """One replay of an MJPG file through the recorder's frame path (the OpenCV camera's
    capture thread, the sink's writer thread, the MCAP writer) in one encoding: process
    CPU per frame written, sleeps excluded."""
    from visclab.collection.opencv_camera import OpenCVCamera

    camera = OpenCVCamera(
        str(video), WallClock(), fps=fps, width_px=size[0], height_px=size[1], encoding=encoding
    )
    sink = EpisodeSink(EpisodeWriter(out, _metadata(out.stem)), drop_when_full=True)
    start_cpu = time.process_time()
    with camera:
        while not camera.ended:
            for frame in camera.drain():
                sink.frame(frame)
            time.sleep(1 / fps)
        for frame in camera.drain():
            sink.frame(frame)
        sink.close()
    cpu_s = time.process_time() - start_cpu
    return {
        "encoding": encoding,
        "stored_as_sent": camera.passthrough,
        "frames": sink.frames_written,
        "dropped": sink.frames_dropped,
        "cpu_ms_per_frame": cpu_s * 1e3 / max(sink.frames_written, 1),
        "mean_jpeg_kib": sink.bytes_written / 1024 / max(sink.frames_written, 1),
    }


def encoding_comparison(images: list[np.ndarray], fps: float, rounds: int, tmp: Path) -> dict:
    """Pass-through against re-encode, side by side: an MJPG .avi of the sim's frames
    replayed at ``fps`` in both encodings, alternating, ``rounds`` times each."""
    import cv2

    height, width = images[0].shape[:2]
    video = tmp / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), fps, (width, height))
    for index in range(3 * len(images)):
        writer.write(images[index % len(images)])
    writer.release()
    runs = [
        encoding_run(video, tmp / f"{encoding}-{index}.mcap", encoding, fps, (width, height))
        for index in range(rounds)
        for encoding in ("passthrough", "reencode")
    ]
    median = {
        encoding: statistics.median(
            r["cpu_ms_per_frame"] for r in runs if r["encoding"] == encoding
        )
        for encoding in ("passthrough", "reencode")
    }
    return {"resolution": f"{width}x{height}", "fps": fps, "runs": runs, "median_ms": median}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0, help="per recording")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--resolution", default="1920x1440")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--with-sim", action="store_true", help="drive the simulated lab")
    parser.add_argument(
        "--live",
        action="store_true",
        help="also stream the --live view (to an .rrd file: no viewer here)",
    )
    parser.add_argument(
        "--model", type=Path, help="with --live: run the live estimate of this run folder"
    )
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument(
        "--encoding",
        action="store_true",
        help="only compare MJPEG pass-through with re-encode (an MJPG file as the camera)",
    )
    parser.add_argument(
        "--two-cameras",
        action="store_true",
        help="only record with two cameras at once (--duration-s each, default 60 s) and "
        "count the dropped frames",
    )
    parser.add_argument(
        "--raw",
        action="store_true",
        help="with --two-cameras: the cameras send pixels (encoded by the recorder) "
        "instead of JPEG",
    )
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    protocol = _protocol(args.duration_s, width, height, args.fps)
    print(f"pre-rendering {LOOP_FRAMES} sim frames at {width}x{height} ...", flush=True)
    images = _render_loop(width, height, args.fps)
    if args.two_cameras:
        two_cameras(images, args)
        return
    if args.encoding:
        with tempfile.TemporaryDirectory() as tmp:
            figures = encoding_comparison(images, args.fps, args.rounds, Path(tmp))
        for run in figures["runs"]:
            print(
                f"  {run['encoding']}: {run['frames']} frames, {run['dropped']} dropped, "
                f"{run['cpu_ms_per_frame']:.2f} ms CPU/frame, {run['mean_jpeg_kib']:.0f} KiB/frame",
                flush=True,
            )
        median = figures["median_ms"]
        print(
            f"{width}x{height} @ {args.fps:g} fps, recorder CPU per frame (median of "
            f"{args.rounds}): pass-through {median['passthrough']:.2f} ms, re-encode "
            f"{median['reencode']:.2f} ms",
            flush=True,
        )
        if args.json:
            args.json.write_text(json.dumps(figures, indent=2))
        return
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        for index in range(args.rounds):
            print(
                f"round {index + 1}/{args.rounds}: recording ~{args.duration_s:g} s at "
                f"{args.fps:g} fps with 100 Hz state, then the bare loops ...",
                flush=True,
            )
            figures = measure_round(
                images, protocol, Path(tmp), index, args.with_sim, args.live, args.model
            )
            rounds.append(figures)
            threads = ", ".join(
                f"{name} {ms:.2f}" for name, ms in figures["cpu_ms_per_frame_by_thread"].items()
            )
            writer = ", ".join(
                f"{name} {ms:.2f}" for name, ms in figures["writer_thread_ms_per_frame"].items()
            )
            print(
                f"  {figures['frames']} frames, {figures['dropped']} dropped, state "
                f"{figures['state_rate_hz']:.1f} Hz; recorder "
                f"{figures['recorder_cpu_ms_per_frame']:.2f} ms CPU/frame ({threads}; writer: "
                f"{writer}); bare "
                f"paced {figures['bare_paced_cpu_ms_per_frame']:.2f}, back-to-back "
                f"{figures['bare_back_to_back_cpu_ms_per_frame']:.2f} ms; ratio "
                f"{figures['ratio_vs_paced']:.2f}x paced, "
                f"{figures['ratio_vs_in_run_encode_write']:.2f}x in-run encode+write, "
                f"{figures['ratio_vs_back_to_back']:.2f}x back-to-back; recording threads "
                f"{figures['recording_threads_ms_per_frame']:.2f} ms/frame = "
                f"{figures['ratio_recording_threads_vs_paced']:.2f}x paced"
                + f"; 3D scene (FK + /tf encode + write): {figures['tf_ms_per_frame']:.3f} ms/frame"
                f" ({figures['tf_us_per_state_sample']:.1f} µs per state sample) = "
                f"{100 * figures['tf_share_of_recorder_cpu']:.2f} % of the recorder's CPU/frame"
                + (
                    f"; live view: {figures['live_logged']} items logged, "
                    f"{figures['live_dropped']} skipped"
                    if args.live
                    else ""
                )
                + (
                    f"; live estimate: {figures['live_estimate']}; settle_end to final "
                    f"answer {figures['settle_end_to_final_answer_s']} s"
                    if args.model
                    else ""
                ),
                flush=True,
            )
    ratio_paced = statistics.median(r["ratio_vs_paced"] for r in rounds)
    ratio_threads = statistics.median(r["ratio_recording_threads_vs_paced"] for r in rounds)
    ratio_tight = statistics.median(r["ratio_vs_back_to_back"] for r in rounds)
    tf_share = statistics.median(r["tf_share_of_recorder_cpu"] for r in rounds)
    summary = {
        "resolution": f"{width}x{height}",
        "robot": "sim (pymunk physics)" if args.with_sim else "scripted",
        "live_view": args.live,
        "live_model": str(args.model) if args.model else None,
        "rounds": rounds,
        "median_ratio_vs_paced": ratio_paced,
        "median_ratio_vs_back_to_back": ratio_tight,
        "median_ratio_recording_threads_vs_paced": ratio_threads,
        "median_tf_share_of_recorder_cpu": tf_share,
    }
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2))
    recorded = all(r["status"] == "recorded" for r in rounds)
    dropped = sum(r["dropped"] for r in rounds)
    # With --live the view's own threads cost CPU by design; the target is that the
    # recording threads cost what they cost without it.
    judged = ratio_threads if args.live else ratio_paced
    ok = recorded and dropped == 0 and judged <= 1.25 and tf_share <= 0.02
    print(
        f"{'PASS' if ok else 'FAIL'}: {len(rounds)} recording(s), "
        f"{sum(r['frames'] for r in rounds)} frames, {dropped} dropped; recorder CPU/frame "
        f"median {ratio_paced:.2f}x the paced bare encode+write loop"
        f"{'' if args.live else ' (target <= 1.25x)'}, "
        f"{ratio_tight:.2f}x the back-to-back one; recording threads alone "
        f"{ratio_threads:.2f}x{' (target <= 1.25x)' if args.live else ''}; the 3D scene "
        f"(FK + /tf) {100 * tf_share:.2f} % of the recorder's CPU/frame (target <= 2 %)"
    )


if __name__ == "__main__":
    main()
