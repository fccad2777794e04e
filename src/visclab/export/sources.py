"""Which episodes of the given sessions an export holds, and why the others are left out.

A session's ``recorded`` episodes go in unless their QA (the record written at close)
failed; ``failed`` ones go in only with ``--include-failed`` (and only where a finished
log is there to read). Pending, aborted and discarded episodes never do: there is no
log, or the operator stopped or threw it away. Every episode left out is listed with
its reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from visclab.episode_log import EpisodeReader
from visclab.episode_log.errors import LogError
from visclab.export.errors import ExportError
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import QA_METADATA_NAME, EpisodeMetadata
from visclab.formats.qa_record import QaReport
from visclab.formats.session_record import (
    EpisodeEntry,
    EpisodeStatus,
    SessionManifest,
)


@dataclass(frozen=True)
class EpisodeSource:
    """One episode the export will hold."""

    session_dir: Path
    entry: EpisodeEntry
    path: Path
    metadata: EpisodeMetadata
    fps: float
    qa: QaReport | None

    @property
    def name(self) -> str:
        return f"{self.metadata.session_id}/{self.entry.stem}"

    @property
    def qa_verdict(self) -> str:
        """``pass``, ``warn``, ``fail`` or ``unchecked`` (no QA record in the log)."""
        return "unchecked" if self.qa is None else self.qa.verdict

    @property
    def qa_summary(self) -> str:
        """The verdict with the checks behind it, e.g. ``fail (grasp.slip)``."""
        return "unchecked" if self.qa is None else self.qa.short()


@dataclass(frozen=True)
class LeftOut:
    episode: str
    reason: str


def select_episodes(
    sessions: list[Path], include_failed: bool
) -> tuple[list[EpisodeSource], list[LeftOut]]:
    """The episodes to export from ``sessions`` (in session order, then the session's
    own order) and the ones left out.

    Raises:
        ExportError: a session folder is missing or its manifest invalid, a session is
            given twice, a session has no recorded episodes, a log cannot be opened, or
            every episode is left out.
    """
    chosen: list[EpisodeSource] = []
    left_out: list[LeftOut] = []
    seen: dict[Path, Path] = {}
    for session_dir in sessions:
        key = session_dir.resolve()
        if key in seen:
            raise ExportError(f"session {session_dir} is given twice; name each session once")
        seen[key] = session_dir
        try:
            manifest = SessionManifest.load(session_dir)
        except FormatError as error:
            raise ExportError(str(error)) from None
        recorded = [e for e in manifest.entries if e.status == EpisodeStatus.RECORDED]
        failed = [e for e in manifest.entries if e.status == EpisodeStatus.FAILED]
        if not recorded and not (include_failed and failed):
            counts = ", ".join(f"{n} {s}" for s, n in manifest.counts().items() if n)
            raise ExportError(
                f"session {session_dir} has no recorded episodes to export ({counts or 'none'}); "
                "record them first (`visclab record … --resume "
                f"{manifest.session_id}`) or leave the session out"
            )
        for entry in manifest.entries:
            name = f"{manifest.session_id}/{entry.stem}"
            status = entry.status
            if status == EpisodeStatus.FAILED and not include_failed:
                left_out.append(LeftOut(name, f"failed ({entry.reason}); --include-failed"))
                continue
            if status not in (EpisodeStatus.RECORDED, EpisodeStatus.FAILED):
                left_out.append(LeftOut(name, f"{status.value}: no log to export"))
                continue
            path = manifest.episode_path(entry.stem)
            if status == EpisodeStatus.FAILED and not path.is_file():
                left_out.append(LeftOut(name, f"failed ({entry.reason}); no finished log"))
                continue
            source = _open(session_dir, entry, path)
            if source.qa_verdict == "fail" and not include_failed:
                left_out.append(LeftOut(name, f"QA {source.qa_summary}; --include-failed"))
                continue
            chosen.append(source)
    if not chosen:
        reasons = "; ".join(f"{o.episode}: {o.reason}" for o in left_out[:5])
        raise ExportError(
            f"nothing to export: every episode is left out ({reasons}"
            f"{'…' if len(left_out) > 5 else ''})"
        )
    return chosen, left_out


def _open(session_dir: Path, entry: EpisodeEntry, path: Path) -> EpisodeSource:
    try:
        reader = EpisodeReader(path)
        record = reader.metadata_record(QA_METADATA_NAME)
        qa = None if record is None else QaReport.from_metadata(record, str(path))
    except (LogError, FormatError) as error:
        raise ExportError(f"episode {entry.stem} of session {session_dir}: {error}") from None
    fps = reader.metadata.camera_fps
    if fps is None or not math.isfinite(fps):
        summary_fps = entry.summary.fps if entry.summary is not None else None
        if summary_fps is None:
            raise ExportError(
                f"{path} names no nominal camera frame rate (camera_fps); cannot place its "
                "frames on a LeRobot fps"
            )
        fps = summary_fps
    return EpisodeSource(session_dir, entry, path, reader.metadata, float(fps), qa)
