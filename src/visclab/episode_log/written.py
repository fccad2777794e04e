"""``WrittenLog``: the records an episode's writer has written so far, read like a log.

An ``EpisodeSink`` hands each record it has written (the frame's JPEG bytes as they went
into the log, state samples, events) to a tap; a ``WrittenLog`` keeps them and answers
the part of :class:`~visclab.episode_log.reader.EpisodeReader` that processing reads
(:func:`visclab.processing.from_logs.processed_clip_from_reader`), so the live estimate
processes the very frames ``predict`` later reads from the closed log, before it closes.

Frames are kept from ``keep_frames_from_ns`` on (a clip starts after the push), so a
long episode at full resolution does not hold every JPEG in memory; positions are then
counted from the first kept frame, which no clip precedes.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from visclab.episode_log.reader import DecodedFrame, decode_jpeg, reduce_flag
from visclab.formats.log_schema import (
    CameraFrame,
    EpisodeEvent,
    EpisodeMetadata,
    RobotStateArrays,
    RobotStateSample,
)


class WrittenLog:
    """Args:
    path: the log being written (named in messages only; never opened).
    metadata: the episode's metadata, as written at the log's start.
    """

    def __init__(self, path: Path, metadata: EpisodeMetadata) -> None:
        self.path = Path(path)
        self.metadata = metadata
        self.keep_frames_from_ns: int | None = None  # None: keep none yet
        self._frames: list[CameraFrame] = []
        self._states: list[RobotStateSample] = []
        self._events: list[EpisodeEvent] = []
        self._lock = threading.Lock()

    # -- the writer's side ------------------------------------------------------------------

    def add(self, record: object) -> None:
        """One record the writer has written (others, such as calibrations, are ignored)."""
        with self._lock:
            if isinstance(record, CameraFrame):
                start = self.keep_frames_from_ns
                if start is not None and record.capture_time_ns >= start:
                    self._frames.append(record)
            elif isinstance(record, RobotStateSample):
                self._states.append(record)
            elif isinstance(record, EpisodeEvent):
                self._events.append(record)

    def snapshot(self) -> WrittenLog:
        """What was written until now, fixed: later records do not change it."""
        copy = WrittenLog(self.path, self.metadata)
        with self._lock:
            copy._frames, copy._states = list(self._frames), list(self._states)
            copy._events = list(self._events)
        copy.keep_frames_from_ns = self.keep_frames_from_ns
        return copy

    # -- what processing reads (EpisodeReader's names) --------------------------------------

    def events(self) -> list[EpisodeEvent]:
        return sorted(self._events, key=lambda e: e.time_ns)

    def robot_state(self) -> RobotStateArrays:
        return RobotStateArrays.from_samples(self._states)

    @property
    def frame_count(self) -> int:
        return len(self._frames)

    def frame_times_ns(self) -> np.ndarray:
        return np.asarray([f.capture_time_ns for f in self._frames], dtype=np.int64)

    def frame_indices(self) -> np.ndarray:
        return np.asarray([f.frame_index for f in self._frames], dtype=np.int64)

    def jpeg_frames(self, start: int = 0, stop: int | None = None) -> Iterator[CameraFrame]:
        yield from self._frames[start:stop]

    def frames(
        self, start: int = 0, stop: int | None = None, reduce: int = 1
    ) -> Iterator[DecodedFrame]:
        reduce_flag(reduce)
        for frame in self._frames[start:stop]:
            image = decode_jpeg(frame.jpeg, reduce, f"{self.path}: frame {frame.frame_index}")
            yield DecodedFrame(frame.frame_index, frame.capture_time_ns, image)
