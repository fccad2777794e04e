"""The OpenCV camera (replaying a real video file) and the frame sink's drop policy."""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rich.console import Console

from visclab.collection import CollectionError, record_session
from visclab.collection.camera import CapturedFrame
from visclab.collection.clock import WallClock
from visclab.collection.opencv_camera import OpenCVCamera
from visclab.collection.session import SessionOptions
from visclab.collection.sink import EpisodeSink
from visclab.episode_log import EpisodeReader, EpisodeWriter
from visclab.formats.log_schema import (
    TOPIC_CAMERA,
    TOPIC_EVENTS,
    TOPIC_JOINT_STATES,
    EpisodeEvent,
    EpisodeMetadata,
    RobotStateSample,
)


def test_opencv_camera_replays_a_file_at_its_rate_with_measured_times(
    tmp_path: Path, make_video
) -> None:
    video = make_video(tmp_path / "v.avi", frames=20)
    camera = OpenCVCamera(str(video), WallClock(), fps=30, width_px=160, height_px=120)
    started = time.monotonic()
    with camera:
        frames = []
        while not camera.ended and time.monotonic() - started < 5:
            frames += camera.drain()
            time.sleep(0.02)
        frames += camera.drain()
    elapsed_s = time.monotonic() - started
    assert [f.frame_index for f in frames] == list(range(20))
    assert frames[0].jpeg is not None and frames[0].pixels().shape == (120, 160, 3)
    arrivals_s = np.array([f.timing.arrival_time_ns for f in frames]) * 1e-9
    assert np.all(np.diff(arrivals_s) > 0)
    assert np.median(np.diff(arrivals_s)) == pytest.approx(1 / 30, abs=0.01)
    assert elapsed_s >= 19 / 30


def test_opencv_camera_checks_resolution_fps_and_source(tmp_path: Path, make_video) -> None:
    video = make_video(tmp_path / "v.avi", frames=5)
    with pytest.raises(
        CollectionError,
        match=r"delivers MJPG 160x120 @ 30 fps but the protocol asks for MJPG 320x240 @ 30 fps"
        r".*--resolution 160x120",
    ):
        OpenCVCamera(str(video), WallClock(), fps=30, width_px=320, height_px=240).connect()
    with pytest.raises(
        CollectionError, match=r"delivers MJPG 160x120 @ 30 fps.*asks for MJPG 160x120 @ 60 fps"
    ):
        OpenCVCamera(str(video), WallClock(), fps=60, width_px=160, height_px=120).connect()
    with pytest.raises(CollectionError, match="neither a device index"):
        OpenCVCamera(
            str(tmp_path / "nope.avi"), WallClock(), fps=30, width_px=160, height_px=120
        ).connect()


def test_camera_silent_for_half_a_second_fails_the_episode(
    tmp_path: Path, make_video, make_protocol
) -> None:
    video = make_video(tmp_path / "short.avi", frames=45)  # 1.5 s, the episode needs ~8
    result = record_session(
        make_protocol(repetitions=1, samples=[{"name": "water", "fluid": "water"}]),
        SessionOptions(
            camera=f"opencv:{video}",
            out=tmp_path,
            yes=True,
            resolution=(160, 120),
            console=Console(file=io.StringIO()),
            session_id="cam",
        ),
    )
    assert result.statuses == {"water_000": "failed"}
    entry = json.loads((tmp_path / "cam" / "session.json").read_text())["episodes"][0]
    assert "delivered no frame for 0.5" in entry["reason"]
    reader = EpisodeReader(tmp_path / "cam" / "episodes" / "water_000.mcap")
    assert reader.frame_count == 45  # everything before the fault is kept
    assert reader.events()[-1].name == "fault"


def _writer(path: Path) -> EpisodeWriter:
    meta = EpisodeMetadata(
        episode_id="s/e",
        session_id="s",
        sample="water",
        repetition=0,
        fluid_class="water",
        viscosity_cp=1.0,
        viscosity_provenance="test",
    )
    return EpisodeWriter(path, meta)


def test_full_frame_queue_drops_counts_and_logs_an_event(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (1440, 1920, 3), dtype=np.uint8)  # slow to encode
    sink = EpisodeSink(_writer(tmp_path / "e.mcap"), max_pending_frames=2, drop_when_full=True)
    accepted = [sink.frame(CapturedFrame(image, 1_000_000_000 + i, i)) for i in range(12)]
    path = sink.close()
    assert sink.frames_dropped == accepted.count(False) > 0
    reader = EpisodeReader(path)
    assert reader.frame_count == accepted.count(True) == sink.frames_written
    drops = [e for e in reader.events() if e.name == "frame_dropped"]
    assert len(drops) == sink.frames_dropped
    kept = {i for i, ok in enumerate(accepted) if ok}
    assert set(reader.frame_indices().tolist()) == kept


def test_virtual_time_sink_waits_instead_of_dropping(tmp_path: Path) -> None:
    image = np.zeros((1440, 1920, 3), np.uint8)
    sink = EpisodeSink(_writer(tmp_path / "e.mcap"), max_pending_frames=2, drop_when_full=False)
    assert all(sink.frame(CapturedFrame(image, 1_000_000_000 + i, i)) for i in range(8))
    assert EpisodeReader(sink.close()).frame_count == 8


class _BrokenCamera:
    """A custom camera (factory-built) that hits a bug after 40 frames."""

    name = "broken"
    dropped_frames = 0
    fps = 30.0

    def __init__(self, clock, protocol, resolution) -> None:
        self.clock, self.resolution, self.index = clock, resolution, 0

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    def intrinsics(self) -> None:
        return None

    def latest(self) -> None:
        return None

    def drain(self) -> list[CapturedFrame]:
        if self.index >= 40:
            raise RuntimeError("driver bug")
        width, height = self.resolution
        frame = CapturedFrame(
            np.zeros((height, width, 3), np.uint8), self.clock.now_ns(), self.index
        )
        self.index += 1
        return [frame]


def test_an_unexpected_error_keeps_its_traceback_but_the_log_is_closed(
    tmp_path: Path, make_protocol
) -> None:
    with pytest.raises(RuntimeError, match="driver bug"):
        record_session(
            make_protocol(repetitions=1),
            SessionOptions(
                camera=_BrokenCamera,
                out=tmp_path,
                fast=False,
                yes=True,
                resolution=(160, 120),
                console=Console(file=io.StringIO()),
                session_id="bug",
            ),
        )
    entry = json.loads((tmp_path / "bug" / "session.json").read_text())["episodes"][0]
    assert entry["status"] == "failed" and "internal error RuntimeError" in entry["reason"]
    reader = EpisodeReader(tmp_path / "bug" / "episodes" / "water_000.mcap")
    assert reader.frame_count == 40 and reader.events()[-1].name == "fault"


def _state(time_ns: int) -> RobotStateSample:
    return RobotStateSample(
        time_ns=time_ns,
        joint_positions_rad=(0.0,) * 7,
        joint_velocities_rad_s=(0.0,) * 7,
        joint_efforts_nm=(0.0,) * 7,
        finger_positions_m=(0.02, 0.02),
        ee_position_m=(0.4, 0.0, 0.2),
        ee_orientation_xyzw=(1.0, 0.0, 0.0, 0.0),
        ee_force_n=(0.0, 0.0, 0.0),
        ee_torque_nm=(0.0, 0.0, 0.0),
        gripper_width_m=0.04,
        grasp_force_n=60.0,
        grasped=True,
    )


def test_batched_records_reach_the_file_in_submission_order(tmp_path: Path) -> None:
    """States wait for the next frame or event (or a full batch): none is lost or reordered,
    including the ones still waiting at close."""
    sink = EpisodeSink(_writer(tmp_path / "e.mcap"), state_batch=4)
    image = np.zeros((48, 64, 3), np.uint8)
    expected: list[tuple[str, int]] = []
    t_ns = 1_000_000_000
    for step in range(23):
        t_ns += 10_000_000
        sink.state(_state(t_ns))
        expected.append((TOPIC_JOINT_STATES, t_ns))
        if step % 3 == 2:
            sink.frame(CapturedFrame(image, t_ns + 1, step))
            expected.append((TOPIC_CAMERA, t_ns + 1))
        if step == 10:
            sink.event(EpisodeEvent(t_ns + 2, "push_start"))
            expected.append((TOPIC_EVENTS, t_ns + 2))
    path = sink.close()
    assert sink.states_written == 23
    with path.open("rb") as stream:
        in_file = [
            (channel.topic, message.log_time)
            for _, channel, message in make_reader(stream).iter_messages(
                topics=[TOPIC_JOINT_STATES, TOPIC_CAMERA, TOPIC_EVENTS], log_time_order=False
            )
        ]
    assert in_file == expected
