"""MJPEG pass-through and measured frame timing, through the real OpenCV capture of a real
MJPG file and the real episode writer; the file's packets are read independently (PyAV)."""

from __future__ import annotations

import io
import time
from pathlib import Path

import av
import numpy as np
import pytest
from mcap.reader import make_reader
from rich.console import Console

from visclab.collection import record_session
from visclab.collection.clock import WallClock
from visclab.collection.device_clock import MIN_DRIFT_SPAN_S, DeviceClockMapping
from visclab.collection.opencv_camera import OpenCVCamera
from visclab.collection.session import SessionOptions
from visclab.collection.sink import EpisodeSink
from visclab.episode_log import EpisodeReader, EpisodeWriter
from visclab.episode_log.codec import decode_image
from visclab.formats.log_schema import TOPIC_CAMERA, EpisodeMetadata
from visclab.qa import check_episode

PERIOD_NS = 1e9 / 30


def _packets(video: Path) -> list[bytes]:
    """The file's MJPEG packets as its demuxer (FFmpeg through PyAV) reads them."""
    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "mjpeg"
        return [bytes(packet) for packet in container.demux(stream) if packet.size]


def _record(camera: OpenCVCamera, path: Path) -> Path:
    meta = EpisodeMetadata("s/e", "s", "water", 0, "water", 1.0, "test")
    sink = EpisodeSink(EpisodeWriter(path, meta), drop_when_full=False)
    started = time.monotonic()
    with camera:
        while not camera.ended and time.monotonic() - started < 10:
            for frame in camera.drain():
                sink.frame(frame)
            time.sleep(0.02)
        for frame in camera.drain():
            sink.frame(frame)
    return sink.close()


def test_passthrough_logs_the_files_own_jpeg_packets_byte_for_byte(
    tmp_path: Path, make_video
) -> None:
    video = make_video(tmp_path / "v.avi", frames=30, size=(320, 240))
    packets = _packets(video)
    camera = OpenCVCamera(str(video), WallClock(), fps=30, width_px=320, height_px=240)
    log = _record(camera, tmp_path / "e.mcap")
    assert camera.passthrough and camera.delivered == "MJPG 320x240 @ 30 fps"

    reader = EpisodeReader(log)
    logged = list(reader.jpeg_frames())
    assert [f.frame_index for f in logged] == list(range(30)) and len(packets) == 30
    assert [f.jpeg for f in logged] == packets
    assert {(f.width, f.height) for f in logged} == {(320, 240)}
    with open(log, "rb") as f:  # the bare mcap library agrees
        raw = [
            decode_image(m.data)[0]
            for _, c, m in make_reader(f).iter_messages()
            if c.topic == TOPIC_CAMERA
        ]
    assert raw == packets
    # and the frames still decode for whoever needs pixels
    assert next(reader.frames()).image.shape == (240, 320, 3)


def test_reencode_stores_visclabs_own_jpeg(tmp_path: Path, make_video) -> None:
    video = make_video(tmp_path / "v.avi", frames=5, size=(320, 240))
    packets = _packets(video)
    camera = OpenCVCamera(
        str(video), WallClock(), fps=30, width_px=320, height_px=240, encoding="reencode"
    )
    reader = EpisodeReader(_record(camera, tmp_path / "e.mcap"))
    logged = [f.jpeg for f in reader.jpeg_frames()]
    assert not camera.passthrough and len(logged) == 5
    assert all(
        jpeg[:2] == b"\xff\xd8" and jpeg != packet
        for jpeg, packet in zip(logged, packets, strict=True)
    )


def test_capture_times_are_the_files_stamps_mapped_and_arrivals_kept(
    tmp_path: Path, make_video
) -> None:
    video = make_video(tmp_path / "v.avi", frames=30)
    reader = EpisodeReader(
        _record(
            OpenCVCamera(str(video), WallClock(), fps=30, width_px=160, height_px=120),
            tmp_path / "e.mcap",
        )
    )
    times = reader.frame_times_ns()
    timing = reader.camera_timing()
    assert sorted(timing) == list(range(30))
    assert {t.clock for t in timing.values()} == {"stream_pts"}
    device = np.array([timing[i].device_time_ns for i in range(30)])
    arrival = np.array([timing[i].arrival_time_ns for i in range(30)])
    # the device clock is the file's presentation time: frame i at i / 30 s
    np.testing.assert_allclose(device, np.arange(30) * PERIOD_NS, atol=1)
    # the capture times are the device's, offset by the smallest arrival latency seen so
    # far (no drift is fitted under 5 s of frames): the device's spacing, shortened only
    # when a frame arrives sooner after its stamp than any before it
    np.testing.assert_allclose(times - device, np.minimum.accumulate(arrival - device), atol=2)
    assert np.all(np.diff(times) <= PERIOD_NS + 2)
    # never later than the arrival, and the residual is exactly that gap
    assert np.all(arrival >= times)
    assert [timing[i].residual_ns for i in range(30)] == list(arrival - times)
    # the arrivals are the paced replay: jittered around the same period
    assert np.median(np.diff(arrival)) == pytest.approx(PERIOD_NS, rel=0.3)


def test_mapping_estimates_the_drift_and_the_smallest_latency() -> None:
    rng = np.random.default_rng(1)
    mapping = DeviceClockMapping("test_clock")
    drift_ppm, offset_ns = 80.0, 5_000_000_000
    errors = []
    for i in range(900):  # 30 s at 30 fps
        device_ns = int(1e12 + i * PERIOD_NS)
        true_ns = offset_ns + device_ns + round((device_ns - 1e12) * drift_ppm * 1e-6)
        latency_ns = int(rng.exponential(2e6)) + 300_000
        capture_ns, timing = mapping.map(device_ns, true_ns + latency_ns)
        assert timing.residual_ns >= 0 and timing.clock == "test_clock"
        if i * PERIOD_NS * 1e-9 > 2 * MIN_DRIFT_SPAN_S:
            errors.append(capture_ns - true_ns)
    assert mapping.drift_ppm == pytest.approx(drift_ppm, abs=15)
    # within a millisecond of the true capture time once the drift is known: the
    # smallest latency (0.3 ms) and the drift's residual error
    assert 0 <= np.median(errors) < 1e6 and np.max(np.abs(errors)) < 1.5e6


def test_a_recorded_mjpeg_file_episode_keeps_the_files_packets_and_passes_timing_qa(
    tmp_path: Path, make_video, make_protocol
) -> None:
    # 30 s: longer than an episode, even one that a loaded machine slows to twice its length
    video = make_video(tmp_path / "long.avi", frames=900)
    result = record_session(
        make_protocol(repetitions=1, samples=[{"name": "water", "fluid": "water"}]),
        SessionOptions(
            camera=f"opencv:{video}",
            out=tmp_path,
            yes=True,
            resolution=(160, 120),
            console=Console(file=io.StringIO()),
            session_id="mjpeg",
        ),
    )
    assert result.statuses == {"water_000": "recorded"}
    log = tmp_path / "mjpeg" / "episodes" / "water_000.mcap"
    reader = EpisodeReader(log)
    packets = _packets(video)
    logged = list(reader.jpeg_frames())
    assert len(logged) > 150
    assert all(f.jpeg == packets[f.frame_index] for f in logged)
    assert {t.clock for t in reader.camera_timing().values()} == {"stream_pts"}
    report = check_episode(log)
    for name in ("camera.frames_dropped", "camera.frame_jitter", "camera.largest_gap"):
        assert report.check(name).verdict == "pass", report.check(name)
