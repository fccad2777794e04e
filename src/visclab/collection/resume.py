"""Resume planning: which episodes a ``--resume`` run records, and what it must refuse.

A resumed session keeps its plan, its protocol (by hash) and its resolution. Recorded
episodes are skipped; pending, failed, aborted and discarded ones are redone. A pending
episode whose log is already complete and closed (the recorder was killed after the
log's rename but before ``session.json`` was updated) is recognised and kept as recorded.

A recorded episode is trusted by a stat of its log and a read of its last 64 KiB: a
missing log is planned work again (the entry goes back to pending, the lost attempt listed
under ``attempts``); a log whose size differs from the ``file_bytes`` that ``session.json``
recorded, or whose end differs from the recorded ``tail_sha256`` (another episode's log of
the same size, an edit of the summary), was replaced or changed and stops the resume, so
that it is never overwritten. An edit inside the data section that keeps the size is not
seen: the resume never re-reads whole logs (``visclab info`` and ``visclab qa`` do).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from visclab.collection.errors import CollectionError
from visclab.collection.plan import plan_episodes
from visclab.collection.session_files import log_summary, log_tail_sha256
from visclab.episode_log import EpisodeReader, LogError
from visclab.formats.protocol import Protocol
from visclab.formats.session_record import (
    TO_RECORD,
    EpisodeLogSummary,
    EpisodeStatus,
    PlannedEpisode,
    SessionManifest,
    is_valid_name,
)

MISSING_ON_RESUME = "its recorded log was missing when the session was resumed; recorded again"
KEPT_ON_RESUME = (
    "kept on resume: the log was complete and closed, but the recorder stopped before "
    "session.json was updated"
)


@dataclass(frozen=True)
class ResumePlan:
    manifest: SessionManifest
    todo: list[PlannedEpisode]
    resolution: tuple[int, int]
    kept: list[str]
    """Stems found complete on disk although session.json still said pending."""
    missing: list[str] = field(default_factory=list)
    """Stems recorded once whose log was gone: pending again, recorded by this run."""


@dataclass(frozen=True)
class ChangedLog:
    """A recorded episode's log that is not the one ``session.json`` recorded."""

    stem: str
    path: Path
    difference: str
    """``is 10 bytes but session.json recorded 12``, ``ends in other bytes …``"""


@dataclass(frozen=True)
class RecordedLogs:
    """What one stat per recorded episode says of its log."""

    missing: list[str]
    changed: list[ChangedLog]

    def note(self) -> str:
        """``1 log missing, 2 logs changed`` (empty when every log is in place)."""
        parts = [
            f"{len(found)} log{'s' * (len(found) > 1)} {what}"
            for found, what in ((self.missing, "missing"), (self.changed, "changed"))
            if found
        ]
        return ", ".join(parts)


def check_recorded_logs(manifest: SessionManifest) -> RecordedLogs:
    """Stat the log of every recorded episode and read its last 64 KiB: missing, or a
    size or an end other than the ones recorded (a copy of another episode, an edit)."""
    missing: list[str] = []
    changed: list[ChangedLog] = []
    for entry in manifest.entries:
        if entry.status != EpisodeStatus.RECORDED:
            continue
        path = manifest.episode_path(entry.stem)
        try:
            size_bytes = path.stat().st_size if path.is_file() else None
        except OSError:
            size_bytes = None
        if size_bytes is None:
            missing.append(entry.stem)
            continue
        difference = _difference(path, size_bytes, entry.summary)
        if difference is not None:
            changed.append(ChangedLog(entry.stem, path, difference))
    return RecordedLogs(missing, changed)


def _difference(path: Path, size_bytes: int, recorded: EpisodeLogSummary | None) -> str | None:
    """How the log on disk differs from what session.json recorded of it (None: it does
    not, or nothing was recorded to compare)."""
    if recorded is None:
        return None
    if recorded.file_bytes is not None and size_bytes != recorded.file_bytes:
        return f"is {size_bytes} bytes but session.json recorded {recorded.file_bytes}"
    if recorded.tail_sha256 is None:
        return None
    try:
        tail = log_tail_sha256(path)
    except OSError as error:
        return f"cannot be read to compare with session.json ({error.strerror or error})"
    if tail != recorded.tail_sha256:
        return (
            f"has the recorded size ({size_bytes} bytes) but ends in other bytes than the "
            "log session.json recorded"
        )
    return None


def changed_logs_message(changed: list[ChangedLog], session_id: str) -> str:
    """One line naming each changed log and what to do; nothing is overwritten."""
    named = "; ".join(f"{c.path} {c.difference}" for c in changed[:3]) + (
        "; …" if len(changed) > 3 else ""
    )
    return (
        f"{named}: {'these logs were' if len(changed) > 1 else 'the log was'} replaced or "
        "changed after recording; restore the original, or move the file out of the session "
        f"folder to record that episode again, then --resume {session_id}"
    )


def check_folder_id(manifest: SessionManifest, folder_id: str) -> None:
    """Refuse a folder whose session.json names another session (a copy, a rename, an
    edit): its new episodes would carry the other session's id.

    Raises:
        CollectionError: naming both ids and what to do.
    """
    if manifest.session_id == folder_id:
        return
    raise CollectionError(
        f"{manifest.path} says session_id {manifest.session_id!r}, not {folder_id!r}: the "
        "folder was copied or renamed, or the file edited; to resume it rename the folder "
        f"to {manifest.session_id!r}, or set session_id to {folder_id!r} if this folder is "
        "that session"
    )


def requeue_missing(manifest: SessionManifest, missing: list[str]) -> None:
    """Recorded episodes whose log is gone are pending again; the lost attempt stays
    listed. Not saved here: the run's first save does it, under the session lock."""
    for stem in missing:
        entry = manifest.entry(stem)
        entry.reason = f"recorded; its log {entry.file} was missing at a resume"
        manifest.archive_attempt(stem, None)
        manifest.set_status(stem, EpisodeStatus.PENDING, reason=MISSING_ON_RESUME, save=False)


def check_session_id(session_id: str, option: str) -> None:
    """Refuse an id that is not one plain folder name (``../elsewhere``, ``a/b``, a newline).

    Raises:
        CollectionError: naming the option and the value.
    """
    if not is_valid_name(session_id):
        raise CollectionError(
            f"{option} {session_id!r}: a session id must be one folder name of letters, "
            "digits, '_', '-' or '.' (starting with a letter or digit); give the id shown by "
            "`visclab sessions`"
        )


def plan_resume(
    out: Path,
    session_id: str,
    protocol: Protocol,
    *,
    only: list[str] | None,
    repetitions: int | None,
    resolution: tuple[int, int] | None,
) -> ResumePlan:
    """Load session ``out/session_id`` and work out what a resumed run records.

    Raises:
        CollectionError: a bad id, no (valid) session there, a session.json naming another
            session, another protocol, ``repetitions`` / ``resolution`` that differ from
            the session's, or a recorded log whose size or end changed.
    """
    check_session_id(session_id, "--resume")
    session_dir = out / session_id
    manifest = SessionManifest.load(session_dir)
    check_folder_id(manifest, session_id)
    stored = manifest.stored_protocol()
    if stored.sha256 != protocol.sha256:
        raise CollectionError(
            f"the protocol given differs from the one session {session_id} was started with "
            f"(sha256 {protocol.sha256[:12]}… vs {stored.sha256[:12]}…); resume with "
            f"{session_dir / manifest.record.protocol.file} or start a new session"
        )
    planned_stems = {e.stem for e in manifest.entries}
    if repetitions is not None:
        asked = {p.stem for p in plan_episodes(protocol, only=only, repetitions=repetitions)}
        if not asked <= planned_stems or (not only and asked != planned_stems):
            raise CollectionError(
                f"--repetitions {repetitions} does not match the plan of session {session_id} "
                f"({len(planned_stems)} episodes); a resumed session keeps its plan: "
                "resume without --repetitions, or start a new session"
            )
    width, height = manifest.record.resolution
    if resolution is not None and tuple(resolution) != (width, height):
        raise CollectionError(
            f"session {session_id} records at {width}x{height}; resume without --resolution "
            f"or with --resolution {width}x{height}"
        )
    if only is not None:
        plan_episodes(protocol, only=only)  # validates the sample names
    logs = check_recorded_logs(manifest)
    if logs.changed:
        raise CollectionError(changed_logs_message(logs.changed, session_id))
    requeue_missing(manifest, logs.missing)
    kept = keep_closed_logs(manifest)
    todo = [
        entry.planned
        for entry in manifest.entries
        if entry.status in TO_RECORD and (not only or entry.sample in only)
    ]
    return ResumePlan(manifest, todo, (width, height), kept, logs.missing)


def keep_closed_logs(manifest: SessionManifest) -> list[str]:
    """Mark recorded every pending episode whose final log is complete, closed and is
    this episode's (metadata ids match); return their stems. Saves when any changed."""
    kept: list[str] = []
    for entry in manifest.entries:
        if entry.status != EpisodeStatus.PENDING:
            continue
        path = manifest.episode_path(entry.stem)
        if not path.is_file():
            continue
        try:
            reader = EpisodeReader(path)
            episode_id, closed = reader.metadata.episode_id, reader.close_status
        except LogError:
            continue  # not a whole log: the attic takes it before the redo
        if episode_id != f"{manifest.session_id}/{entry.stem}" or closed != "complete":
            continue
        summary = log_summary(path)
        if summary.error is not None or summary.truncated or summary.log_status != "complete":
            continue
        manifest.set_status(
            entry.stem, EpisodeStatus.RECORDED, reason=KEPT_ON_RESUME, summary=summary, save=False
        )
        kept.append(entry.stem)
    if kept:
        manifest.save()
    return kept
