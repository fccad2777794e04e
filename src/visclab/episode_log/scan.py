"""Sequential scan of an MCAP file that survives truncation (the stream-reader path).

``inspect_log`` and ``recover`` use it: it yields every record of every whole chunk up to
the point where the file was cut, and afterwards says where and how the file ended.
The normal, seeking read path (summary + indexes) is in ``reader.py``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from visclab.episode_log.errors import LogError, NotMcapError

MCAP_MAGIC = b"\x89MCAP0\r\n"

Record = Schema | Channel | Message | Metadata | Attachment


@dataclass
class ScanState:
    """How the scanned file ended; filled in while :func:`scan_records` runs."""

    path: Path
    file_bytes: int = 0
    good_bytes: int = 0  # the file up to the end of the last whole record
    chunks: int = 0
    footer_seen: bool = False
    stop_reason: str = ""  # empty for a complete file
    bad_chunk_spans_ns: list[tuple[int, int]] = field(default_factory=list)  # failed CRC
    cut_chunk_span_ns: tuple[int, int] | None = None  # the chunk the cut went through
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)

    @property
    def truncated(self) -> bool:
        return not self.footer_seen

    @property
    def discarded_bytes(self) -> int:
        return self.file_bytes - self.good_bytes


def check_magic(path: Path) -> int:
    """Check ``path`` is a non-empty file starting with the MCAP magic; return its size.

    Raises:
        LogError: the file does not exist or is not a file.
        NotMcapError: empty, or not MCAP.
    """
    if not path.exists():
        if path.is_symlink():
            raise LogError(
                f"{path} is a symlink that leads nowhere (a loop or a missing target); give "
                "the path of the log file itself"
            )
        raise LogError(f"{path} does not exist; check the path")
    if not path.is_file():
        raise LogError(f"{path} is not a file; give the path of an episode log (.mcap)")
    size = path.stat().st_size
    if size == 0:
        raise NotMcapError(f"{path} is empty (0 bytes); it is not an episode log")
    with open(path, "rb") as f:
        head = f.read(MAGIC_SIZE)
    if head != MCAP_MAGIC:
        raise NotMcapError(
            f"{path} is not an MCAP file (it does not start with the MCAP magic bytes); "
            "give the path of an episode log written by visclab"
        )
    return size


def ends_with_magic(path: Path) -> bool:
    """True when the file ends with the closing MCAP magic (it was finalised)."""
    size = path.stat().st_size
    if size < 2 * MAGIC_SIZE:
        return False
    with open(path, "rb") as f:
        f.seek(size - MAGIC_SIZE)
        return f.read(MAGIC_SIZE) == MCAP_MAGIC


def _why(error: Exception) -> str:
    if isinstance(error, MemoryError):  # a damaged length asked for an absurd read
        return "its length field is damaged"
    return str(error) or type(error).__name__


def scan_records(
    path: str | os.PathLike[str], state: ScanState | None = None, *, validate_crcs: bool = False
) -> Iterator[Record]:
    """Yield schema, channel, message, metadata and attachment records in file order.

    Stops quietly where a truncated file is cut; skips a whole chunk whose content is
    damaged (with ``validate_crcs``: whose CRC fails). ``state`` tells afterwards whether
    and where either happened.

    Raises:
        NotMcapError: the file is empty or not MCAP.
    """
    path = Path(path)
    state = state if state is not None else ScanState(path)
    state.file_bytes = check_magic(path)
    with open(path, "rb") as f:
        # No record-size limit: a cut chunk then reads short and raises EndOfFile, which is
        # the truncation we want to report (memory stays bounded by the file size).
        reader = StreamReader(f, emit_chunks=True, record_size_limit=None)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                state.good_bytes = f.tell()
                return
            except Exception as error:  # EOF, struct, CRC or length errors
                at_end = f.tell() >= state.file_bytes
                state.stop_reason = (
                    "the file ends in the middle of a record"
                    if at_end or isinstance(error, EndOfFile)
                    else f"damaged record after byte {state.good_bytes}: {_why(error)}"
                )
                state.cut_chunk_span_ns = _chunk_span_at(f, state.good_bytes)
                return
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=validate_crcs)
                except (McapError, ValueError, struct.error):
                    # The chunk record is whole (its length was right) but its content is
                    # damaged: skip it and carry on with the next one.
                    state.bad_chunk_spans_ns.append(
                        (record.message_start_time, record.message_end_time)
                    )
                    state.good_bytes = f.tell()
                    continue
                state.chunks += 1
                state.good_bytes = f.tell()
                for item in inner:
                    yield from _track(item, state)
                continue
            state.good_bytes = f.tell()
            if isinstance(record, Footer):
                state.footer_seen = True
                continue
            yield from _track(record, state)


def _chunk_span_at(f: IO[bytes], offset: int) -> tuple[int, int] | None:
    """The (start, end) log times of a chunk record starting at ``offset``, if its fixed
    header made it to disk: the time span a cut through that chunk lost."""
    f.seek(offset)
    head = f.read(1 + 8 + 16)
    if len(head) < 25 or head[0] != Opcode.CHUNK:
        return None
    start_ns, end_ns = struct.unpack_from("<QQ", head, 9)
    return int(start_ns), int(end_ns)


def _track(record: object, state: ScanState) -> Iterator[Record]:
    if isinstance(record, Schema):
        state.schemas[record.id] = record
        yield record
    elif isinstance(record, Channel):
        state.channels[record.id] = record
        yield record
    elif isinstance(record, Message | Metadata | Attachment):
        yield record
