"""A camera through ``cv2.VideoCapture``: a device index, a stream URL or a video file.

The camera is asked for MJPG at the protocol's size and rate, and what it delivers
(fourcc, size, rate) is checked. When it sends JPEG and ``encoding`` is ``passthrough``
the capture is put in raw mode (``CAP_PROP_FORMAT = -1`` on the FFMPEG backend,
``CAP_PROP_CONVERT_RGB = 0`` on V4L2): ``read()`` then hands over the encoded packet,
stored as it is — no decode and re-encode on the recording path, and no second lossy
generation in the log.

Frames are grabbed on a capture thread. Each frame's stamp is the driver's where the
backend has one (``CAP_PROP_POS_MSEC``: the V4L2 buffer time, a stream's or file's
presentation time), mapped onto the episode clock online
(:class:`~visclab.collection.device_clock.DeviceClockMapping`); its arrival (the episode
clock right after ``read()`` returns) is kept beside it. Frame numbers come from
``CAP_PROP_POS_FRAMES`` (the V4L2 buffer sequence), so frames the device dropped show as
gaps. A video file is replayed at its own frame rate, as if it were a live camera, which
is how the tests drive this backend.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from visclab.collection.camera import BufferedCamera, CapturedFrame
from visclab.collection.clock import Clock
from visclab.collection.device_clock import DeviceClockMapping, arrival_timing
from visclab.collection.errors import CollectionError
from visclab.episode_log.codec import jpeg_size

FPS_TOLERANCE = 0.01
READ_FAILURES_BEFORE_GIVING_UP = 50

# V4L2 conventions for CAP_PROP_AUTO_EXPOSURE through OpenCV: 0.25 manual, 0.75 auto.
_V4L2_MANUAL_EXPOSURE = 0.25
_V4L2_AUTO_EXPOSURE = 0.75
MJPG = "MJPG"
JPEG_FOURCCS = frozenset({"MJPG", "mjpg", "JPEG", "jpeg"})
ENCODINGS = ("passthrough", "reencode")


def fourcc_text(value: float) -> str:
    """``CAP_PROP_FOURCC``'s number as its four characters (``"?"`` when unknown)."""
    code = int(value)
    if code <= 0:
        return "?"
    text = code.to_bytes(4, "little").decode("latin-1")
    return text if text.isprintable() else "?"


class OpenCVCamera(BufferedCamera):
    """Args:
    source: ``"0"`` (device index), a URL (``rtsp://…``) or a video file path.
    clock: the episode clock stamping each frame.
    fps, width_px, height_px: what the protocol asks for; checked against the device.
    exposure: ``"fixed"`` turns auto exposure off where the device allows it.
    exposure_value: device units for ``CAP_PROP_EXPOSURE`` (None keeps the device's).
    intrinsics: 3 × 3 pixel matrix when the camera is calibrated.
    pose: the optical frame in the robot base frame (position m, quaternion x y z w), when
        measured (``camera.pose`` of the protocol).
    buffer_frames: frames held between two ``drain()`` calls before the oldest drops.
    encoding: ``passthrough`` stores the camera's JPEG bytes when it sends JPEG;
        ``reencode`` decodes every frame (the log then holds visclab's JPEG).
    """

    name = "opencv"

    def __init__(
        self,
        source: str,
        clock: Clock,
        *,
        fps: float,
        width_px: int,
        height_px: int,
        exposure: str = "fixed",
        exposure_value: float | None = None,
        intrinsics: np.ndarray | None = None,
        pose: tuple[tuple[float, float, float], tuple[float, float, float, float]] | None = None,
        buffer_frames: int = 64,
        encoding: str = "passthrough",
    ) -> None:
        if encoding not in ENCODINGS:
            raise CollectionError(
                f"camera encoding {encoding!r} is unknown: use one of {', '.join(ENCODINGS)}"
            )
        self.source = source
        self.encoding = encoding
        self.passthrough = False
        """True once connected in raw mode: frames are the camera's own JPEG bytes."""
        self.delivered = ""
        """What the device delivers, as checked at connect (``MJPG 1920x1440 @ 30 fps``)."""
        self.timestamp_clock = ""
        """The device clock the stamps come from, or ``arrival`` (known after connect)."""
        super().__init__(
            fps=fps,
            width_px=width_px,
            height_px=height_px,
            intrinsics=intrinsics,
            pose=pose,
            buffer_frames=buffer_frames,
        )
        self._clock = clock
        self._exposure = exposure
        self._exposure_value = exposure_value
        self._capture: Any = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._is_file = False
        self.ended = False
        """A replayed file has no frames left (the orchestrator then times out)."""
        self.error: str | None = None

    # -- lifecycle --------------------------------------------------------------------------

    def _open(self) -> Any:
        source: int | str
        if self.source.isdigit():
            source = int(self.source)
        elif "://" in self.source:
            source = self.source
        else:
            path = Path(self.source)
            if not path.is_file():
                raise CollectionError(
                    f"camera source {self.source!r} is neither a device index, a URL nor an "
                    "existing video file: use opencv:0 for the first camera, "
                    "opencv:rtsp://… or opencv:/path/to/video.mp4"
                )
            source = str(path)
            self._is_file = True
        capture = cv2.VideoCapture(source)
        if not capture.isOpened():
            raise CollectionError(
                f"OpenCV cannot open camera {self.source!r}: check the device index or path, "
                "that no other program holds the camera, and its permissions (video group)"
            )
        return capture

    def _configure(self, capture: Any) -> None:
        """Ask a live device for MJPG at the protocol's size and rate, and set exposure."""
        if self._is_file:
            return
        width, height = self._size
        capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*MJPG))
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        capture.set(cv2.CAP_PROP_FPS, self._fps)
        fixed = self._exposure == "fixed"
        capture.set(
            cv2.CAP_PROP_AUTO_EXPOSURE, _V4L2_MANUAL_EXPOSURE if fixed else _V4L2_AUTO_EXPOSURE
        )
        if fixed and self._exposure_value is not None:
            capture.set(cv2.CAP_PROP_EXPOSURE, float(self._exposure_value))

    def _raw_mode(self, capture: Any, fourcc: str) -> bool:
        """Put the capture in raw mode when the camera sends JPEG and pass-through is
        wanted; True when ``read()`` now hands over the encoded packets."""
        if self.encoding != "passthrough" or fourcc not in JPEG_FOURCCS:
            return False
        if capture.getBackendName() == "V4L2":
            return bool(capture.set(cv2.CAP_PROP_CONVERT_RGB, 0))
        return bool(capture.set(cv2.CAP_PROP_FORMAT, -1))

    def _first_frame(self, capture: Any) -> tuple[Any, int, int]:
        """Read the first frame; -> (frame, width, height), checked against the protocol."""
        fourcc = fourcc_text(capture.get(cv2.CAP_PROP_FOURCC))
        self.passthrough = self._raw_mode(capture, fourcc)
        ok, first = capture.read()
        if not ok or first is None:
            raise CollectionError(
                f"camera {self.source!r} opened but delivered no frame; check the cable, "
                "the device's permissions, or the file's codec"
            )
        if self.passthrough and not (first.ndim == 2 and first.shape[0] == 1):
            self.passthrough = False  # the backend decoded after all
        if self.passthrough:
            width, height = jpeg_size(first.tobytes())
        else:
            height, width = first.shape[:2]
        actual_fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.delivered = f"{fourcc} {width}x{height} @ {actual_fps:g} fps"
        wrong_size = (width, height) != self._size
        wrong_fps = actual_fps > 0 and abs(actual_fps - self._fps) > FPS_TOLERANCE * self._fps
        if wrong_size or wrong_fps:
            asked = f"{MJPG} {self._size[0]}x{self._size[1]} @ {self._fps:g} fps"
            fix = (
                f"pass --resolution {width}x{height} or change camera.width_px/height_px"
                if wrong_size
                else f"set camera.fps to {actual_fps:g}"
            )
            raise CollectionError(
                f"camera {self.source!r} delivers {self.delivered} but the protocol asks for "
                f"{asked}: {fix}, or use a mode the camera has (v4l2-ctl --list-formats-ext)"
            )
        return first, width, height

    def connect(self) -> None:
        if self._thread is not None:
            return
        capture = self._open()
        try:
            self._configure(capture)
            first, _, _ = self._first_frame(capture)
        except BaseException:
            capture.release()
            raise
        self._capture = capture
        self._running.set()
        self._thread = threading.Thread(
            target=self._capture_loop, args=(first,), name="opencv-capture", daemon=True
        )
        self._thread.start()

    def disconnect(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._capture is not None:
            self._capture.release()
            self._capture = None

    # -- capture thread ---------------------------------------------------------------------

    def _device_stamp(self) -> tuple[float, float]:
        """(``CAP_PROP_POS_MSEC``, ``CAP_PROP_POS_FRAMES``) of the frame just read."""
        return (
            float(self._capture.get(cv2.CAP_PROP_POS_MSEC)),
            float(self._capture.get(cv2.CAP_PROP_POS_FRAMES)),
        )

    def _device_clock(self) -> str:
        backend = self._capture.getBackendName()
        return "v4l2_buffer" if backend == "V4L2" else "stream_pts"

    def _capture_loop(self, first: np.ndarray) -> None:
        period_s = 1.0 / self._fps
        start_s = time.monotonic()
        count = 0
        mapping = DeviceClockMapping(self._device_clock())
        first_number: float | None = None
        last_number, last_index, last_msec = -1.0, -1, -1.0
        image: np.ndarray | None = first
        failures = 0
        while self._running.is_set():
            if image is None:
                ok, image = self._capture.read()
                if not ok or image is None:
                    image = None
                    if self._is_file:
                        self.ended = True
                        return
                    failures += 1
                    if failures >= READ_FAILURES_BEFORE_GIVING_UP:
                        self.error = f"camera {self.source!r} stopped delivering frames"
                        return
                    time.sleep(0.01)
                    continue
                failures = 0
            msec, number = self._device_stamp()
            if self._is_file:  # replay at the file's rate, as a live camera would deliver
                delay_s = start_s + count * period_s - time.monotonic()
                if delay_s > 0:
                    time.sleep(delay_s)
            arrival_ns = self._clock.arrival_ns()
            if first_number is None:
                first_number = number
            # the device's frame number where it advances (gaps = frames it dropped)
            if number >= 0 and (count == 0 or number > last_number):
                index = round(number - first_number)
            else:
                index = last_index + 1
            last_number, last_index = number, index
            # a stamp that does not advance (0 on backends without one) is not a clock
            if msec > last_msec and (msec > 0 or count == 0):
                capture_ns, timing = mapping.map(round(msec * 1e6), arrival_ns)
                last_msec = msec
            else:
                capture_ns, timing = arrival_ns, arrival_timing(arrival_ns)
            self.timestamp_clock = timing.clock
            if self.passthrough:
                frame = CapturedFrame(None, capture_ns, index, jpeg=image.tobytes(), timing=timing)
            else:
                frame = CapturedFrame(image, capture_ns, index, timing=timing)
            self._deliver(frame)
            count += 1
            image = None
