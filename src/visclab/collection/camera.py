"""The Camera interface: frames with their measured capture time and index.

A camera delivers every frame it captured since the last :meth:`Camera.drain` call (in
order), so the orchestrator can log them all; :meth:`Camera.latest` gives the newest one
for display. Backends: ``sim`` (rendered by the simulated lab at each frame boundary of
virtual time) and ``opencv`` (``cv2.VideoCapture`` on its own capture thread).
"""

from __future__ import annotations

import abc
import threading
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from visclab.collection.device import Device
from visclab.episode_log.reader import REDUCE_FLAGS
from visclab.formats.log_schema import CameraTiming, DepthFrame


@dataclass(frozen=True, slots=True)
class CapturedFrame:
    """One frame as captured, stamped when it was captured (on the episode clock).

    A camera that sends JPEG hands over its bytes (``jpeg``) and no pixels: nothing is
    decoded on the capture or recording thread. :meth:`pixels` decodes them for the few
    consumers that need an image (the live view), off those threads.
    """

    image: np.ndarray | None
    """BGR ``uint8`` (H, W, 3); None when the frame is the camera's own ``jpeg``."""
    capture_time_ns: int
    frame_index: int
    surface: tuple[np.ndarray, np.ndarray] | None = None
    """Simulated lab only: the ground-truth free surface (x_m, height_m) at capture time."""
    scene: tuple[np.ndarray, np.ndarray] | None = None
    """Simulated lab only: bottle and fluid-surface points (N, 3) m and RGBA (N, 4)."""
    jpeg: bytes | None = None
    """The camera's own JPEG bytes (MJPEG pass-through), stored as they are."""
    timing: CameraTiming | None = None
    """Which clock the stamp came from and how it was mapped (real cameras)."""
    camera: str | None = None
    """The name of the camera it came from; None: the episode's primary camera."""
    depth: tuple[DepthFrame, ...] = ()
    """RealSense with depth: the depth images that came since the camera's last frame."""

    def pixels(self, reduce: int = 1) -> np.ndarray:
        """The image as BGR ``uint8``: ``image``, or ``jpeg`` decoded at 1/``reduce``
        (1, 2, 4 or 8) of its size.

        Raises:
            ValueError: the frame's JPEG cannot be decoded.
        """
        if self.image is not None:
            return self.image

        assert self.jpeg is not None, "a frame holds pixels or JPEG bytes"
        image = cv2.imdecode(np.frombuffer(self.jpeg, dtype=np.uint8), REDUCE_FLAGS[reduce])
        if image is None:
            raise ValueError(f"frame {self.frame_index}: the camera's JPEG is not decodable")
        return image


class Camera(Device):
    """A camera. Use as a context manager (connect / disconnect)."""

    name: str = "camera"

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device and check it gives the requested fps and resolution.

        Raises:
            CollectionError: no such device, or it cannot deliver what was asked.
        """

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the device (idempotent)."""

    @property
    @abc.abstractmethod
    def fps(self) -> float: ...

    @property
    @abc.abstractmethod
    def resolution(self) -> tuple[int, int]:
        """(width, height) in pixels."""

    @abc.abstractmethod
    def drain(self) -> list[CapturedFrame]:
        """Every frame captured since the last call, oldest first (never blocks)."""

    @abc.abstractmethod
    def latest(self) -> CapturedFrame | None:
        """The newest frame captured so far, or None."""

    @property
    def dropped_frames(self) -> int:
        """Frames the camera captured but had to discard before :meth:`drain` (overflow)."""
        return 0

    def intrinsics(self) -> np.ndarray | None:
        """The 3 × 3 pixel intrinsics matrix when known."""
        return None

    def pose_in_base(
        self,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]] | None:
        """The camera's optical frame (x right, y down, z forward) in the robot base
        frame, (position m, quaternion x y z w), when known."""
        return None


def camera_pose_of(
    camera: object,
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]] | None:
    """``camera.pose_in_base()``, or None for a custom camera (a factory's duck-typed
    object) that does not have it."""
    pose_in_base = getattr(camera, "pose_in_base", None)
    return pose_in_base() if callable(pose_in_base) else None


class BufferedCamera(Camera):
    """A camera whose capture thread hands frames to :meth:`_deliver`: the buffer between
    two :meth:`drain` calls (the oldest frame drops when it is full, counted), the newest
    frame, and the settings every device camera reports.

    Args:
        fps, width_px, height_px: what the protocol asks for (checked by the subclass).
        intrinsics: 3 × 3 pixel matrix when the camera is calibrated.
        pose: the optical frame in the robot base frame (position m, quaternion x y z w).
        buffer_frames: frames held between two ``drain()`` calls before the oldest drops.
    """

    def __init__(
        self,
        *,
        fps: float,
        width_px: int,
        height_px: int,
        intrinsics: np.ndarray | None = None,
        pose: tuple[tuple[float, float, float], tuple[float, float, float, float]] | None = None,
        buffer_frames: int = 64,
    ) -> None:
        self._fps = float(fps)
        self._size = (int(width_px), int(height_px))
        self._intrinsics = intrinsics
        self._pose = pose
        self._buffer: deque[CapturedFrame] = deque()
        self._buffer_frames = buffer_frames
        self._lock = threading.Lock()
        self._latest: CapturedFrame | None = None
        self._dropped = 0

    def _deliver(self, frame: CapturedFrame) -> None:
        """Called by the capture thread with each frame, in order."""
        with self._lock:
            if len(self._buffer) >= self._buffer_frames:
                self._buffer.popleft()
                self._dropped += 1
            self._buffer.append(frame)
            self._latest = frame

    @property
    def fps(self) -> float:
        return self._fps

    @property
    def resolution(self) -> tuple[int, int]:
        return self._size

    def drain(self) -> list[CapturedFrame]:
        with self._lock:
            frames = list(self._buffer)
            self._buffer.clear()
        return frames

    def latest(self) -> CapturedFrame | None:
        return self._latest

    @property
    def dropped_frames(self) -> int:
        return self._dropped

    def intrinsics(self) -> np.ndarray | None:
        return self._intrinsics

    def pose_in_base(
        self,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]] | None:
        return self._pose
