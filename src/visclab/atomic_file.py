"""The one atomic file writer: every document visclab rewrites goes through here.

A write is: a temporary file in the destination's own folder (so the rename never
crosses filesystems), the bytes, ``fsync``, ``rename`` over the destination, ``fsync`` of
the folder (so the rename itself survives a power cut). Readers see the old file or the
new one, never half of one. The file gets the mode a plain ``open()`` would give it
(``0o666`` less the umask), not the ``0o600`` of ``mkstemp``; folders made here get
``0o777`` less the umask.

Failures a user can cause and fix (a full disk, a read-only filesystem, a missing
permission) become :class:`FileWriteError` subclasses with one message naming the path;
the temporary file is removed.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from visclab.errors import VisclabError

_DISK_FULL_ERRNOS = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)}
_READ_ONLY_ERRNOS = {errno.EROFS, errno.EACCES, errno.EPERM}


class FileWriteError(VisclabError):
    """A file or folder could not be written (see the subclasses for the common causes)."""


class DiskFullError(FileWriteError):
    """The disk (or the user's quota) is full."""


class ReadOnlyError(FileWriteError):
    """The destination is on a read-only filesystem or is not writable by this user."""


def current_umask() -> int:
    """The process umask (read without leaving it changed)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give a new file."""
    return 0o666 & ~current_umask()


def is_disk_full(error: BaseException | None) -> bool:
    """True when ``error`` or anything in its cause/context chain is a full-disk OSError."""
    seen: set[int] = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        if isinstance(error, DiskFullError) or (
            isinstance(error, OSError) and error.errno in _DISK_FULL_ERRNOS
        ):
            return True
        error = error.__cause__ or error.__context__
    return False


def as_write_error(path: Path, error: OSError, doing: str = "write") -> FileWriteError:
    """The user-facing error for an OSError met while writing ``path``."""
    reason = error.strerror or str(error)
    if error.errno in _DISK_FULL_ERRNOS:
        return DiskFullError(
            f"disk full: cannot {doing} {path} ({reason}); free space on that disk and retry"
        )
    if error.errno == errno.EROFS:
        return ReadOnlyError(
            f"cannot {doing} {path}: the filesystem is read-only; choose a writable location"
        )
    if error.errno in _READ_ONLY_ERRNOS:
        return ReadOnlyError(
            f"cannot {doing} {path}: permission denied; fix the folder's permissions or "
            "choose another location"
        )
    return FileWriteError(f"cannot {doing} {path}: {reason}")


def make_dirs(path: Path) -> Path:
    """``mkdir -p`` with umask modes; OSError becomes a :class:`FileWriteError`."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise as_write_error(path, error, "create the folder") from error
    return path


def check_writable(folder: Path) -> None:
    """Fail now, with one message, when files cannot be created in ``folder``.

    The check creates and removes a small temporary file: permission bits alone do not
    tell (root ignores them, a read-only mount does not show in them). A folder that
    does not exist yet is checked through its nearest existing parent.

    Raises:
        FileWriteError: read-only, not permitted, disk full, or not a folder.
    """
    folder = Path(folder)
    probe_in = folder
    while not probe_in.exists() and probe_in != probe_in.parent:
        probe_in = probe_in.parent
    if not probe_in.is_dir():
        raise FileWriteError(f"cannot write into {folder}: {probe_in} is not a folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".visclab-write-check.", dir=probe_in)
    except OSError as error:
        raise as_write_error(folder, error, "write into") from error
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)


def fsync_folder(folder: Path) -> None:
    """Make renames inside ``folder`` durable (a no-op where folders cannot be opened)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _install(path: Path, fill: Callable[[int, Path], None]) -> None:
    """Temporary file beside ``path``, ``fill(fd, tmp_path)``, fsync, rename, fsync folder."""
    path = Path(path)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as error:
        raise as_write_error(path, error) from error
    tmp = Path(tmp_name)
    try:
        try:
            try:
                os.fchmod(fd, file_mode())  # mkstemp makes 0600; these are ordinary files
                fill(fd, tmp)
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, path)
        except OSError as error:
            raise as_write_error(path, error) from error
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_folder(path.parent)


def write_atomic(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` atomically: ``write(stream)`` fills a temporary file beside it.

    Raises:
        FileWriteError: the disk is full, read-only or not permitted (nothing changed).
    """

    def fill(fd: int, tmp: Path) -> None:
        with os.fdopen(os.dup(fd), "wb") as stream:
            write(stream)

    _install(path, fill)


def write_via_path_atomic(path: Path, fill: Callable[[Path], None]) -> None:
    """Like :func:`write_atomic` for writers that want a file name: ``fill(tmp_path)``
    writes the whole file (e.g. ``safetensors.torch.save_file``)."""

    def fill_and_sync(fd: int, tmp: Path) -> None:
        fill(tmp)
        sync = os.open(tmp, os.O_RDONLY)  # ``fill`` may have replaced the inode
        try:
            os.fchmod(sync, file_mode())
            os.fsync(sync)
        finally:
            os.close(sync)

    _install(path, fill_and_sync)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`write_atomic`)."""
    write_atomic(path, lambda stream: stream.write(data))


def write_text_atomic(path: Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON (strict: NaN and infinities are refused)."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    write_text_atomic(path, text)


def overwrite_refusal(path: Path, force: bool, flag: str = "--force") -> str | None:
    """Why a command must not write ``path`` (it exists, a file this command did not
    create, and ``flag`` was not given), or None. The one wording of every such refusal;
    the caller raises it as its subpackage's error."""
    path = Path(path)
    if force or not (path.exists() or path.is_symlink()):
        return None
    return f"{path} already exists; pass {flag} to replace it or choose another path"


def names_format(path: Path, format_name: str) -> bool:
    """``path`` is a JSON document whose ``format`` is ``format_name``, valid or not (an
    edited record is still the project's own: what ``--force`` may replace)."""
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return False
    return isinstance(document, dict) and document.get("format") == format_name


def make_temp_dir(parent: Path, prefix: str) -> Path:
    """A new private-named folder in ``parent`` with umask modes (``mkdtemp`` makes 0700,
    which would stay on a folder that is later renamed into place)."""
    try:
        folder = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
        os.chmod(folder, 0o777 & ~current_umask())
    except OSError as error:
        raise as_write_error(Path(parent), error, "create a folder in") from error
    return folder
