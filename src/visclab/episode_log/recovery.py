"""``recover``: rebuild a readable log from a truncated (crashed) one.

Every whole chunk before the cut is copied, in order, into a new chunked MCAP file with a
fresh summary and index, together with the metadata and attachments; a
``visclab.recovery`` metadata record says where it came from and what was lost. Chunks
are checked against their CRC: a damaged chunk is dropped (and reported), the ones after
it are still copied.

What is lost is what the writer still held in memory (at most one chunk, ≤ 0.5 s with the
default writer) plus any record the cut went through. When the cut went through a chunk
whose header reached the disk, that chunk's time span is reported exactly.
"""

from __future__ import annotations

import os
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from visclab.atomic_file import FileWriteError, as_write_error, check_writable, file_mode
from visclab.episode_log.errors import LogError, LogExistsError, NotEpisodeLogError
from visclab.episode_log.inputs import output_folder_problem
from visclab.episode_log.reader import EpisodeReader
from visclab.episode_log.scan import ScanState, scan_records
from visclab.formats.log_schema import METADATA_NAME, RECOVERY_METADATA_NAME

PARTIAL_SUFFIX = ".partial"


@dataclass
class RecoveryReport:
    """What ``recover`` kept and what it could not."""

    source: Path
    destination: Path
    was_truncated: bool
    messages_recovered: int
    messages_per_topic: dict[str, int]
    chunks_recovered: int
    first_time_ns: int | None  # log-time span of what was kept
    last_time_ns: int | None
    discarded_bytes: int  # bytes of the source after the last whole record
    stop_reason: str
    lost_span_ns: tuple[int, int] | None  # log-time span of a chunk the cut went through
    damaged_chunk_spans_ns: list[tuple[int, int]]  # chunks dropped for a failed CRC
    metadata_records: list[str] = field(default_factory=list)
    attachments: list[str] = field(default_factory=list)

    @property
    def lost_duration_s(self) -> float | None:
        if self.lost_span_ns is None:
            return None
        return (self.lost_span_ns[1] - self.lost_span_ns[0]) * 1e-9

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": str(self.source),
            "destination": str(self.destination),
            "was_truncated": self.was_truncated,
            "messages_recovered": self.messages_recovered,
            "messages_per_topic": self.messages_per_topic,
            "chunks_recovered": self.chunks_recovered,
            "first_time_ns": self.first_time_ns,
            "last_time_ns": self.last_time_ns,
            "discarded_bytes": self.discarded_bytes,
            "stop_reason": self.stop_reason,
            "lost_span_ns": list(self.lost_span_ns) if self.lost_span_ns else None,
            "damaged_chunk_spans_ns": [list(span) for span in self.damaged_chunk_spans_ns],
            "metadata_records": self.metadata_records,
            "attachments": self.attachments,
        }


def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> RecoveryReport:
    """Copy every whole chunk of ``src`` into a new, finalised log at ``dst``.

    Works on complete files too (then nothing is lost and the copy is re-indexed).

    Args:
        src: the damaged log, e.g. ``episode.mcap.partial`` left by a crash.
        dst: where the repaired log goes; must not exist.

    Returns:
        A :class:`RecoveryReport`.

    Raises:
        LogExistsError: ``dst`` exists (it is never overwritten).
        NotMcapError: ``src`` is empty or not MCAP (nothing is written).
        NotEpisodeLogError: ``src`` is MCAP but not a visclab episode log (nothing is
            written: info, view and build-dataset would refuse the result).
        LogError: ``src`` is missing, ``dst`` equals ``src``, or nothing at all could be
            recovered (nothing is written).
    """
    src, dst = Path(src), Path(dst)
    _check_destination(src, dst)
    state = ScanState(src)
    records = scan_records(src, state, validate_crcs=True)
    first = next(records, None)  # raises NotMcapError before anything is created
    if first is None:
        raise LogError(
            f"{src} holds no whole record after its header ({state.stop_reason or 'empty'}); "
            "there is nothing to recover"
        )

    # A fresh name of its own (never ``dst.partial``: that may be the source itself).
    try:
        fd, temporary = tempfile.mkstemp(
            prefix=f".{dst.name}.", suffix=".recovering", dir=dst.parent
        )
    except OSError as error:
        raise LogError(f"cannot write the repaired log: {as_write_error(dst, error)}") from None
    partial = Path(temporary)
    os.fchmod(fd, file_mode())  # mkstemp makes 0600; a log is an ordinary file
    try:
        with os.fdopen(fd, "wb") as stream:
            writer = Writer(stream, chunk_size=1024 * 1024, compression=CompressionType.NONE)
            writer.start(profile="visclab", library="visclab recover")
            copied = _Copy(writer)
            for record in _chain(first, records):
                copied.add(record)
            if METADATA_NAME not in copied.metadata_names:
                raise NotEpisodeLogError(
                    f"{src} is not a visclab episode log (no '{METADATA_NAME}' metadata "
                    "record): recover repairs only logs written by visclab; nothing was written"
                )
            if not copied.per_topic:
                raise LogError(
                    f"{src} holds no whole message chunk ({state.stop_reason or 'no data'}); "
                    "there is nothing to recover"
                )
            if state.truncated or state.bad_chunk_spans_ns:
                writer.add_metadata(RECOVERY_METADATA_NAME, _what_was_lost(src, state, copied))
            writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
    except OSError as error:  # a full or read-only disk while writing
        partial.unlink(missing_ok=True)
        raise LogError(f"recover stopped: {as_write_error(partial, error)}") from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    _check_readable(partial, src)
    if dst.exists():
        raise LogExistsError(f"{dst} appeared during recovery; the result is kept in {partial}")
    os.replace(partial, dst)
    return RecoveryReport(
        source=src,
        destination=dst,
        was_truncated=state.truncated,
        messages_recovered=sum(copied.per_topic.values()),
        messages_per_topic=dict(sorted(copied.per_topic.items())),
        chunks_recovered=state.chunks,
        first_time_ns=copied.first_ns,
        last_time_ns=copied.last_ns,
        discarded_bytes=state.discarded_bytes,
        stop_reason=state.stop_reason,
        lost_span_ns=state.cut_chunk_span_ns,
        damaged_chunk_spans_ns=list(state.bad_chunk_spans_ns),
        metadata_records=copied.metadata_names,
        attachments=copied.attachment_names,
    )


def _check_destination(src: Path, dst: Path) -> None:
    """Refuse, before anything is read, a destination that exists, is the source, or
    cannot be written (one message, no work lost)."""
    if dst.exists():
        raise LogExistsError(f"{dst} already exists; recover never overwrites — choose another -o")
    try:
        same = src.resolve() == dst.resolve()
    except (OSError, RuntimeError):  # RuntimeError: a symlink loop (Python 3.11)
        raise LogError(
            f"{src} or {dst} is a symlink loop; give the path of the log file itself"
        ) from None
    if same:
        raise LogError("the repaired log must go to a new file: give -o a different path")
    problem = output_folder_problem(dst.parent)
    if problem is not None:
        raise LogError(f"{problem}; give -o a path inside an existing folder")
    try:
        check_writable(dst.parent)
    except FileWriteError as error:
        raise LogError(f"cannot write the repaired log: {error}") from None


class _Copy:
    """The records copied into the repaired log, with what they held: schemas and
    channels renumbered, messages counted per topic, their time span, metadata and
    attachments by name."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.topics: dict[int, str] = {}
        self.per_topic: Counter[str] = Counter()
        self.metadata_names: list[str] = []
        self.attachment_names: list[str] = []
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def add(self, record: object) -> None:
        writer = self.writer
        if isinstance(record, Schema | Channel) and _seen(
            record, self.schema_ids, self.channel_ids
        ):
            return  # the summary section repeats schemas and channels
        if isinstance(record, Schema):
            self.schema_ids[record.id] = writer.register_schema(
                record.name, record.encoding, record.data
            )
        elif isinstance(record, Channel):
            self.channel_ids[record.id] = writer.register_channel(
                record.topic,
                record.message_encoding,
                self.schema_ids.get(record.schema_id, 0),
                dict(record.metadata),
            )
            self.topics[record.id] = record.topic
        elif isinstance(record, Message):
            self._add_message(record)
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
            self.metadata_names.append(record.name)
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
            self.attachment_names.append(record.name)

    def _add_message(self, record: Message) -> None:
        if record.channel_id not in self.channel_ids:  # its channel record is damaged
            return
        self.writer.add_message(
            self.channel_ids[record.channel_id],
            log_time=record.log_time,
            data=record.data,
            publish_time=record.publish_time,
            sequence=record.sequence,
        )
        self.per_topic[self.topics[record.channel_id]] += 1
        first, last = self.first_ns, self.last_ns
        self.first_ns = record.log_time if first is None else min(first, record.log_time)
        self.last_ns = record.log_time if last is None else max(last, record.log_time)


def _what_was_lost(src: Path, state: ScanState, copied: _Copy) -> dict[str, str]:
    """The recovery metadata record: where the scan stopped and what it could not keep."""
    lost = state.cut_chunk_span_ns
    return {
        "source": str(src),
        "stop_reason": state.stop_reason or "no footer",
        "discarded_bytes": str(state.discarded_bytes),
        "last_log_time_ns": str(copied.last_ns if copied.last_ns is not None else ""),
        "lost_span_ns": f"{lost[0]}-{lost[1]}" if lost else "unknown",
        "damaged_chunks_ns": ",".join(f"{a}-{b}" for a, b in state.bad_chunk_spans_ns),
    }


def _check_readable(partial: Path, src: Path) -> None:
    """What recover writes must open as an episode log: a damaged episode metadata record
    (a flipped byte in its format version, say) copied as it is would not. Then nothing is
    written."""
    try:
        EpisodeReader(partial)
    except LogError as error:
        partial.unlink(missing_ok=True)
        message = str(error).replace(str(partial), str(src))
        raise LogError(
            f"{src} cannot be repaired into a readable log ({message}); nothing was written"
        ) from None


def _seen(
    record: Schema | Channel, schema_ids: dict[int, int], channel_ids: dict[int, int]
) -> bool:
    return record.id in (schema_ids if isinstance(record, Schema) else channel_ids)


def _chain(first: Any, rest: Any) -> Any:
    yield first
    yield from rest
