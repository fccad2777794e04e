"""The RealSense backend against the real librealsense: its own ``software_device`` (frames
pushed with hardware-clock timestamps and frame numbers) and a recording made from it,
played back through ``rs.config.enable_device_from_file``. No camera, no fake."""

from __future__ import annotations

import io
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from visclab.collection import CollectionError, record_session
from visclab.collection.backends import Station
from visclab.collection.clock import WallClock
from visclab.collection.realsense_camera import RealSenseCamera, import_pyrealsense2
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader
from visclab.formats.errors import FormatError
from visclab.view.recordings import rrd_row_counts

from .conftest import smoke_variant

try:
    rs = import_pyrealsense2()
except CollectionError as error:  # the one reason to skip: the library is not installed
    pytest.skip(f"pyrealsense2 cannot be imported: {error}", allow_module_level=True)

# librealsense plays a recording back in real time and skips what a starved reader misses
pytestmark = pytest.mark.realtime

W, H, FPS = 160, 120, 30
K = (150.0, 151.0, 80.5, 60.5)  # fx fy ppx ppy


RECORDED_FRAMES = 450
DEPTH_UNITS_M = 0.0001  # an L515's units: depth counts of 0.1 mm, logged in mm


def depth_counts(number: int) -> np.ndarray:
    """The depth image pushed with frame ``number``: ``10 * (number + x)`` counts of 0.1
    mm at column ``x``, so ``number + x`` millimetres."""
    return np.broadcast_to(10 * (number + np.arange(W, dtype=np.uint16)), (H, W)).copy()


class SoftwareCamera:
    """A librealsense ``software_device`` with one BGR8 colour stream (and, with
    ``depth``, a Z16 depth stream on a sensor of its own); :meth:`push` sends a frame with
    the given frame number, stamped ``1000 ms + number / fps`` on the hardware clock (or
    another domain), the depth frame first."""

    def __init__(self, serial: str = "012345678901", depth: bool = False) -> None:
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.serial_number, serial)
        self.device.register_info(rs.camera_info.name, "visclab software camera")
        self.sensor = self.device.add_sensor("RGB Camera")
        intrinsics = rs.intrinsics()
        intrinsics.width, intrinsics.height = W, H
        intrinsics.fx, intrinsics.fy, intrinsics.ppx, intrinsics.ppy = K
        intrinsics.model = rs.distortion.brown_conrady
        intrinsics.coeffs = [0.1, -0.05, 0.0, 0.0, 0.01]
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid = rs.stream.color, 0, 1
        stream.width, stream.height, stream.fps, stream.bpp = W, H, FPS, 3
        stream.fmt, stream.intrinsics = rs.format.bgr8, intrinsics
        self.profile = self.sensor.add_video_stream(stream).as_video_stream_profile()
        self.depth_sensor = self.depth_profile = None
        if depth:
            self.depth_sensor = self.device.add_sensor("Stereo Module")
            z16 = rs.video_stream()
            z16.type, z16.index, z16.uid = rs.stream.depth, 0, 2
            z16.width, z16.height, z16.fps, z16.bpp = W, H, FPS, 2
            z16.fmt, z16.intrinsics = rs.format.z16, intrinsics
            added = self.depth_sensor.add_video_stream(z16)
            self.depth_profile = added.as_video_stream_profile()
            self.depth_sensor.add_read_only_option(rs.option.depth_units, DEPTH_UNITS_M)

    def push_depth(self, number: int, domain=None, depth_sensor=None) -> None:
        depth = rs.software_video_frame()
        depth.pixels, depth.stride, depth.bpp = depth_counts(number), W * 2, 2
        depth.timestamp = 1000.0 + number * 1000.0 / FPS
        depth.domain = domain or rs.timestamp_domain.hardware_clock
        depth.frame_number, depth.depth_units = number, DEPTH_UNITS_M
        depth.profile = self.depth_profile
        (depth_sensor or self.depth_sensor).on_video_frame(depth)

    def push(self, number: int, domain=None, sensor=None, depth_sensor=None) -> None:
        if self.depth_sensor is not None:
            self.push_depth(number, domain, depth_sensor)
        image = np.full((H, W, 3), number % 256, np.uint8)
        frame = rs.software_video_frame()
        frame.pixels, frame.stride, frame.bpp = image, W * 3, 3
        frame.timestamp = 1000.0 + number * 1000.0 / FPS
        frame.domain = domain or rs.timestamp_domain.hardware_clock
        frame.frame_number = number
        frame.profile = self.profile
        (sensor or self.sensor).on_video_frame(frame)

    def feed(
        self, numbers, stop: threading.Event, sensor=None, domain=None, depth_sensor=None
    ) -> threading.Thread:
        """Push ``numbers`` from a thread, each at its time on the stream's rate (as the
        camera would), once the stream is open (frames pushed before are not delivered)."""

        def run() -> None:
            while not (sensor or self.sensor).get_active_streams():
                if stop.wait(0.01):
                    return
            time.sleep(0.1)  # opened, then started
            start_s = time.monotonic()
            for number in numbers:  # at its time: a missing number took its period too
                delay_s = start_s + (number - numbers[0]) / FPS - time.monotonic()
                if stop.wait(max(0.0, delay_s)):
                    return
                self.push(number, domain=domain, sensor=sensor, depth_sensor=depth_sensor)

        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        return thread


def _numbers(count: int, gap_after: int, gap: int) -> list[int]:
    """Frame numbers 0.. with ``gap`` numbers missing after ``gap_after``."""
    return [n if n <= gap_after else n + gap for n in range(count)]


def _collect(camera: RealSenseCamera, count: int, timeout_s: float = 10.0) -> list:
    frames: list = []
    started = time.monotonic()
    while len(frames) < count and time.monotonic() - started < timeout_s and not camera.ended:
        frames += camera.drain()
        time.sleep(0.02)
    return frames + camera.drain()


def test_software_device_frames_keep_hardware_stamps_frame_numbers_and_intrinsics() -> None:
    source = SoftwareCamera()
    stop = threading.Event()
    numbers = _numbers(40, gap_after=19, gap=3)
    camera = RealSenseCamera(
        "", WallClock(), fps=FPS, width_px=W, height_px=H, device=source.device
    )
    source.feed(numbers, stop)
    try:
        with camera:
            frames = _collect(camera, len(numbers))
    finally:
        stop.set()
    assert camera.timestamp_clock == "realsense_hardware_clock"
    assert [f.frame_index for f in frames] == numbers  # the 3 missing numbers are gaps
    assert frames[5].image.shape == (H, W, 3) and int(frames[5].image[0, 0, 0]) == 5
    device_ms = np.array([f.timing.device_time_ns for f in frames]) * 1e-6
    np.testing.assert_allclose(device_ms, [1000 + n * 1000 / FPS for n in numbers], atol=1e-3)
    assert {f.timing.clock for f in frames} == {"realsense_hardware_clock"}
    times = np.array([f.capture_time_ns for f in frames])
    arrivals = np.array([f.timing.arrival_time_ns for f in frames])
    assert np.all(times <= arrivals)
    # capture times follow the camera's clock (3 missing frames are a 4-period gap); a
    # step is shorter only where a faster arrival lowered the offset's envelope
    errors = np.diff(times) / (1e9 / FPS) - np.diff(numbers)
    assert np.median(np.abs(errors)) < 1e-3 and np.all(errors < 1e-6)
    offsets = np.array([f.timing.offset_ns for f in frames])
    assert np.all(np.diff(offsets) <= 0)
    k = camera.intrinsics()
    assert k is not None and tuple(k[[0, 1, 0, 1], [0, 1, 2, 2]]) == K
    assert camera.distortion == pytest.approx((0.1, -0.05, 0.0, 0.0, 0.01))


def test_stamps_without_metadata_support_are_refused_with_the_fix() -> None:
    source = SoftwareCamera()
    stop = threading.Event()
    source.feed(range(30), stop, domain=rs.timestamp_domain.system_time)
    camera = RealSenseCamera(
        "", WallClock(), fps=FPS, width_px=W, height_px=H, device=source.device
    )
    try:
        with pytest.raises(CollectionError, match=r"no hardware timestamps.*metadata support"):
            camera.connect()
    finally:
        stop.set()


def test_a_stream_the_device_lacks_is_refused() -> None:
    source = SoftwareCamera()
    camera = RealSenseCamera("", WallClock(), fps=60, width_px=W, height_px=H, device=source.device)
    with pytest.raises(CollectionError, match=r"no BGR8/RGB8 colour stream at 160x120 @ 60 fps"):
        camera.connect()


def test_no_camera_or_missing_recording_is_one_clear_message(tmp_path: Path) -> None:
    if len(rs.context().query_devices()):
        pytest.fail("a RealSense camera is connected: this test needs none")
    for source, message in (
        ("", "no RealSense camera found"),
        ("123", "no RealSense camera found"),
        (str(tmp_path / "nope.bag"), "nope.bag does not exist"),
    ):
        camera = RealSenseCamera(source, WallClock(), fps=FPS, width_px=W, height_px=H)
        with pytest.raises(CollectionError, match=message):
            camera.connect()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[int]]:
    """A recording of the software device (librealsense 2.59 writes rosbag2 ``.db3``):
    450 frames, 15 s at 30 fps, 2 frame numbers missing after 99: longer than an episode
    that plays it back, also on a loaded machine (playback ends the camera's stream)."""
    path = tmp_path_factory.mktemp("rs") / "software.db3"
    source = SoftwareCamera()
    recorder = rs.recorder(str(path), source.device)
    sensor = recorder.query_sensors()[0]
    queue = rs.frame_queue(64, keep_frames=False)
    sensor.open(source.profile)
    sensor.start(queue)
    numbers = _numbers(RECORDED_FRAMES, gap_after=99, gap=2)
    source.feed(numbers, threading.Event()).join()
    time.sleep(0.2)
    sensor.stop()
    sensor.close()
    del sensor, recorder  # the recorder writes the file when released
    assert path.stat().st_size > 0
    return path, numbers


def _record_water_episode(out: Path, recording: Path, make_protocol, **changes) -> Path:
    """One water episode of the smoke protocol (with ``changes``), filmed by the
    recording played back as the camera; -> its log."""
    printed = io.StringIO()
    result = record_session(
        make_protocol(
            repetitions=1,
            samples=[{"name": "water", "fluid": "water"}],
            # librealsense's playback stalls for over 0.5 s on a loaded CI machine (seen:
            # "delivered no frame for 0.51 s"); a camera's silence still fails at 2 s
            camera__max_frame_gap_s=2.0,
            **changes,
        ),
        SessionOptions(
            camera=f"realsense:{recording}",
            out=out,
            yes=True,
            resolution=(W, H),
            console=Console(file=printed, width=200),
            session_id="rs",
        ),
    )
    assert result.statuses == {"water_000": "recorded"}, printed.getvalue()
    return out / "rs" / "episodes" / "water_000.mcap"


def test_a_recording_plays_back_with_its_stamps_and_frame_numbers(recording) -> None:
    path, numbers = recording
    camera = RealSenseCamera(str(path), WallClock(), fps=FPS, width_px=W, height_px=H)
    with camera:
        frames = _collect(camera, 60, timeout_s=5)
    assert camera.timestamp_clock == "realsense_hardware_clock"
    indices = [f.frame_index for f in frames]
    # the recording's own numbers, in order; a frame its recorder lost on a loaded machine
    # is a gap here as it would be on a camera
    assert len(indices) >= 60 and np.all(np.diff(indices) >= 1)
    assert set(indices) <= set(numbers) and indices[0] == numbers[0]
    device_ms = np.array([f.timing.device_time_ns for f in frames]) * 1e-6
    np.testing.assert_allclose(device_ms, [1000 + n * 1000 / FPS for n in indices], atol=1e-3)
    assert tuple(camera.intrinsics()[[0, 1, 0, 1], [0, 1, 2, 2]]) == K


def test_an_episode_recorded_from_the_recording_logs_stamps_drops_and_calibration(
    tmp_path: Path, recording, make_protocol
) -> None:
    path, _ = recording
    # a longer settle: the 2 missing frames may fall in it
    log = _record_water_episode(tmp_path, path, make_protocol, motion__settle_s=6.0)
    reader = EpisodeReader(log)
    timing = reader.camera_timing()
    assert {t.clock for t in timing.values()} == {"realsense_hardware_clock"}
    indices = reader.frame_indices()
    assert np.all(np.diff(indices) >= 1)
    assert {99, 102} <= set(indices) and not {100, 101} & set(indices)
    # drops are counted from the camera's frame numbers: the two it never sent, and any
    # the loaded machine cost on the way (each a missing number, too)
    missing = int(indices[-1] - indices[0] + 1) - len(indices)
    assert missing >= 2 and reader.summary().dropped_frames == missing
    calibration = reader.calibration()
    assert calibration is not None and (calibration.width, calibration.height) == (W, H)
    assert tuple(calibration.k[[0, 1, 0, 1], [0, 1, 2, 2]]) == K


# -- depth -------------------------------------------------------------------------------


def test_depth_comes_with_each_colour_frame_in_millimetres_stamped_on_its_own() -> None:
    source = SoftwareCamera(depth=True)
    stop = threading.Event()
    camera = RealSenseCamera(
        "", WallClock(), fps=FPS, width_px=W, height_px=H, depth_size=(W, H), device=source.device
    )
    source.feed(list(range(30)), stop)
    try:
        with camera:
            frames = _collect(camera, 30)
    finally:
        stop.set()
    assert len(frames) == 30
    # every depth frame once, in order, with the colour frame the capture thread handles
    # when it comes (the two sensors deliver on threads of their own: on a loaded machine
    # a depth frame can come a frame early or late)
    carried = [(frame, depth) for frame in frames for depth in frame.depth]
    assert [depth.frame_index for _, depth in carried] == list(range(30))
    for frame, depth in carried:
        assert depth.depth_mm.dtype == np.uint16 and depth.depth_mm.shape == (H, W)
        # 10 × (n + x) counts of 0.1 mm are n + x millimetres
        np.testing.assert_array_equal(depth.depth_mm[H // 2], depth.frame_index + np.arange(W))
        # the device time of its own number, mapped through the depth stream's mapping
        lag_ns = frame.capture_time_ns - depth.capture_time_ns
        expected_ns = (frame.frame_index - depth.frame_index) * 1e9 / FPS
        assert abs(lag_ns - expected_ns) < 0.5e9 / FPS  # within half a frame: its own number


def test_every_depth_frame_since_the_last_colour_frame_rides_with_the_next() -> None:
    source = SoftwareCamera(depth=True)
    camera = RealSenseCamera(
        "", WallClock(), fps=FPS, width_px=W, height_px=H, depth_size=(W, H), device=source.device
    )

    def run() -> None:
        while not source.sensor.get_active_streams():
            time.sleep(0.01)
        time.sleep(0.1)
        source.push(0)
        time.sleep(0.1)
        source.push_depth(1)  # two depth frames and no colour frame between them
        source.push_depth(2)
        time.sleep(0.05)
        source.push(3)

    threading.Thread(target=run, daemon=True).start()
    with camera:
        frames = _collect(camera, 2, timeout_s=5)
    assert [f.frame_index for f in frames] == [0, 3]
    assert [[d.frame_index for d in f.depth] for f in frames] == [[0], [1, 2, 3]]


def test_a_depth_mode_the_device_lacks_is_refused() -> None:
    source = SoftwareCamera(depth=True)
    camera = RealSenseCamera(
        "", WallClock(), fps=FPS, width_px=W, height_px=H, depth_size=(2 * W, H),
        device=source.device,
    )  # fmt: skip
    with pytest.raises(CollectionError, match=r"no Z16 depth stream at 320x120 @ 30 fps"):
        camera.connect()
    colour_only = RealSenseCamera(
        "", WallClock(), fps=FPS, width_px=W, height_px=H, depth_size=(W, H),
        device=SoftwareCamera().device,
    )  # fmt: skip
    with pytest.raises(CollectionError, match=r"no Z16 depth stream"):
        colour_only.connect()


@pytest.fixture(scope="module")
def depth_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recording of the software device with colour and depth, 450 frames of each."""
    path = tmp_path_factory.mktemp("rs-depth") / "depth.db3"
    source = SoftwareCamera(serial="111122223333", depth=True)
    recorder = rs.recorder(str(path), source.device)
    color_sensor, depth_sensor = recorder.query_sensors()
    for sensor, profile in ((depth_sensor, source.depth_profile), (color_sensor, source.profile)):
        sensor.open(profile)
        sensor.start(rs.frame_queue(64, keep_frames=False))
    source.feed(list(range(RECORDED_FRAMES)), threading.Event()).join()
    time.sleep(0.2)
    for sensor in (color_sensor, depth_sensor):
        sensor.stop()
        sensor.close()
    del color_sensor, depth_sensor, recorder  # the recorder writes the file when released
    return path


def test_an_episode_with_depth_logs_it_on_its_own_topic_and_the_view_shows_it(
    tmp_path: Path, depth_recording: Path, make_protocol
) -> None:
    depth = {"width_px": W, "height_px": H}
    log = _record_water_episode(tmp_path, depth_recording, make_protocol, camera__depth=depth)
    reader = EpisodeReader(log)
    assert reader.metadata.extra["camera.main.depth"] == f"{W}x{H}"
    assert "/camera/depth" in reader.topics
    depths = list(reader.depth_frames())
    # librealsense's playback, behind on a loaded machine, drops frames of both streams
    # (each a missing number, as for colour); none is lost on visclab's side
    assert len(depths) == reader.depth_count >= 0.75 * reader.frame_count > 0
    numbers = [int(d.depth_mm[0, 0]) for d in depths]  # the pushed frame number, in mm
    for depth, number in zip(depths, numbers, strict=True):
        np.testing.assert_array_equal(depth.depth_mm[0], number + np.arange(W))
        assert depth.frame_index == number - numbers[0]  # numbered from the first
    assert np.all(np.diff(numbers) >= 1)
    times = np.array([d.capture_time_ns for d in depths])
    assert np.all(np.diff(times) > 0)
    frame_times = reader.frame_times_ns()
    assert frame_times[0] - 1e9 / FPS <= times[0] and times[-1] <= frame_times[-1] + 1e9 / FPS

    out = tmp_path / "depth.rrd"
    viewed = subprocess.run(
        [sys.executable, "-c", "from visclab.cli import main; main()", "view", str(log),
         "--save", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert viewed.returncode == 0, viewed.stderr
    counts = rrd_row_counts(out)
    assert counts[("/camera/depth", "DepthImage:buffer")] == len(depths)
    assert counts[("/camera/color", "EncodedImage:blob")] == reader.frame_count


def test_depth_on_a_camera_without_it_is_one_clear_message() -> None:
    with pytest.raises(FormatError, match=r"depth is recorded only by a RealSense camera"):
        smoke_variant(camera__backend="opencv:0", camera__depth={"width_px": 8, "height_px": 8})
    protocol = smoke_variant(camera__depth={"width_px": W, "height_px": H})
    with pytest.raises(CollectionError, match=r"camera 'main' records depth.*RealSense"):
        Station(protocol, camera="sim")
