"""Which log files a command's arguments mean: files as given, session folders expanded."""

from __future__ import annotations

from pathlib import Path

from visclab.episode_log.errors import LogError
from visclab.path_problems import why_unusable


def episode_logs(inputs: list[Path], *, include_partial: bool = False) -> list[Path]:
    """Expand files, session folders (``episodes/*.mcap``) and folders of logs.

    Args:
        inputs: log files or folders.
        include_partial: also list ``*.mcap.partial`` files (crashed recordings) found in
            folders; files given explicitly are always kept.

    Raises:
        LogError: an input does not exist, or a folder holds no log.
    """
    patterns = ("*.mcap", "*.mcap.partial") if include_partial else ("*.mcap",)
    logs: list[Path] = []
    for item in inputs:
        item = Path(item)
        if item.is_file():
            logs.append(item)
        elif item.is_dir():
            folder = item / "episodes" if (item / "episodes").is_dir() else item
            found = sorted(p for pattern in patterns for p in folder.glob(pattern))
            if not found:
                raise LogError(
                    f"{item} holds no episode logs (looked for episodes/*.mcap and *.mcap); "
                    "give a log file or a session folder"
                )
            logs.extend(found)
        else:
            raise LogError(f"{item} {why_unusable(item)}; give a log file or a session folder")
    return logs


def partial_logs(inputs: list[Path]) -> list[Path]:
    """Crashed recordings (``*.mcap.partial``) in the given folders."""
    found: list[Path] = []
    for item in map(Path, inputs):
        if item.is_dir():
            folder = item / "episodes" if (item / "episodes").is_dir() else item
            found.extend(sorted(folder.glob("*.mcap.partial")))
    return found


def output_folder_problem(folder: Path) -> str | None:
    """Why a file cannot be created in ``folder`` as things stand (None: it is a folder)."""
    if folder.is_dir():
        return None
    if folder.exists() or folder.is_symlink():
        return f"{folder} is not a folder"
    return f"folder {folder} does not exist"
