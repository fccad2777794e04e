"""Session exclusions (``session.json``) for logs named by URLs.

The same rule as for local logs (:func:`~visclab.processing.attempts.excluded_by_sessions`):
the nearest ``session.json`` within three folders above a log decides. Each such manifest
is read once into a temporary mirror folder, and the logs are looked up there by their
path relative to it; the logs themselves are not read.
"""

from __future__ import annotations

import hashlib
import tempfile
from collections.abc import Collection
from pathlib import Path

from visclab.formats.session_record import MANIFEST_NAME
from visclab.processing.attempts import excluded_by_sessions
from visclab.storage import exists, read_bytes


def excluded_by_remote_sessions(urls: list[str], named: Collection[str] = ()) -> dict[str, str]:
    """The URLs among ``urls`` that a dataset leaves out (``named``: the inputs named
    themselves), each with the reason to record."""

    mirrors: dict[str, Path | None] = {}  # folder URL → its manifest's mirror folder
    with tempfile.TemporaryDirectory(prefix="visclab-sessions-") as tmp:

        def mirror_of(folder: str) -> Path | None:
            if folder not in mirrors:
                mirrors[folder] = None
                if exists(f"{folder}/{MANIFEST_NAME}"):
                    local = Path(tmp) / hashlib.sha256(folder.encode()).hexdigest()[:16]
                    local.mkdir()
                    (local / MANIFEST_NAME).write_bytes(read_bytes(f"{folder}/{MANIFEST_NAME}"))
                    mirrors[folder] = local
            return mirrors[folder]

        stand_ins: dict[Path, str] = {}
        for url in urls:
            folder, _, name = url.rpartition("/")
            relative = [name]
            for _ in range(3):  # episodes/x.mcap, episodes/attic/x.mcap
                local = mirror_of(folder)
                if local is not None:
                    stand_ins[local.joinpath(*reversed(relative))] = url
                    break
                folder, _, parent = folder.rpartition("/")
                if "://" not in folder:
                    break
                relative.append(parent)
        asked = [path for path, url in stand_ins.items() if url in named]
        excluded = excluded_by_sessions(list(stand_ins), asked)
    return {stand_ins[path]: reason for path, reason in excluded.items()}
