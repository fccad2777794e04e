"""Resume planning: which episodes a ``--resume`` run records, and what it must refuse.

A resumed session keeps its plan, its protocol (by hash) and its resolution. Recorded
episodes are skipped; pending, failed, aborted and discarded ones are redone. A pending
episode whose log is already complete and closed (the recorder was killed after the
log's rename but before ``session.json`` was updated) is recognised and kept as recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from visclab.collection.errors import CollectionError
from visclab.collection.manifest import (
    TO_RECORD,
    EpisodeStatus,
    SessionManifest,
    is_valid_name,
)
from visclab.collection.plan import PlannedEpisode, plan_episodes
from visclab.collection.protocol import Protocol
from visclab.collection.session_files import log_summary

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
        CollectionError: a bad id, no (valid) session there, another protocol, or
            ``repetitions`` / ``resolution`` that differ from the session's.
    """
    check_session_id(session_id, "--resume")
    session_dir = out / session_id
    manifest = SessionManifest.load(session_dir)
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
    if only:
        plan_episodes(protocol, only=only)  # validates the sample names
    kept = keep_closed_logs(manifest)
    todo = [
        entry.planned
        for entry in manifest.entries
        if entry.status in TO_RECORD and (not only or entry.sample in only)
    ]
    return ResumePlan(manifest, todo, (width, height), kept)


def keep_closed_logs(manifest: SessionManifest) -> list[str]:
    """Mark recorded every pending episode whose final log is complete, closed and is
    this episode's (metadata ids match); return their stems. Saves when any changed."""
    from visclab.logging import EpisodeReader, LogError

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
