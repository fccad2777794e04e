"""The episode sink: one writer thread owns the ``EpisodeWriter``; capture never waits on disk.

Everything the orchestrator records goes through one FIFO to the writer thread, which
writes all records in order: a frame the camera sent as JPEG is stored as those bytes
(MJPEG pass-through), any other frame is JPEG-encoded here. Records travel in batches: a batch
is queued with each frame, event or calibration, or once ``state_batch`` state samples
are waiting — so the writer thread wakes about once per frame rather than once per
100 Hz tick (each wake-up costs CPU), and the order in the log is unchanged. Frames are
bounded: at most ``max_pending_frames`` may wait. When that bound is reached a real-time
recorder **drops** the new frame, counts it and logs a ``frame_dropped`` event; a
virtual-time recorder (the simulated lab) waits instead, since its time stands still
meanwhile and nothing can be missed. State samples and events are never dropped.

A write error (full disk: ``OSError``) stops the writer thread; :attr:`EpisodeSink.error`
holds it and the orchestrator stops the episode.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from visclab.collection.camera import CapturedFrame
from visclab.episode_log.codec import jpeg_size
from visclab.formats.log_schema import (
    EVENT_FRAME_DROPPED,
    CameraFrame,
    EpisodeEvent,
    RobotStateSample,
)

_STOP = object()


@dataclass(frozen=True, slots=True)
class _Calibration:
    time_ns: int
    width: int
    height: int
    k: np.ndarray
    camera: str | None = None


@dataclass(frozen=True, slots=True)
class _CameraPose:
    time_ns: int
    position_m: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]
    camera: str | None = None


def camera_detail(camera: str | None, detail: str) -> str:
    """An event's detail about camera ``camera``: as it is for the primary camera (None),
    ``camera <name>: …`` for a further one (QA counts each camera's drops by it)."""
    return detail if camera is None else f"camera {camera}: {detail}"


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    ok, encoded = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError(f"OpenCV could not JPEG-encode an image of shape {image.shape}")
    return encoded.tobytes()


class EpisodeSink:
    """Args:
    writer: an open ``EpisodeWriter``; the sink's thread is its only user from here on.
    jpeg_quality: 1-100.
    max_pending_frames: frames allowed in the queue before new ones drop (or wait).
    drop_when_full: True for real-time recording, False for virtual time.
    state_batch: state samples held back at most before they are queued.
    tap: called on the writer thread with each frame (as written: its JPEG), state
        sample and event once it is in the log (the live estimate reads them); it must
        not block, and one that raises is dropped (the recording goes on).
    camera_jpeg_quality: a further camera's own quality by name (``jpeg_quality`` is
        the primary camera's).
    """

    def __init__(
        self,
        writer: Any,
        *,
        jpeg_quality: int = 90,
        max_pending_frames: int = 16,
        drop_when_full: bool = True,
        state_batch: int = 10,
        tap: Callable[[Any], None] | None = None,
        camera_jpeg_quality: dict[str, int] | None = None,
    ) -> None:
        self._writer = writer
        self._camera_quality = dict(camera_jpeg_quality or {})
        self._tap = tap
        self._quality = jpeg_quality
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._frame_slots = threading.BoundedSemaphore(max_pending_frames)
        self._max_pending = max_pending_frames
        self._drop_when_full = drop_when_full
        self._state_batch = state_batch
        self._batch: list[Any] = []  # state samples only: anything else is sent at once
        self._thread = threading.Thread(target=self._run, name="episode-writer", daemon=True)
        self.error: BaseException | None = None
        self.frames_submitted = 0
        self.frames_written = 0
        self.frames_dropped = 0
        self.frames_dropped_by_camera: dict[str | None, int] = {}
        """Frames dropped per camera name (None: the primary camera)."""
        self.states_written = 0
        self.bytes_written = 0
        self._closed = False
        self._thread.start()

    # -- producer side (orchestrator thread) ------------------------------------------------

    def frame(self, frame: CapturedFrame) -> bool:
        """Queue a frame; False when it was dropped (full queue) or the writer failed."""
        if self.error is not None:
            return False
        self.frames_submitted += 1
        if not self._frame_slots.acquire(blocking=not self._drop_when_full):
            self.frames_dropped += 1
            self.frames_dropped_by_camera[frame.camera] = (
                self.frames_dropped_by_camera.get(frame.camera, 0) + 1
            )
            self.event(
                EpisodeEvent(
                    frame.capture_time_ns,
                    EVENT_FRAME_DROPPED,
                    camera_detail(
                        frame.camera,
                        f"frame {frame.frame_index} dropped: {self._max_pending} frames "
                        "already waiting for the encoder",
                    ),
                )
            )
            return False
        self._send(frame)
        return True

    def state(self, sample: RobotStateSample) -> None:
        self._batch.append(sample)
        if len(self._batch) >= self._state_batch:
            self._send()

    def event(self, event: EpisodeEvent) -> None:
        self._send(event)

    def calibration(
        self, time_ns: int, width: int, height: int, k: np.ndarray, camera: str | None = None
    ) -> None:
        self._send(_Calibration(time_ns, width, height, np.asarray(k, dtype=float), camera))

    def camera_pose(
        self,
        time_ns: int,
        position_m: tuple[float, float, float],
        orientation_xyzw: tuple[float, float, float, float],
        camera: str | None = None,
    ) -> None:
        self._send(_CameraPose(time_ns, position_m, orientation_xyzw, camera))

    def _send(self, record: Any = None) -> None:
        """Queue the waiting batch, with ``record`` last."""
        if record is not None:
            self._batch.append(record)
        if self._batch:
            self._queue.put(self._batch)
            self._batch = []

    @property
    def pending_frames(self) -> int:
        return self.frames_submitted - self.frames_dropped - self.frames_written

    def close(
        self,
        *,
        status: str = "complete",
        timeout_s: float = 60.0,
        before_finish: Callable[[Path], tuple[str, dict[str, str]] | None] | None = None,
    ) -> Path:
        """Write everything still queued, then finalise the log (rename ``.partial``).

        ``before_finish`` (complete episodes only) reads the flushed ``.partial`` file and
        returns a metadata record to add before the footer (the QA at close), or None.

        Raises:
            OSError (or the writer's error): writing or finalising failed; the
                ``.partial`` file holds whatever reached the disk.
        """
        if not self._closed:
            self._closed = True
            self._send()
            self._queue.put(_STOP)
            self._thread.join(timeout_s)
        if self.error is not None:
            raise self.error
        if before_finish is not None and status == "complete":
            self._writer.flush()
            try:
                extra = before_finish(self._writer.partial_path)
            except Exception:  # a QA bug must not cost the recording; `visclab qa` reruns it
                extra = None
            if extra is not None:
                self._writer.add_metadata(*extra)
        return self._writer.close(status=status)

    # -- consumer side (writer thread) ------------------------------------------------------

    def _run(self) -> None:
        while True:
            batch = self._queue.get()
            if batch is _STOP:
                return
            for record in batch:
                if self.error is not None:
                    if isinstance(record, CapturedFrame):
                        self._frame_slots.release()
                    continue
                try:
                    self._write(record)
                except BaseException as error:  # handed to the orchestrator via .error
                    self.error = error

    def _write(self, item: Any) -> None:
        if isinstance(item, CapturedFrame):
            try:
                if item.jpeg is not None:
                    jpeg = item.jpeg
                    width, height = jpeg_size(jpeg)
                else:
                    image = item.pixels()
                    height, width = image.shape[:2]
                    quality = self._camera_quality.get(item.camera or "", self._quality)
                    jpeg = encode_jpeg(image, quality)
                written = CameraFrame(
                    jpeg,
                    item.capture_time_ns,
                    item.frame_index,
                    width,
                    height,
                    item.timing,
                    item.camera,
                )
                self._writer.write_frame(written)
                if item.camera is None:  # the live estimate reads the primary camera
                    self._tell(written)
                if item.surface is not None:
                    x_m, height_m = item.surface
                    self._writer.write_fluid_surface(
                        item.capture_time_ns, item.frame_index, x_m, height_m
                    )
                if item.scene is not None:
                    self._writer.write_scene(item.capture_time_ns, item.frame_index, *item.scene)
                for depth in item.depth:
                    self._writer.write_depth(replace(depth, camera=item.camera))
                self.frames_written += 1
                self.bytes_written += len(jpeg)
            finally:
                self._frame_slots.release()
        elif isinstance(item, RobotStateSample):
            self._writer.write_state(item)
            self.states_written += 1
            self._tell(item)
        elif isinstance(item, EpisodeEvent):
            self._writer.write_event(item)
            self._tell(item)
        elif isinstance(item, _Calibration):
            self._writer.write_calibration(
                item.time_ns, item.width, item.height, item.k, camera=item.camera
            )
        elif isinstance(item, _CameraPose):
            self._writer.write_camera_pose(
                item.time_ns, item.position_m, item.orientation_xyzw, camera=item.camera
            )
        else:  # pragma: no cover - a programming error
            raise TypeError(f"cannot write {type(item).__name__}")

    def _tell(self, record: Any) -> None:
        if self._tap is None:
            return
        try:
            self._tap(record)
        except Exception:  # the live estimate must never cost the recording
            self._tap = None
