"""The one atomic writer: modes from the umask, durable rename, clear errors."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from visclab.atomic_file import (
    DiskFullError,
    ReadOnlyError,
    check_writable,
    make_dirs,
    make_temp_dir,
    write_json_atomic,
    write_text_atomic,
    write_via_path_atomic,
)


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_files_and_folders_get_umask_modes(tmp_path: Path, umask_022: None) -> None:
    target = tmp_path / "doc.json"
    write_json_atomic(target, {"a": 1})
    assert _mode(target) == 0o644
    write_via_path_atomic(tmp_path / "blob", lambda p: p.write_bytes(b"x"))
    assert _mode(tmp_path / "blob") == 0o644
    assert _mode(make_dirs(tmp_path / "a" / "b")) == 0o755
    assert _mode(make_temp_dir(tmp_path, "t-")) == 0o755
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_non_finite_json_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        write_json_atomic(tmp_path / "x.json", {"v": float("nan")})
    assert list(tmp_path.iterdir()) == []


def test_full_disk_keeps_the_old_file_and_says_disk_full(small_disk) -> None:
    disk = small_disk(64 * 1024)
    target = disk / "doc.txt"
    write_text_atomic(target, "old")
    with pytest.raises(DiskFullError, match="disk full"):
        write_text_atomic(target, "x" * 200_000)
    assert target.read_text() == "old"
    assert [p.name for p in disk.iterdir()] == ["doc.txt"]


def test_read_only_filesystem_is_one_clear_error(small_disk, read_only) -> None:
    disk = small_disk(64 * 1024)
    write_text_atomic(disk / "doc.txt", "old")
    read_only(disk)
    with pytest.raises(ReadOnlyError, match="read-only"):
        write_text_atomic(disk / "doc.txt", "new")
    with pytest.raises(ReadOnlyError, match="read-only"):
        check_writable(disk / "not" / "yet")
    with pytest.raises(ReadOnlyError, match="read-only"):
        make_dirs(disk / "sub")
    assert (disk / "doc.txt").read_text() == "old"


def test_checkpoints_get_umask_modes(tmp_path: Path, umask_022: None) -> None:
    import torch

    from visclab.models.checkpoint import save_tensors

    path = tmp_path / "w.safetensors"
    save_tensors(path, {"a": torch.zeros(3)}, kind="test", arch=None)
    assert _mode(path) == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["w.safetensors"]
