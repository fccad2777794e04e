"""``sessions/<id>/session.json``: what a session planned and what became of each episode.

Layout of a session folder::

    sessions/<id>/session.json        this manifest
    sessions/<id>/protocol.yaml       the protocol text the session records (hash inside)
    sessions/<id>/episodes/<sample>_<rep>.mcap
    sessions/<id>/episodes/attic/     logs of failed / aborted / discarded attempts

Each planned episode has a status: ``pending`` (not recorded yet), ``recorded``,
``failed`` (with the reason), ``aborted`` (Ctrl-C) or ``discarded`` (the operator threw it
away). Every earlier attempt stays listed under ``attempts``. The file is rewritten
atomically (temporary file + fsync + rename) after every status change, so a crash
leaves either the old or the new manifest, never half of one.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from visclab.collection.errors import CollectionError
from visclab.collection.plan import PlannedEpisode
from visclab.collection.protocol import Protocol, parse_protocol

MANIFEST_NAME = "session.json"
PROTOCOL_COPY_NAME = "protocol.yaml"
EPISODES_DIR = "episodes"
ATTIC_DIR = "attic"
MANIFEST_FORMAT = "visclab.session"
MANIFEST_VERSION = 1
STATUSES = ("pending", "recorded", "failed", "aborted", "discarded")
TO_RECORD = ("pending", "failed", "aborted", "discarded")


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON so that readers see the old or the new file, never a torn one."""
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp makes 0600; a manifest is a normal file
        with os.fdopen(fd, "w", encoding="utf-8") as stream:
            json.dump(data, stream, indent=2)
            stream.write("\n")
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    with contextlib.suppress(OSError):  # make the rename itself durable
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


class SessionManifest:
    """The manifest of one session folder (load or create, then update and save)."""

    def __init__(self, session_dir: Path, data: dict[str, Any]) -> None:
        self.session_dir = session_dir
        self.data = data

    # -- create / load ----------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        session_dir: Path,
        session_id: str,
        protocol: Protocol,
        plan: list[PlannedEpisode],
        *,
        robot: str,
        camera: str,
        resolution: tuple[int, int],
        software_version: str,
    ) -> SessionManifest:
        """Create the folder, copy the protocol, write the first manifest.

        Raises:
            CollectionError: the folder already holds a session (use ``--resume``).
        """
        if (session_dir / MANIFEST_NAME).exists():
            raise CollectionError(
                f"session {session_id!r} already exists in {session_dir.parent}; continue it "
                f"with --resume {session_id} or choose another --session-id"
            )
        try:
            (session_dir / EPISODES_DIR).mkdir(parents=True, exist_ok=True)
            (session_dir / PROTOCOL_COPY_NAME).write_text(protocol.yaml_text, encoding="utf-8")
        except OSError as error:
            raise CollectionError(f"cannot create session folder {session_dir}: {error}") from None
        now = _now_iso()
        data = {
            "format": MANIFEST_FORMAT,
            "version": MANIFEST_VERSION,
            "session_id": session_id,
            "created": now,
            "updated": now,
            "software_version": software_version,
            "protocol": {
                "name": protocol.name,
                "sha256": protocol.sha256,
                "file": PROTOCOL_COPY_NAME,
            },
            "robot": robot,
            "camera": camera,
            "resolution": list(resolution),
            "runs": [],
            "episodes": [
                {
                    "stem": p.stem,
                    "sample": p.sample,
                    "repetition": p.repetition,
                    "status": "pending",
                    "file": f"{EPISODES_DIR}/{p.stem}.mcap",
                    "reason": None,
                    "summary": None,
                    "attempts": [],
                    "updated": now,
                }
                for p in plan
            ],
        }
        manifest = cls(session_dir, data)
        manifest.save()
        return manifest

    @classmethod
    def load(cls, session_dir: Path) -> SessionManifest:
        """Raises CollectionError when the folder holds no readable session."""
        path = session_dir / MANIFEST_NAME
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise CollectionError(
                f"no session at {session_dir} ({MANIFEST_NAME} missing); check --out and the "
                "session id (folder names under --out)"
            ) from None
        except (OSError, json.JSONDecodeError) as error:
            raise CollectionError(
                f"{path} is unreadable ({error}); restore it or start anew"
            ) from None
        if data.get("format") != MANIFEST_FORMAT or data.get("version") != MANIFEST_VERSION:
            raise CollectionError(
                f"{path} is not a visclab session manifest of version {MANIFEST_VERSION}"
            )
        return cls(session_dir, data)

    def stored_protocol(self) -> Protocol:
        """The protocol copy kept in the session folder (hash-checked)."""
        path = self.session_dir / self.data["protocol"]["file"]
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as error:
            raise CollectionError(
                f"the session's protocol copy {path} is missing: {error}"
            ) from None
        protocol = parse_protocol(text, str(path))
        if protocol.sha256 != self.data["protocol"]["sha256"]:
            raise CollectionError(
                f"{path} was edited after the session started (hash differs from "
                f"{MANIFEST_NAME}); restore it or start a new session"
            )
        return protocol

    # -- queries and updates ----------------------------------------------------------------

    @property
    def session_id(self) -> str:
        return str(self.data["session_id"])

    @property
    def entries(self) -> list[dict[str, Any]]:
        return self.data["episodes"]

    def entry(self, stem: str) -> dict[str, Any]:
        for entry in self.entries:
            if entry["stem"] == stem:
                return entry
        raise KeyError(stem)

    def planned(self) -> list[PlannedEpisode]:
        return [PlannedEpisode(e["sample"], int(e["repetition"])) for e in self.entries]

    def episode_path(self, stem: str) -> Path:
        return self.session_dir / self.entry(stem)["file"]

    def set_status(
        self,
        stem: str,
        status: str,
        *,
        reason: str | None = None,
        summary: dict[str, Any] | None = None,
        save: bool = True,
    ) -> None:
        assert status in STATUSES, status
        entry = self.entry(stem)
        entry.update(status=status, reason=reason, summary=summary, updated=_now_iso())
        if save:
            self.save()

    def archive_attempt(self, stem: str, moved_to: Path | None) -> None:
        """Remember the current (failed/aborted/discarded) attempt before a redo."""
        entry = self.entry(stem)
        entry["attempts"].append(
            {
                "status": entry["status"],
                "reason": entry["reason"],
                "file": None if moved_to is None else str(moved_to.relative_to(self.session_dir)),
                "updated": entry["updated"],
            }
        )

    def add_run(self, run: dict[str, Any]) -> None:
        self.data["runs"].append(run)
        self.save()

    def counts(self) -> dict[str, int]:
        counts = dict.fromkeys(STATUSES, 0)
        for entry in self.entries:
            counts[entry["status"]] += 1
        return counts

    def save(self) -> None:
        self.data["updated"] = _now_iso()
        write_json_atomic(self.session_dir / MANIFEST_NAME, self.data)
