"""Which of a session's logs a dataset takes: each episode's recorded attempt.

A session folder holds, besides each recorded episode's log, the logs of its failed,
aborted and discarded attempts (``episodes/attic/``) and of episodes that failed with no
redo. Its ``session.json`` says which is which; the nearest one within three folders above
a log decides. A dataset takes a log when ``session.json`` marks it an episode's current,
recorded file. The others are left out, each with a reason naming what was taken instead:

* aborted and discarded attempts, always;
* failed ones and attic logs, unless the log was named as an input itself (asked for).

A log outside any session folder, or in one whose ``session.json`` cannot be read, is
not judged here (build-dataset's own checks of the log still apply).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

from visclab.formats.errors import FormatError
from visclab.formats.session_record import (
    ATTIC_DIR,
    EPISODES_DIR,
    EXCLUDED_FROM_DATASETS,
    MANIFEST_NAME,
    EpisodeStatus,
    SessionManifest,
)

SESSION_DEPTH = 3
"""``<session>/episodes/x.mcap`` and ``<session>/episodes/attic/x.mcap``."""


@dataclass(frozen=True)
class KnownLog:
    """A log ``session.json`` lists: which episode, which attempt, what became of it."""

    stem: str
    attempt: int | None  # None: the episode's current file
    status: EpisodeStatus
    reason: str | None
    taken: str | None  # the episode's recorded file (relative), None when it has none


def known_logs(manifest: SessionManifest) -> dict[Path, KnownLog]:
    """Every log ``manifest`` lists (current files and attempts), resolved; paths that
    leave the session folder are left out."""
    found: dict[Path, KnownLog] = {}
    root = manifest.session_dir.resolve()
    for entry in manifest.entries:
        taken = entry.file if entry.status == EpisodeStatus.RECORDED else None
        files = [(entry.file, None, entry.status, entry.reason)]
        files += [
            (a.file, number, a.status, a.reason)
            for number, a in enumerate(entry.attempts, 1)
            if a.file
        ]
        for relative, attempt, status, reason in files:
            path = (root / relative).resolve()
            if path.is_relative_to(root):
                found[path] = KnownLog(entry.stem, attempt, status, reason, taken)
    return found


def _why_left_out(log: KnownLog | None, in_attic: bool, named: bool) -> str | None:
    """Why a session's log is left out of a dataset (None: it is taken)."""
    if log is None:
        if in_attic and not named:
            return (
                f"an attempt in the attic that {MANIFEST_NAME} does not list; it is left out "
                "of datasets (name the file to take it)"
            )
        return None
    if log.attempt is None and log.status == EpisodeStatus.RECORDED:
        return None
    excluded = log.status in EXCLUDED_FROM_DATASETS
    if named and not excluded:
        return None
    why = f" ({log.reason})" if log.reason else ""
    if log.attempt is None:
        text = f"{MANIFEST_NAME} marks this episode {log.status}{why}; it is left out of datasets"
    else:
        instead = (
            f"the session's recorded attempt {log.taken} is taken"
            if log.taken
            else "the episode has no recorded attempt"
        )
        text = f"attempt {log.attempt} of {log.stem}, {log.status}{why}: {instead}"
    return text if excluded else f"{text} (name the file to take it)"


def excluded_by_sessions(logs: list[Path], named: Collection[Path] = ()) -> dict[Path, str]:
    """The logs among ``logs`` that a dataset leaves out, each with the reason to record.

    ``named``: the logs given as inputs themselves (not found in a folder): a failed or
    attic log among them is taken; an aborted or discarded one never is.
    """
    manifests: dict[Path, dict[Path, KnownLog] | None] = {}
    asked = {Path(p).resolve() for p in named}
    excluded: dict[Path, str] = {}
    for log in logs:
        resolved = Path(log).resolve()
        for folder in list(resolved.parents)[:SESSION_DEPTH]:
            if not (folder / MANIFEST_NAME).is_file():
                continue
            if folder not in manifests:
                try:
                    manifests[folder] = known_logs(SessionManifest.load(folder))
                except FormatError:
                    manifests[folder] = None
            known = manifests[folder]
            if known is not None:
                in_attic = resolved.parent == folder / EPISODES_DIR / ATTIC_DIR
                reason = _why_left_out(known.get(resolved), in_attic, resolved in asked)
                if reason is not None:
                    excluded[Path(log)] = reason
            break
    return excluded
