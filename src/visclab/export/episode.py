"""One episode as the export sees it: its frame slots on the nominal grid, the robot
state at each slot, and its labels, all read through :class:`EpisodeReader`.

Frames go on the grid ``k / fps`` from the episode's first logged frame, slot ``k``
holding the camera's frame ``first + k``. A frame the camera dropped leaves its slot to
the frame before it (shown again, with that frame's index and capture time in the
``observation.camera_*`` columns), so the video and the tables keep one row a slot.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from visclab.episode_log import EpisodeReader
from visclab.episode_log.errors import LogError
from visclab.export.errors import ExportError
from visclab.export.resample import ResampleQuality, resample, state_matrix
from visclab.export.sources import EpisodeSource
from visclab.formats.log_schema import PHASE_EVENTS

HASH_BLOCK_BYTES = 1 << 20


@dataclass
class EpisodeData:
    """The rows of one episode (``L`` frame slots)."""

    source: EpisodeSource
    camera_index: np.ndarray  # (L,) int64 the camera's own frame index at each slot
    capture_time_s: np.ndarray  # (L,) float64 measured, from the first frame
    positions: np.ndarray  # (L,) int64 logged position of each slot's frame
    state: np.ndarray  # (L, 21) float64
    quality: ResampleQuality
    start_time_ns: int
    event_times_s: dict[str, float]
    largest_timestamp_offset_s: float
    repeated_slots: int

    def __len__(self) -> int:
        return int(self.camera_index.shape[0])


def read_episode(source: EpisodeSource, fps: int) -> EpisodeData:
    """The slots, state and timing of ``source`` on the grid of ``fps``.

    Raises:
        ExportError: the log is damaged, has no frames or no robot state, or its frame
            indices go backwards.
    """
    try:
        reader = EpisodeReader(source.path)
        indices = reader.frame_indices()
        times = reader.frame_times_ns()
        state = reader.robot_state()
        events = reader.events()
    except LogError as error:
        raise ExportError(f"episode {source.name}: {error}") from None
    if indices.size == 0:
        raise ExportError(f"episode {source.name}: {source.path} holds no camera frames")
    if len(state) == 0:
        raise ExportError(f"episode {source.name}: {source.path} holds no robot state")
    relative = indices - indices[0]
    if np.any(np.diff(relative) <= 0):
        raise ExportError(
            f"episode {source.name}: the camera's frame indices in {source.path} do not "
            "increase; the log is damaged or was edited"
        )
    slots = np.arange(int(relative[-1]) + 1)
    positions = np.searchsorted(relative, slots, side="right") - 1
    capture_ns = times[positions]
    capture_s = (capture_ns - times[0]).astype(np.float64) * 1e-9
    real = np.isin(slots, relative)
    offsets = np.abs(capture_s[real] - slots[real] / fps)
    values, quality = resample(state.time_ns, state_matrix(state), capture_ns)
    event_times = {}
    for event in events:
        if event.name in PHASE_EVENTS and event.name not in event_times:
            event_times[event.name] = (event.time_ns - int(times[0])) * 1e-9
    return EpisodeData(
        source=source,
        camera_index=indices[positions].astype(np.int64),
        capture_time_s=capture_s,
        positions=positions.astype(np.int64),
        state=values,
        quality=quality,
        start_time_ns=int(times[0]),
        event_times_s=event_times,
        largest_timestamp_offset_s=float(offsets.max(initial=0.0)),
        repeated_slots=int((~real).sum()),
    )


def slot_images(episode: EpisodeData) -> Iterator[np.ndarray]:
    """Each slot's image, RGB uint8 (H, W, 3), in slot order (a repeated slot gets the
    same array again).

    Raises:
        ExportError: a frame cannot be read or decoded (damaged log).
    """
    try:
        frames = EpisodeReader(episode.source.path).frames()
        position, image = -1, None
        for wanted in episode.positions:
            while position < wanted:
                frame = next(frames)
                position += 1
                image = np.ascontiguousarray(frame.image[..., ::-1])
            assert image is not None
            yield image
    except (LogError, StopIteration) as error:
        raise ExportError(f"episode {episode.source.name}: {error or 'frames missing'}") from None


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        while block := stream.read(HASH_BLOCK_BYTES):
            digest.update(block)
    return digest.hexdigest()


def log10(value: float) -> float:
    return math.log10(value) if value > 0 else float("nan")
