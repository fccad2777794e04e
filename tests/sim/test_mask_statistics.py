"""The per-video mask statistics (issue 42) on masks whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from visclab.sim.errors import SimError
from visclab.sim.mask_statistics import CLIP_FRAMES, mask_statistics


def _strip(frames: int = CLIP_FRAMES, length: int = 200, depth: int = 30) -> np.ndarray:
    masks = np.zeros((frames, 120, 300), np.uint8)
    masks[:, 50 : 50 + depth, 50 : 50 + length] = 1
    return masks


def test_a_still_straight_strip_reads_smooth_full_and_still():
    stats = mask_statistics(_strip())
    assert stats.raggedness < 0.01
    assert stats.surface_jitter_percent == 0.0
    assert stats.fragments_per_frame == 0.0
    assert stats.holes_per_frame == 0.0
    assert stats.fill_ratio == pytest.approx(1.0)
    assert stats.aspect == pytest.approx(30 / 200)
    assert stats.asymmetry_late_percent == 0.0


def test_surface_noise_is_read_back_as_the_jitter():
    masks = _strip()
    rng = np.random.default_rng(0)
    sigma_px = 2.0
    for frame in masks:
        # Per column, the surface moves by whole rows of Gaussian noise.
        for column in range(50, 250):
            shift = int(np.clip(np.rint(rng.normal(0.0, sigma_px)), -8, 8))
            frame[42:58, column] = 0
            frame[50 + shift : 58, column] = 1
    stats = mask_statistics(masks)
    expected = 100.0 * sigma_px / 200
    assert stats.surface_jitter_percent == pytest.approx(expected, rel=0.15)
    assert stats.raggedness > 0.2


def test_specks_and_holes_are_counted_per_frame():
    masks = _strip()
    masks[::2, 20:24, 100:104] = 1  # a speck above the strip in every other frame
    masks[:, 60:64, 120:124] = 0  # a hole in every frame
    masks[:, 60:64, 180:184] = 0  # and a second one
    stats = mask_statistics(masks)
    assert stats.fragments_per_frame == pytest.approx(0.5, abs=0.05)
    assert stats.holes_per_frame == pytest.approx(2.0)


def test_a_tilting_surface_shows_in_the_asymmetry_spans():
    masks = _strip()
    for t in range(50):  # rocks during frames 0-49 only
        lift = round(6 * np.sin(2 * np.pi * t / 30))
        masks[t, 40:80, 150:250] = 0
        masks[t, 50 - lift : 80, 150:250] = 1
    stats = mask_statistics(masks)
    assert stats.asymmetry_early_percent > 1.0
    assert stats.asymmetry_middle_percent == 0.0


def test_a_clip_shorter_than_the_paper_clips_is_refused():
    with pytest.raises(SimError, match="150 frames"):
        mask_statistics(_strip(frames=100))


def test_a_raised_middle_and_a_rising_bottom_show_in_the_profile():
    """A strip 200 px long and 30 deep, its top raised 6 px over 30–60 % of its length (wide
    against the profile's smoothing) and its bottom 3 px higher from 60 % on: a bulge of
    6/30 over the median height 30, a bottom rise of 3/30."""
    masks = _strip()
    masks[:, 44:50, 50 + 60 : 50 + 120] = 1  # 30-60 % of the length: the top 6 rows up
    masks[:, 77:80, 50 + 120 : 50 + 200] = 0  # from 60 % on: the bottom 3 rows gone
    stats = mask_statistics(masks)
    assert stats.grasp_bulge == pytest.approx(6 / 30, abs=0.01)
    assert stats.bottom_rise == pytest.approx(3 / 30, abs=0.01)
    flat = mask_statistics(_strip())
    assert flat.grasp_bulge == pytest.approx(0.0, abs=1e-6)
    assert flat.bottom_rise == pytest.approx(0.0)


def _waved_strip(amplitudes_px: np.ndarray, modes: tuple[int, ...]) -> np.ndarray:
    """A 200 px strip whose surface per frame is the sum of cos(nπx/L) waves of the given
    (frames, modes) amplitudes, rounded to whole rows."""
    masks = np.zeros((len(amplitudes_px), 120, 300), np.uint8)
    x = (np.arange(200) + 0.5) / 200
    for t, row in enumerate(amplitudes_px):
        surface = sum(a * np.cos(n * np.pi * x) for a, n in zip(row, modes, strict=True))
        for column, lift in enumerate(np.rint(surface).astype(int)):
            masks[t, 50 - lift : 80, 50 + column] = 1
    return masks


def test_short_waves_read_what_changes_along_the_surface_and_not_the_rocking():
    rng = np.random.default_rng(0)
    rocking = 6 * np.sin(2 * np.pi * np.arange(CLIP_FRAMES) / 30)[:, None]
    still = mask_statistics(_waved_strip(rocking, (1,)))
    assert still.asymmetry_early_percent > 1.0  # the rocking is there...
    assert still.short_waves_early_percent < 0.1  # ...and not read as short waves
    waves = rng.normal(0.0, 3.0, (CLIP_FRAMES, 3))  # 3 px RMS in each of modes 2-4
    waves[100:] *= 0.25  # calmer late in the clip
    stats = mask_statistics(_waved_strip(np.hstack([rocking, waves]), (1, 2, 3, 4)))
    # Each mode's RMS over the columns is 3/√2 px: 1.06 % of the 200 px strip.
    assert stats.short_waves_early_percent == pytest.approx(100 * 3 / np.sqrt(2) / 200, rel=0.2)
    assert stats.short_waves_late_percent == pytest.approx(
        stats.short_waves_early_percent / 4, rel=0.3
    )
