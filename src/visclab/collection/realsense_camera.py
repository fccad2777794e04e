"""An Intel RealSense camera through librealsense (``pyrealsense2``): ``--camera realsense``.

The colour stream at the protocol's size and rate (BGR8, converted by librealsense), and,
when the protocol's camera has ``depth:``, the depth stream (Z16) at its own size and the
same rate, converted to millimetres and stamped on its own: each colour frame carries the
depth images that came since the one before. Each frame keeps the camera's own
timestamp and its domain (``hardware_clock``: the camera's counter; ``global_time``:
that counter mapped onto the host by librealsense), mapped onto the episode clock online
like every device clock (:class:`~visclab.collection.device_clock.DeviceClockMapping`),
and its frame number, so frames the camera dropped show as gaps. The stream's factory
intrinsics become the calibration message unless the protocol gives its own.

Sources: ``realsense`` (the only camera connected), ``realsense:SERIAL``, or
``realsense:/path/recording.bag`` (``.db3`` from librealsense 2.57 on) replayed in real
time through ``rs.config.enable_device_from_file``. Tests also hand over a device object
(librealsense's ``software_device``), whose colour (and depth) sensor is opened
directly.

``pyrealsense2`` is imported only when this camera is chosen (``pip install
'visclab[realsense]'``).
"""

from __future__ import annotations

import contextlib
import ctypes
import threading
from pathlib import Path
from typing import Any

import numpy as np

from visclab.collection.camera import BufferedCamera, CapturedFrame
from visclab.collection.clock import Clock
from visclab.collection.device_clock import DeviceClockMapping
from visclab.collection.errors import CollectionError
from visclab.formats.log_schema import DEPTH_MM_PER_M, DepthFrame

RECORDING_SUFFIXES = (".bag", ".db3")
FIRST_FRAME_TIMEOUT_MS = 5000
POLL_TIMEOUT_MS = 200
MISSED_POLLS_BEFORE_GIVING_UP = 25
FPS_TOLERANCE = 0.01


def depth_in_mm(raw: np.ndarray, units_m: float) -> np.ndarray:
    """A Z16 image in the sensor's ``units_m`` per count as ``uint16`` millimetres (0 stays
    "no depth"; beyond 65.535 m saturates)."""
    if abs(units_m * DEPTH_MM_PER_M - 1.0) < 1e-6:  # the D400 default: counts are millimetres
        return raw.astype(np.uint16, copy=True)
    mm = np.rint(raw.astype(np.float64) * (units_m * DEPTH_MM_PER_M))
    return np.clip(mm, 0, np.iinfo(np.uint16).max).astype(np.uint16)


def import_pyrealsense2() -> Any:
    """``pyrealsense2``, or a CollectionError that says how to install it.

    Its wheel links to the system's libusb-1.0; where that is missing, the copy of the
    ``libusb-package`` wheel is loaded first (installed with the extra)."""
    try:
        import pyrealsense2 as rs
    except ImportError as error:
        if "libusb" not in str(error):
            raise CollectionError(
                "--camera realsense needs pyrealsense2: pip install 'visclab[realsense]'"
            ) from None
        _load_bundled_libusb(error)
        import pyrealsense2 as rs
    return rs


def _load_bundled_libusb(error: ImportError) -> None:
    try:
        import libusb_package

        ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
    except (ImportError, OSError, TypeError):
        raise CollectionError(
            f"pyrealsense2 cannot load libusb-1.0 ({error}): install it (apt install "
            "libusb-1.0-0) or pip install 'visclab[realsense]'"
        ) from None


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in text.split(".") if part.isdigit())


class RealSenseCamera(BufferedCamera):
    """Args:
    source: ``""`` (the only connected camera), a serial number, or a recording
        (``.bag`` / ``.db3``).
    clock: the episode clock the camera's timestamps are mapped onto.
    fps, width_px, height_px: the colour stream the protocol asks for.
    intrinsics: the protocol's own 3 × 3 matrix; None takes the camera's.
    pose: the optical frame in the robot base frame, when measured.
    buffer_frames: frames held between two ``drain()`` calls before the oldest drops.
    depth_size: also record the depth stream at this (width, height); None: colour only.
    device: a librealsense device to open instead (``rs.software_device`` in tests).
    """

    name = "realsense"

    def __init__(
        self,
        source: str,
        clock: Clock,
        *,
        fps: float,
        width_px: int,
        height_px: int,
        intrinsics: np.ndarray | None = None,
        pose: tuple[tuple[float, float, float], tuple[float, float, float, float]] | None = None,
        buffer_frames: int = 64,
        depth_size: tuple[int, int] | None = None,
        device: Any = None,
    ) -> None:
        super().__init__(
            fps=fps,
            width_px=width_px,
            height_px=height_px,
            intrinsics=intrinsics,
            pose=pose,
            buffer_frames=buffer_frames,
        )
        self.source = source
        self._clock = clock
        self._given_intrinsics = intrinsics
        self.distortion: tuple[float, ...] = ()
        """The stream's distortion coefficients (librealsense's model, 5 values)."""
        self._device = device
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._pipeline: Any = None
        self._sensor: Any = None
        self._queue: Any = None
        self._depth_size = depth_size
        self._depth_sensor: Any = None
        self._depth_queue: Any = None
        self._depths: list[DepthFrame] = []
        self._first_depth_number: int | None = None
        self._last_depth_number: int | None = None
        self._depth_mapping = DeviceClockMapping("realsense_depth")
        self._playback: Any = None
        self.timestamp_clock = ""
        """``realsense_<domain>`` of the stamps (known after connect)."""
        self.ended = False
        """A recording has no frames left."""
        self.error: str | None = None

    # -- lifecycle --------------------------------------------------------------------------

    def connect(self) -> None:
        if self._thread is not None:
            return
        rs = import_pyrealsense2()
        self._depths, self._depth_mapping = [], DeviceClockMapping("realsense_depth")
        self._first_depth_number = self._last_depth_number = None
        try:
            profile = self._start(rs)
            self._set_intrinsics(profile)
            first = self._next_frame(rs, FIRST_FRAME_TIMEOUT_MS)
            if first is None:
                raise CollectionError(
                    f"RealSense camera {self._what()} started but sent no colour frame in "
                    f"{FIRST_FRAME_TIMEOUT_MS / 1000:g} s; check the USB 3 cable and port"
                )
            self._check_timestamps(rs, first)
        except BaseException:
            self._stop()
            raise
        self._running.set()
        self._thread = threading.Thread(
            target=self._capture_loop, args=(rs, first), name="realsense-capture", daemon=True
        )
        self._thread.start()

    def disconnect(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._stop()

    def _what(self) -> str:
        return repr(self.source) if self.source else "(the only one connected)"

    def _start(self, rs: Any) -> Any:
        """Start the colour stream; -> its stream profile."""
        width, height = self._size
        if self._device is not None:
            return self._start_sensor(rs, self._device)
        config = rs.config()
        if self.source.lower().endswith(RECORDING_SUFFIXES):
            path = Path(self.source)
            if not path.is_file():
                raise CollectionError(
                    f"RealSense recording {self.source} does not exist; pass a .bag or .db3 "
                    "recorded by librealsense (realsense-viewer, rs-record)"
                )
            config.enable_device_from_file(str(path), repeat_playback=False)
        else:
            config.enable_device(self._pick_device(rs))
        config.enable_stream(rs.stream.color, width, height, rs.format.bgr8, round(self._fps))
        streams = f"colour at {width}x{height}"
        if self._depth_size is not None:
            depth_w, depth_h = self._depth_size
            config.enable_stream(rs.stream.depth, depth_w, depth_h, rs.format.z16, round(self._fps))
            streams += f" and depth at {depth_w}x{depth_h}"
        pipeline = rs.pipeline()
        try:
            started = pipeline.start(config)
        except RuntimeError as error:
            raise CollectionError(
                f"RealSense camera {self._what()} cannot stream {streams} @ {self._fps:g} fps "
                f"({error}): use modes it has (rs-enumerate-devices) and set "
                "camera.width_px/height_px/fps (and camera.depth)"
            ) from None
        self._pipeline = pipeline
        device = started.get_device()
        if device.is_playback():
            self._playback = device.as_playback()
        return started.get_stream(rs.stream.color)

    def _pick_device(self, rs: Any) -> str:
        """The serial number to open, after checking it is there and its firmware."""
        devices = list(rs.context().query_devices())
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if not devices:
            raise CollectionError(
                "no RealSense camera found: plug it into a USB 3 port, check `rs-enumerate-"
                "devices` lists it and that its udev rules let this user open it"
            )
        if not self.source and len(devices) > 1:
            raise CollectionError(
                f"{len(devices)} RealSense cameras are connected ({', '.join(serials)}): "
                "pick one with --camera realsense:SERIAL"
            )
        if self.source and self.source not in serials:
            raise CollectionError(
                f"no RealSense camera with serial number {self.source!r} (connected: "
                f"{', '.join(serials)})"
            )
        device = devices[serials.index(self.source) if self.source else 0]
        self._check_firmware(rs, device)
        return str(device.get_info(rs.camera_info.serial_number))

    def _check_firmware(self, rs: Any, device: Any) -> None:
        info = rs.camera_info
        if not (
            device.supports(info.firmware_version)
            and device.supports(info.recommended_firmware_version)
        ):
            return
        have = device.get_info(info.firmware_version)
        want = device.get_info(info.recommended_firmware_version)
        if _version(have) < _version(want):
            raise CollectionError(
                f"RealSense camera {self._what()} runs firmware {have}, older than the "
                f"{want} this librealsense needs for its timestamps and modes: update it "
                "(rs-fw-update or realsense-viewer)"
            )

    def _start_sensor(self, rs: Any, device: Any) -> Any:
        """Open the given device's colour (and depth) stream directly (no pipeline)."""
        width, height = self._size
        found = self._find_profile(rs, device, rs.stream.color, (width, height))
        if found is None:
            raise CollectionError(
                f"RealSense device {self._what()} has no BGR8/RGB8 colour stream at {width}x"
                f"{height} @ {self._fps:g} fps; set camera.width_px/height_px/fps to one it has"
            )
        if self._depth_size is not None:
            depth = self._find_profile(rs, device, rs.stream.depth, self._depth_size)
            if depth is None:
                raise CollectionError(
                    f"RealSense device {self._what()} has no Z16 depth stream at "
                    f"{self._depth_size[0]}x{self._depth_size[1]} @ {self._fps:g} fps; set "
                    "camera.depth to a mode it has (rs-enumerate-devices)"
                )
            self._depth_sensor, self._depth_queue = self._open(rs, *depth)
        self._sensor, self._queue = self._open(rs, *found)
        return found[1]

    def _find_profile(
        self, rs: Any, device: Any, stream: Any, size: tuple[int, int]
    ) -> tuple[Any, Any] | None:
        """(sensor, profile) of ``stream`` at ``size`` and the camera's rate, or None."""
        depth = stream == rs.stream.depth
        formats = (rs.format.z16,) if depth else (rs.format.bgr8, rs.format.rgb8)
        for sensor in device.query_sensors():
            for profile in sensor.get_stream_profiles():
                if profile.stream_type() != stream or not profile.is_video_stream_profile():
                    continue
                video = profile.as_video_stream_profile()
                if (
                    (video.width(), video.height()) == size
                    and abs(profile.fps() - self._fps) <= FPS_TOLERANCE * self._fps
                    and profile.format() in formats
                ):
                    return sensor, profile
        return None

    def _open(self, rs: Any, sensor: Any, profile: Any) -> tuple[Any, Any]:
        queue = rs.frame_queue(self._buffer_frames, keep_frames=True)
        sensor.open(profile)
        sensor.start(queue)
        return sensor, queue

    def _set_intrinsics(self, profile: Any) -> None:
        if self._given_intrinsics is not None:
            return
        i = profile.as_video_stream_profile().get_intrinsics()
        self._intrinsics = np.array([[i.fx, 0.0, i.ppx], [0.0, i.fy, i.ppy], [0.0, 0.0, 1.0]])
        self.distortion = tuple(float(c) for c in i.coeffs)

    def _check_timestamps(self, rs: Any, frame: Any) -> None:
        domain = frame.get_frame_timestamp_domain()
        if domain == rs.timestamp_domain.system_time:
            raise CollectionError(
                f"RealSense camera {self._what()} gives no hardware timestamps (its frames "
                "are stamped on arrival: the kernel lacks RealSense metadata support); "
                "apply librealsense's kernel patch or install librealsense built with "
                "FORCE_RSUSB_BACKEND, then retry"
            )
        video = frame.as_video_frame()
        size = (video.get_width(), video.get_height())
        if size != self._size:
            raise CollectionError(
                f"RealSense camera {self._what()} delivers {size[0]}x{size[1]} but the "
                f"protocol asks for {self._size[0]}x{self._size[1]}: pass --resolution "
                f"{size[0]}x{size[1]} or change camera.width_px/height_px"
            )

    def _stop(self) -> None:
        for stop in (
            lambda: self._pipeline.stop(),
            lambda: self._sensor.stop(),
            lambda: self._sensor.close(),
            lambda: self._depth_sensor.stop(),
            lambda: self._depth_sensor.close(),
        ):
            with contextlib.suppress(AttributeError, RuntimeError):  # not started / stopped
                stop()
        self._pipeline = self._sensor = self._queue = self._playback = None
        self._depth_sensor = self._depth_queue = None

    # -- capture thread ---------------------------------------------------------------------

    def _next_frame(self, rs: Any, timeout_ms: int) -> Any:
        """The next colour frame, or None when none came within ``timeout_ms``; the depth
        frames that came meanwhile are kept (:meth:`_keep_depth`)."""
        if self._pipeline is None:
            self._poll_depth()
            ok, frame = self._queue.try_wait_for_frame(timeout_ms)
            return frame if ok else None
        while True:  # with depth, a frame set may hold depth alone
            ok, frames = self._pipeline.try_wait_for_frames(timeout_ms)
            if not ok:
                return None
            if self._depth_size is not None:
                depth = frames.get_depth_frame()
                if depth:
                    self._keep_depth(depth)
            color = frames.get_color_frame()
            if color:
                return color

    def _poll_depth(self) -> None:
        """Keep every depth frame the depth sensor's queue holds."""
        if self._depth_queue is None:
            return
        while True:
            ok, depth = self._depth_queue.try_wait_for_frame(0)
            if not ok:
                return
            self._keep_depth(depth)

    def _keep_depth(self, raw: Any) -> None:
        """A depth frame as it arrives: in millimetres, stamped through its own clock
        mapping and numbered from the first depth frame. The pipeline's frame sets repeat
        the last depth frame beside a colour frame that has no new one: kept once."""
        number = int(raw.get_frame_number())
        if number == self._last_depth_number:
            return
        self._last_depth_number = number
        if self._first_depth_number is None:
            self._first_depth_number = number
        device_ns = round(float(raw.get_timestamp()) * 1e6)
        capture_ns, _ = self._depth_mapping.map(device_ns, self._clock.arrival_ns())
        depth_mm = depth_in_mm(np.asanyarray(raw.get_data()), raw.as_depth_frame().get_units())
        self._depths.append(DepthFrame(depth_mm, capture_ns, number - self._first_depth_number))

    def _capture_loop(self, rs: Any, first: Any) -> None:
        domain = str(first.get_frame_timestamp_domain()).rsplit(".", 1)[-1]
        mapping = DeviceClockMapping(f"realsense_{domain}")
        self.timestamp_clock = mapping.clock
        first_number = int(first.get_frame_number())
        last_index = -1
        frame: Any = first
        missed = 0
        while self._running.is_set():
            if frame is None:
                frame = self._next_frame(rs, POLL_TIMEOUT_MS)
                if frame is None:
                    if self._playback is not None and (
                        self._playback.current_status() == rs.playback_status.stopped
                    ):
                        self.ended = True
                        return
                    missed += 1
                    if missed >= MISSED_POLLS_BEFORE_GIVING_UP:
                        self.error = f"RealSense camera {self._what()} stopped sending frames"
                        return
                    continue
                missed = 0
            arrival_ns = self._clock.arrival_ns()
            image = np.asanyarray(frame.get_data()).copy()  # the frame's buffer is reused
            if frame.get_profile().format() == rs.format.rgb8:
                image = image[:, :, ::-1].copy()
            index = int(frame.get_frame_number()) - first_number
            if index <= last_index:  # a counter that restarted: keep the order
                index = last_index + 1
            last_index = index
            device_ns = round(float(frame.get_timestamp()) * 1e6)
            capture_ns, timing = mapping.map(device_ns, arrival_ns)
            if self._pipeline is None:
                self._poll_depth()
            depth, self._depths = tuple(self._depths), []
            captured = CapturedFrame(image, capture_ns, index, timing=timing, depth=depth)
            self._deliver(captured)
            frame = None
