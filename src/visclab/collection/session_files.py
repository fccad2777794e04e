"""The files a recorder keeps beside the logs of a session: lock, attic, disk-space checks.

* ``.lock`` holds the recorder's pid: a second recorder on the same session is refused,
  a lock left by a killed process is taken over.
* ``.reserve`` is a small file written when the session starts recording and given up
  by :meth:`SessionManifest.save` when the disk fills, so that the failed episode and
  the run's ``finished`` entry still reach ``session.json``.
* ``episodes/attic/`` receives an earlier attempt's files before an episode is redone:
  logs are never overwritten and never deleted.
* Before each episode the free space must hold 1.5 × the largest episode seen so far
  (a recorded one, or the bytes a failed attempt left on disk) plus 10 MiB.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from visclab.atomic_file import FileWriteError, check_writable, make_dirs, write_text_atomic
from visclab.collection.errors import CollectionError
from visclab.episode_log import inspect_log, partial_path
from visclab.formats.qa_record import qa_short
from visclab.formats.session_record import (
    EPISODES_DIR,
    RESERVE_NAME,
    EpisodeLogSummary,
    EpisodeStatus,
    SessionManifest,
)

LOCK_NAME = ".lock"
MIN_FREE_BYTES = 10 * 1024 * 1024
RESERVE_BYTES = 1024 * 1024
"""Room for a few rewrites of session.json after the disk filled (one is ~1 kB per episode)."""
LOG_TAIL_BYTES = 64 * 1024
"""How much of a log's end session.json fingerprints (:func:`log_tail_sha256`)."""


def check_session_writable(session_dir: Path, session_id: str) -> None:
    """Refuse, before anything moves, a session folder that cannot be written.

    Raises:
        CollectionError: read-only filesystem, no permission, full disk.
    """
    try:
        check_writable(session_dir)
    except FileWriteError as error:
        raise CollectionError(f"cannot record into session {session_id}: {error}") from None


@contextlib.contextmanager
def session_lock(session_dir: Path) -> Iterator[None]:
    """Refuse two recorders on one session; a lock left by a killed process is taken over.

    Raises:
        CollectionError: another live process holds the lock, or it cannot be written.
    """
    lock = session_dir / LOCK_NAME
    if lock.exists():
        try:
            pid = int(lock.read_text().strip() or "0")
        except (OSError, ValueError):
            pid = 0
        alive = False
        if pid > 0 and pid != os.getpid():
            try:
                os.kill(pid, 0)
                alive = True
            except ProcessLookupError:
                alive = False
            except PermissionError:
                alive = True
        if alive:
            raise CollectionError(
                f"session {session_dir.name} is being recorded by process {pid}; wait for it "
                f"or stop it (if it is gone, delete {lock})"
            )
    try:
        write_text_atomic(lock, str(os.getpid()))
    except FileWriteError as error:
        raise CollectionError(f"cannot lock session {session_dir.name}: {error}") from None
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()


def write_reserve(session_dir: Path) -> None:
    """(Re)create the disk-space reserve; a disk too full for it is caught by the
    free-space check that follows, so a failure here is not an error."""
    reserve = session_dir / RESERVE_NAME
    with contextlib.suppress(FileWriteError, OSError):
        if not reserve.exists() or reserve.stat().st_size < RESERVE_BYTES:
            write_text_atomic(reserve, "x" * RESERVE_BYTES)


def release_reserve(session_dir: Path) -> None:
    with contextlib.suppress(OSError):
        (session_dir / RESERVE_NAME).unlink()


def move_to_attic(manifest: SessionManifest, stem: str) -> None:
    """Move the files of an earlier attempt out of the way (never overwrite, never delete)."""
    final = manifest.episode_path(stem)
    entry = manifest.entry(stem)
    leftovers = [p for p in (final, partial_path(final)) if p.exists() or p.is_symlink()]
    if not leftovers and entry.status == EpisodeStatus.PENDING:
        return
    attic = manifest.attic_dir()
    for folder in (attic.parent, attic):
        if folder.is_symlink():  # a move through it would leave the session folder
            raise CollectionError(
                f"{folder} is a symlink: the attic must be a folder inside the session; "
                f"replace it with a folder before redoing {stem}"
            )
    make_dirs(attic)
    attempt = len(entry.attempts) + 1
    status = entry.status.value if entry.status != EpisodeStatus.PENDING else "interrupted"
    moved: Path | None = None
    for path in leftovers:
        target = attic / f"{stem}.attempt{attempt}-{status}{path.name[len(stem) :]}"
        n = 1
        while target.exists():
            target = attic / f"{stem}.attempt{attempt}-{status}.{n}{path.name[len(stem) :]}"
            n += 1
        try:
            os.rename(path, target)  # same folder tree: a rename, never a copy out
        except OSError as error:
            raise CollectionError(
                f"cannot move {path} to the attic before redoing {stem}: {error.strerror}"
            ) from None
        moved = moved or target
    if entry.status == EpisodeStatus.PENDING and leftovers:
        entry.reason = "the recording process was killed before the log was closed"
    manifest.archive_attempt(stem, moved)


def largest_episode_bytes(manifest: SessionManifest) -> int:
    """The largest episode so far: recorded summaries, and every log or partial log on
    disk (a failed attempt, whose summary is empty, still shows how big an episode gets)."""
    sizes = [e.summary.file_bytes or 0 for e in manifest.entries if e.summary is not None]
    episodes = manifest.session_dir / EPISODES_DIR
    for pattern in ("*.mcap", "*.mcap.partial", "attic/*.mcap", "attic/*.mcap.partial"):
        for path in episodes.glob(pattern):
            with contextlib.suppress(OSError):
                if path.is_file() and not path.is_symlink():
                    sizes.append(path.stat().st_size)
    return max(sizes, default=0)


def check_free_space(manifest: SessionManifest) -> None:
    """Refuse to start an episode that will not fit: better a clear stop between
    episodes than a failed one.

    Raises:
        CollectionError: less free space than 1.5 × the largest episode + 10 MiB.
    """
    needed = int(1.5 * largest_episode_bytes(manifest)) + MIN_FREE_BYTES
    free = shutil.disk_usage(manifest.session_dir).free
    if free < needed:
        raise CollectionError(
            f"only {free / 1e6:.0f} MB free on the disk of {manifest.session_dir}; an episode "
            f"needs about {needed / 1e6:.0f} MB: free space, then continue with --resume "
            f"{manifest.session_id}"
        )


def log_tail_sha256(path: Path) -> str:
    """sha256 of the last :data:`LOG_TAIL_BYTES` of ``path`` (all of a smaller file).

    Raises:
        OSError: the file cannot be opened or read.
    """
    with open(path, "rb") as log:
        size = log.seek(0, os.SEEK_END)
        log.seek(max(size - LOG_TAIL_BYTES, 0))
        return hashlib.sha256(log.read(LOG_TAIL_BYTES)).hexdigest()


def log_summary(path: Path) -> EpisodeLogSummary:
    """What session.json keeps of a log's summary (or why it could not be read)."""
    try:
        summary = inspect_log(path)
        events = {e.name: round(summary.event_time_s(e), 4) for e in summary.events}
        return EpisodeLogSummary(
            frames=summary.frames,
            fps=round(summary.fps, 3),
            dropped_frames=summary.dropped_frames,
            dropped_frame_events=summary.dropped_frame_events,
            duration_s=round(summary.duration_s, 3),
            state_samples=summary.state_samples,
            state_rate_hz=round(summary.state_rate_hz, 2),
            file_bytes=summary.file_bytes,
            tail_sha256=log_tail_sha256(path),
            truncated=summary.truncated,
            log_status=summary.status,
            event_times_s=events,
            warnings=list(summary.warnings),
            qa=qa_short(summary.qa_record, path),
        )
    except Exception as error:  # the summary is informative; the log itself is on disk
        return EpisodeLogSummary(error=str(error))
