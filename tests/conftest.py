"""Fixtures shared by every test folder."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PROTOCOLS_DIR = REPO_ROOT / "protocols"
MASK_VIDEOS_DIR = REPO_ROOT.parent / "shared" / "data" / "vid2visc-masks"


@pytest.fixture
def mask_videos_dir() -> Path:
    """The paper authors' five mask videos; tests using it skip when the folder is absent."""
    if not MASK_VIDEOS_DIR.is_dir() or not any(MASK_VIDEOS_DIR.glob("*_Masks.avi")):
        pytest.skip(f"mask videos not present at {MASK_VIDEOS_DIR}")
    return MASK_VIDEOS_DIR
