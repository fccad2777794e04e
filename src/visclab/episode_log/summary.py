"""``inspect_log`` and ``EpisodeSummary``: what a log holds, how healthy it is.

The summary is computed from one sequential pass over the file (``scan.py``), so it also
works on a truncated log (``truncated=True``). It parses no image: camera counts, gaps and
drops come from each message's ``sequence`` (frame index) and ``publish_time`` (capture
time); only event messages are decoded.

Dropped frames: for each pair of consecutive frames (by capture time) the number missing
is the larger of the frame-index gap (``index[i+1] - index[i] - 1``) and the time gap
(``round(dt / period) - 1`` when ``dt > 1.5 periods``), so a drop seen both ways is counted
once. The period is ``1 / camera_fps`` from the metadata when the recorder stored it;
otherwise elapsed time over elapsed frame indices (or, when indices do not increase, the
median frame interval).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from google.protobuf.message import DecodeError
from mcap.records import Message, Metadata

from visclab.episode_log import codec
from visclab.episode_log.errors import (
    CorruptLogError,
    NotEpisodeLogError,
    TruncatedLogError,
    UnsupportedVersionError,
)
from visclab.episode_log.scan import ScanState, scan_records
from visclab.fluids import FLUID_CLASSES
from visclab.formats.log_schema import (
    CLOSE_METADATA_NAME,
    EVENT_FRAME_DROPPED,
    EVENT_RECORD_END,
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    QA_METADATA_NAME,
    RECOVERY_METADATA_NAME,
    REQUIRED_TOPICS,
    TOPIC_CAMERA,
    TOPIC_EVENTS,
    TOPIC_JOINT_STATES,
    EpisodeEvent,
    EpisodeMetadata,
    MetadataValueError,
    camera_topics,
)

SUPPORTED_LOG_FORMAT_VERSIONS = frozenset({1, 2, LOG_FORMAT_VERSION})
"""Format 1 logs lack ``/camera/timing`` and read as before."""
DROP_FACTOR = 1.5


@dataclass(frozen=True)
class TopicStats:
    """Per-topic counts and timing (times are message publish times = sample times)."""

    count: int
    rate_hz: float
    largest_gap_s: float
    first_time_ns: int | None
    last_time_ns: int | None


@dataclass(frozen=True)
class FrameGap:
    """Frames missing between two consecutive logged frames."""

    after_index: int
    before_index: int
    missing: int
    gap_s: float


@dataclass(frozen=True)
class CameraSummary:
    """One camera's frames in a log."""

    topic: str
    frames: int
    fps: float
    dropped_frames: int
    largest_gap_s: float
    depth_images: int = 0
    """Depth images on the camera's depth topic (0: it records no depth)."""


@dataclass
class EpisodeSummary:
    """One log at a glance; :meth:`to_dict` is the ``visclab info --json`` object."""

    path: str
    metadata: EpisodeMetadata
    truncated: bool
    status: str | None  # "complete" / "aborted" from the close record; None if absent
    recovered: bool
    file_bytes: int
    start_time_ns: int | None
    end_time_ns: int | None
    frames: int
    fps: float
    dropped_frames: int
    frame_gaps: list[FrameGap]
    dropped_frame_events: int
    state_samples: int
    state_rate_hz: float
    topics: dict[str, TopicStats]
    events: list[EpisodeEvent]
    missing_topics: list[str]
    warnings: list[str] = field(default_factory=list)
    damaged_chunks: int = 0
    """Chunks whose CRC does not match their content (every chunk's CRC is checked)."""
    qa_record: dict[str, str] | None = None
    """The ``visclab.episode.qa`` metadata as stored (``visclab.qa.QaReport`` reads it)."""
    cameras: dict[str, CameraSummary] = field(default_factory=dict)
    """Every camera of the episode by name, the primary first (its figures are also
    :attr:`frames`, :attr:`fps` and :attr:`dropped_frames`)."""

    @property
    def episode_id(self) -> str:
        return self.metadata.episode_id

    @property
    def sample(self) -> str:
        return self.metadata.sample

    @property
    def duration_s(self) -> float:
        if self.start_time_ns is None or self.end_time_ns is None:
            return 0.0
        return (self.end_time_ns - self.start_time_ns) * 1e-9

    @property
    def largest_frame_gap_s(self) -> float:
        stats = self.topics.get(TOPIC_CAMERA)
        return stats.largest_gap_s if stats else 0.0

    @property
    def largest_state_gap_s(self) -> float:
        stats = self.topics.get(TOPIC_JOINT_STATES)
        return stats.largest_gap_s if stats else 0.0

    @property
    def labels(self) -> dict[str, Any]:
        m = self.metadata
        return {
            "fluid_class": m.fluid_class,
            "viscosity_cp": m.viscosity_cp,
            "viscosity_provenance": m.viscosity_provenance,
            "density_kg_m3": m.density_kg_m3,
            "concentration_percent": m.concentration_percent,
            "concentration_basis": m.concentration_basis,
            "temperature_c": m.temperature_c,
        }

    def event_time_s(self, event: EpisodeEvent) -> float:
        """An event's time in seconds from the start of the log."""
        start = self.start_time_ns if self.start_time_ns is not None else event.time_ns
        return (event.time_ns - start) * 1e-9

    def to_dict(self) -> dict[str, Any]:
        m = self.metadata
        return {
            "path": self.path,
            "episode_id": m.episode_id,
            "session_id": m.session_id,
            "sample": m.sample,
            "repetition": m.repetition,
            "labels": self.labels,
            "frames": self.frames,
            "fps": round(self.fps, 4),
            "dropped_frames": self.dropped_frames,
            "frame_gaps": [asdict(g) for g in self.frame_gaps],
            "dropped_frame_events": self.dropped_frame_events,
            "duration_s": round(self.duration_s, 6),
            "start_time_ns": self.start_time_ns,
            "end_time_ns": self.end_time_ns,
            "state_samples": self.state_samples,
            "state_rate_hz": round(self.state_rate_hz, 4),
            "largest_frame_gap_s": round(self.largest_frame_gap_s, 6),
            "largest_state_gap_s": round(self.largest_state_gap_s, 6),
            "truncated": self.truncated,
            "status": self.status,
            "recovered": self.recovered,
            "file_bytes": self.file_bytes,
            "events": [
                {
                    "name": e.name,
                    "time_s": round(self.event_time_s(e), 6),
                    "time_ns": e.time_ns,
                    "detail": e.detail,
                }
                for e in self.events
            ],
            "topics": {t: asdict(s) for t, s in self.topics.items()},
            "missing_topics": self.missing_topics,
            "warnings": self.warnings,
            "crc_checked": True,
            "damaged_chunks": self.damaged_chunks,
            "metadata": m.to_record(),
            "cameras": {name: asdict(c) for name, c in self.cameras.items()},
        }


def parse_metadata(path: str | os.PathLike[str], record: dict[str, str] | None) -> EpisodeMetadata:
    """``visclab.episode`` record -> metadata, checking it is there and of a known version.

    The one parser of that record: info, the reader (processing) and QA all use it.

    Raises:
        NotEpisodeLogError: no ``visclab.episode`` record (an MCAP file, but not ours).
        UnsupportedVersionError: a ``log_format_version`` this visclab does not read.
        CorruptLogError: a number in it is not finite or out of range (edited, damaged).
    """
    if record is None:
        raise NotEpisodeLogError(
            f"{path} is an MCAP file but not a visclab episode log (no '{METADATA_NAME}' "
            "metadata record); record episodes with `visclab record`"
        )
    try:
        version = int(record.get("log_format_version", "0"))
    except ValueError:
        version = -1
    if version not in SUPPORTED_LOG_FORMAT_VERSIONS:
        known = ", ".join(str(v) for v in sorted(SUPPORTED_LOG_FORMAT_VERSIONS))
        raise UnsupportedVersionError(
            f"{path} has log_format_version {record.get('log_format_version')!r}; this "
            f"visclab reads version(s) {known} — use the visclab release that wrote it"
        )
    try:
        return EpisodeMetadata.from_record(record)
    except MetadataValueError as error:
        raise CorruptLogError(
            f"{path}: its '{METADATA_NAME}' metadata record says {error}: visclab never "
            "writes that, so the log was edited or is damaged; use the original log or record "
            "the episode again"
        ) from None
    except (TypeError, ValueError) as error:
        raise NotEpisodeLogError(
            f"{path}: the '{METADATA_NAME}' metadata record is malformed ({error}); "
            "the file was not written by visclab's EpisodeWriter"
        ) from error


def scanned_metadata(
    path: str | os.PathLike[str], state: ScanState, records: dict[str, dict[str, str]]
) -> EpisodeMetadata:
    """The episode metadata found by a scan (``records``: metadata records by name).

    A file cut (or damaged) before that record is truncated, not a foreign MCAP file.

    Raises:
        TruncatedLogError: the scan stopped early and found no ``visclab.episode`` record.
        LogError: as :func:`parse_metadata`.
    """
    if state.truncated and METADATA_NAME not in records:
        raise TruncatedLogError(
            f"{path} is truncated before its '{METADATA_NAME}' metadata record "
            f"({state.stop_reason or 'no footer'}); it holds nothing usable"
        )
    return parse_metadata(path, records.get(METADATA_NAME))


MAX_VISCOSITY_CP = 1e7
"""Above any lab fluid (pitch is ~1e11 cP, but no bottle of it sloshes)."""


def label_problem(metadata: EpisodeMetadata) -> str | None:
    """Why the log's label cannot go into a dataset (None when it can): the viscosity must
    be a finite number in (0, 1e7] cP and the fluid class one of the catalog's (or
    ``glycerol``)."""
    viscosity = metadata.viscosity_cp
    try:
        value = float(viscosity)
    except (TypeError, ValueError):
        return f"label viscosity_cp {viscosity!r} is not a number"
    if not math.isfinite(value) or not 0 < value <= MAX_VISCOSITY_CP:
        return (
            f"label viscosity_cp {viscosity!r} is not a viscosity (a finite number in "
            f"(0, {MAX_VISCOSITY_CP:g}] cP)"
        )
    known = {*FLUID_CLASSES, "glycerol"}
    if metadata.fluid_class not in known:
        return (
            f"label fluid_class {metadata.fluid_class!r} is unknown (use one of "
            f"{', '.join(sorted(known))})"
        )
    return None


def largest_gap_s(times_ns: np.ndarray) -> float:
    if times_ns.size < 2:
        return 0.0
    return float(np.max(np.diff(np.sort(times_ns)))) * 1e-9


def rate_hz(times_ns: np.ndarray) -> float:
    if times_ns.size < 2:
        return 0.0
    span_ns = int(times_ns.max()) - int(times_ns.min())
    return (times_ns.size - 1) / (span_ns * 1e-9) if span_ns > 0 else 0.0


def frame_gaps(
    indices: np.ndarray, times_ns: np.ndarray, nominal_fps: float | None = None
) -> list[FrameGap]:
    """Where frames are missing (see the module docstring for the rule)."""
    if indices.size < 2:
        return []
    order = np.argsort(times_ns, kind="stable")
    idx = indices[order].astype(np.int64)
    t = times_ns[order].astype(np.int64)
    dt_ns = np.diff(t)
    if nominal_fps and nominal_fps > 0:
        period_ns = 1e9 / nominal_fps
    elif np.all(np.diff(idx) > 0):
        # The camera numbers its frames: elapsed time over elapsed frames is the period,
        # unbiased by capture jitter (a median of intervals is not).
        period_ns = float(t[-1] - t[0]) / float(idx[-1] - idx[0])
    else:
        positive = dt_ns[dt_ns > 0]
        if positive.size == 0:
            return []
        period_ns = float(np.median(positive))
    if period_ns <= 0:
        return []
    index_missing = np.maximum(np.diff(idx) - 1, 0)
    time_missing = np.where(
        dt_ns > DROP_FACTOR * period_ns, np.rint(dt_ns / period_ns).astype(np.int64) - 1, 0
    )
    missing = np.maximum(index_missing, time_missing)
    return [
        FrameGap(int(idx[i]), int(idx[i + 1]), int(missing[i]), float(dt_ns[i]) * 1e-9)
        for i in np.flatnonzero(missing > 0)
    ]


def _nominal_fps(metadata: EpisodeMetadata) -> float | None:
    if metadata.camera_fps:
        return metadata.camera_fps
    try:
        return float(metadata.extra["camera_fps"])
    except (KeyError, ValueError):
        return None


def inspect_log(path: str | os.PathLike[str]) -> EpisodeSummary:
    """Summarise an episode log; works on truncated files (``truncated=True``).

    Args:
        path: an episode log (``.mcap``, or a ``.mcap.partial`` left by a crash).

    Raises:
        NotMcapError: empty file or not MCAP.
        NotEpisodeLogError: MCAP without visclab metadata.
        TruncatedLogError: only when the file is cut before its metadata record.
        UnsupportedVersionError: unknown ``log_format_version``.
        LogError: missing file.
    """
    path = Path(path)
    state = ScanState(path)
    scanned = _scan(path, state)
    times, sequences, metadata = scanned.times, scanned.sequences, scanned.metadata
    meta = scanned_metadata(path, state, metadata)
    topic_names = {c.topic for c in state.channels.values()}
    stats = _topic_stats(topic_names, times)
    all_times = [s for s in stats.values() if s.count]
    start = min((s.first_time_ns for s in all_times), default=None)  # type: ignore[type-var]
    end = max((s.last_time_ns for s in all_times), default=None)  # type: ignore[type-var]
    camera_seq = sequences.get(TOPIC_CAMERA, [])
    cam_t = np.asarray(times.get(TOPIC_CAMERA, []), dtype=np.int64)
    gaps = frame_gaps(np.asarray(camera_seq, dtype=np.int64), cam_t, _nominal_fps(meta))
    events = sorted(scanned.events, key=lambda e: e.time_ns)
    close = metadata.get(CLOSE_METADATA_NAME)
    missing = [t for t in REQUIRED_TOPICS if t not in topic_names]
    warnings = _warnings(path, state, scanned, meta, missing)
    joint = stats.get(TOPIC_JOINT_STATES)
    camera = stats.get(TOPIC_CAMERA)
    return EpisodeSummary(
        path=str(path),
        metadata=meta,
        truncated=state.truncated,
        status=close.get("status") if close else None,
        recovered=RECOVERY_METADATA_NAME in metadata,
        qa_record=metadata.get(QA_METADATA_NAME),
        file_bytes=state.file_bytes,
        start_time_ns=start,
        end_time_ns=end,
        frames=camera.count if camera else 0,
        fps=camera.rate_hz if camera else 0.0,
        dropped_frames=sum(g.missing for g in gaps),
        frame_gaps=gaps,
        dropped_frame_events=sum(1 for e in events if e.name == EVENT_FRAME_DROPPED),
        state_samples=joint.count if joint else 0,
        state_rate_hz=joint.rate_hz if joint else 0.0,
        topics=stats,
        events=events,
        missing_topics=missing,
        warnings=warnings,
        damaged_chunks=len(state.bad_chunk_spans_ns),
        cameras=_camera_summaries(meta, topic_names, times, sequences),
    )


@dataclass
class _Scanned:
    """What one pass over a log's records gathers."""

    times: dict[str, list[int]] = field(default_factory=dict)  # publish times by topic
    sequences: dict[str, list[int]] = field(default_factory=dict)  # every camera's color topic
    events: list[EpisodeEvent] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    bad_events: int = 0
    orphans: int = 0  # messages whose channel record is damaged


def _scan(path: Path, state: ScanState) -> _Scanned:
    scanned = _Scanned()
    topic_of: dict[int, str] = {}
    for record in scan_records(path, state, validate_crcs=True):
        if isinstance(record, Message):
            topic = topic_of.get(record.channel_id)
            if topic is None:
                channel = state.channels.get(record.channel_id)
                if channel is None:  # its channel record is damaged: the message is unusable
                    scanned.orphans += 1
                    continue
                topic = topic_of[record.channel_id] = channel.topic
            scanned.times.setdefault(topic, []).append(record.publish_time)
            if topic.startswith("/camera/") and topic.endswith("/color"):
                scanned.sequences.setdefault(topic, []).append(record.sequence)
            elif topic == TOPIC_EVENTS:
                try:
                    scanned.events.append(codec.decode_event(record.data))
                except DecodeError:
                    scanned.bad_events += 1
        elif isinstance(record, Metadata):
            scanned.metadata.setdefault(record.name, dict(record.metadata))
    return scanned


def _topic_stats(topic_names: set[str], times: dict[str, list[int]]) -> dict[str, TopicStats]:
    stats: dict[str, TopicStats] = {}
    for topic in sorted(topic_names):
        arr = np.asarray(times.get(topic, []), dtype=np.int64)
        stats[topic] = TopicStats(
            count=int(arr.size),
            rate_hz=rate_hz(arr),
            largest_gap_s=largest_gap_s(arr),
            first_time_ns=int(arr.min()) if arr.size else None,
            last_time_ns=int(arr.max()) if arr.size else None,
        )
    return stats


def _camera_summaries(
    meta: EpisodeMetadata,
    topic_names: set[str],
    times: dict[str, list[int]],
    sequences: dict[str, list[int]],
) -> dict[str, CameraSummary]:
    """Each camera's frames, rate and drops, the primary first."""
    cameras: dict[str, CameraSummary] = {}
    for position, name in enumerate(meta.camera_names()):
        topics = camera_topics(name, primary=position == 0)
        if topics.color not in topic_names:
            continue
        t = np.asarray(times.get(topics.color, []), dtype=np.int64)
        fps = _nominal_fps(meta) if position == 0 else meta.camera_fps_of(name)
        missing_frames = frame_gaps(np.asarray(sequences.get(topics.color, [])), t, fps)
        cameras[name] = CameraSummary(
            topic=topics.color,
            frames=int(t.size),
            fps=rate_hz(t),
            dropped_frames=sum(g.missing for g in missing_frames),
            largest_gap_s=largest_gap_s(t),
            depth_images=len(times.get(topics.depth, [])),
        )
    return cameras


def _warnings(
    path: Path, state: ScanState, scanned: _Scanned, meta: EpisodeMetadata, missing: list[str]
) -> list[str]:
    """What a reader of the summary should know: damage, missing topics, an unfinished
    recording, a label build-dataset cannot use."""
    warnings: list[str] = []
    repair = f"repair with `visclab recover {path} -o FIXED.mcap`"
    if state.truncated:
        warnings.append(f"truncated: {state.stop_reason or 'no footer'}; {repair}")
    if missing:
        warnings.append(f"missing required topic(s): {', '.join(missing)}")
    if state.bad_chunk_spans_ns:
        warnings.append(f"{len(state.bad_chunk_spans_ns)} damaged chunk(s) skipped; {repair}")
    if scanned.bad_events:
        warnings.append(f"{scanned.bad_events} event message(s) could not be decoded")
    if scanned.orphans:
        warnings.append(
            f"{scanned.orphans} message(s) name a channel the file does not define (damaged)"
        )
    if not state.truncated and not any(e.name == EVENT_RECORD_END for e in scanned.events):
        warnings.append("no record_end event (the recording did not finish normally)")
    close = scanned.metadata.get(CLOSE_METADATA_NAME)
    if close is not None and close.get("status") not in (None, "complete"):
        warnings.append(f"writer closed the log with status {close.get('status')!r}")
    camera_seq = scanned.sequences.get(TOPIC_CAMERA, [])
    if camera_seq and np.any(np.diff(np.asarray(camera_seq)) <= 0):
        warnings.append("camera frame indices are not strictly increasing")
    bad_label = label_problem(meta)
    if bad_label is not None:
        warnings.append(f"{bad_label}: build-dataset leaves this log out")
    return warnings
