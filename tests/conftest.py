"""Fixtures shared by every test folder."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS_DIR = REPO_ROOT / "protocols"
MASK_VIDEOS_DIR = REPO_ROOT.parent / "shared" / "data" / "vid2visc-masks"


SLOW_MODULES = frozenset(
    {
        "tests/collection/test_franky_backend.py",
        "tests/collection/test_live_estimate.py",
        "tests/test_cluster.py",
        "tests/models/test_clip_head.py",
        "tests/episode_log/test_hostile_files.py",
        "tests/models/test_run_record.py",
        "tests/qa/test_faults.py",
        "tests/qa/test_image_scale.py",
        "tests/processing/test_build_logs.py",
        "tests/collection/test_session_files.py",
        "tests/models/test_demo_report.py",
        "tests/collection/test_frankapy_backend.py",
        "tests/test_demo.py",
        "tests/sim/test_cli.py",
        "tests/test_cli_fuzz.py",
        "tests/test_end_to_end.py",
        "tests/collection/test_realsense_camera.py",
        "tests/episode_log/test_rerun.py",
        "tests/collection/test_signals.py",
        "tests/processing/test_mask_videos.py",
        "tests/models/test_inference.py",
        "tests/export/test_lerobot_export.py",
        "tests/collection/test_robot_check.py",
        "tests/models/test_evaluate_and_cli.py",
        "tests/episode_log/test_bad_files.py",
        "tests/test_packaging.py",
        "tests/processing/test_manifest_record.py",
        "tests/sim/test_class_overlap.py",
        "tests/collection/test_interrupts.py",
    }
)
"""The modules that take most of the suite's time (benchmarks/README.md, "The test
suite"): ``make test-fast`` leaves them out, ``make test`` runs everything."""


def pytest_configure(config: pytest.Config) -> None:
    """Run as from a terminal whatever launched the suite: a runner started under
    ``nohup`` ignores SIGHUP, and the signal tests send it (the nohup case has its own
    test, which sets it in its child)."""
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_DFL)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test of a :data:`SLOW_MODULES` module ``slow``."""
    root = Path(__file__).resolve().parent.parent
    for item in items:
        if item.path.resolve().relative_to(root).as_posix() in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def mask_videos_dir() -> Path:
    """The paper authors' five mask videos; tests using it skip when the folder is absent."""
    if not MASK_VIDEOS_DIR.is_dir() or not any(MASK_VIDEOS_DIR.glob("*_Masks.avi")):
        pytest.skip(f"mask videos not present at {MASK_VIDEOS_DIR}")
    return MASK_VIDEOS_DIR


def _mount(*args: str) -> str | None:
    """Run mount(8); the error text when it fails (not root, no CAP_SYS_ADMIN...)."""
    import subprocess

    done = subprocess.run(["mount", *args], capture_output=True, text=True, check=False)
    return None if done.returncode == 0 else (done.stderr.strip() or f"exit {done.returncode}")


@pytest.fixture
def small_disk(tmp_path: Path):
    """``small_disk(size_bytes)`` → a fresh folder on its own tmpfs of that size (a disk
    that really fills: ENOSPC from the kernel). Skips, saying why, where mounting is not
    permitted; unmounted afterwards."""
    import subprocess

    mounted: list[Path] = []

    def make(size_bytes: int) -> Path:
        folder = tmp_path / f"disk{len(mounted)}"
        folder.mkdir()
        error = _mount("-t", "tmpfs", "-o", f"size={size_bytes},mode=0755", "tmpfs", str(folder))
        if error is not None:
            pytest.skip(f"cannot mount a small tmpfs to fill (needs root/CAP_SYS_ADMIN): {error}")
        mounted.append(folder)
        return folder

    yield make
    for folder in reversed(mounted):
        subprocess.run(["umount", "-l", str(folder)], check=False)


@pytest.fixture
def fill_disk():
    """``fill_disk(folder)`` writes ``folder/filler`` until the disk refuses (ENOSPC)."""

    def fill(folder: Path) -> None:
        with open(folder / "filler", "wb", buffering=0) as filler:
            try:
                while True:
                    filler.write(b"\0" * (1 << 16))
            except OSError:
                pass

    return fill


@pytest.fixture
def read_only(small_disk):
    """``read_only(folder)`` remounts a ``small_disk`` folder read-only (EROFS for root
    too, which permission bits would not give)."""

    def make(folder: Path) -> Path:
        error = _mount("-o", "remount,ro", str(folder))
        if error is not None:
            pytest.skip(f"cannot remount a tmpfs read-only: {error}")
        return folder

    return make
