"""The issue-11 surface-asymmetry measure, and the sim held to the real videos' figures.

The real figures are constants (``REAL_ASYMMETRY_PERCENT``, measured once on the paper
authors' five mask videos), so the sim-side tests run without the videos; the test that
re-measures the videos skips when ../shared/data/vid2visc-masks is absent.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from visclab.masks.errors import MaskError
from visclab.masks.surface import MOTION_FRAMES, surface_motion_percent
from visclab.sim.calibration import (
    ASYMMETRY_TOLERANCE,
    REAL_ASYMMETRY_PERCENT,
    compare_asymmetry,
    glycerol_asymmetry_percent,
    real_asymmetry_percent,
    surface_asymmetry,
)

_CACHE: dict[str, object] = {}


def _cached(key: str, compute):
    if key not in _CACHE:
        _CACHE[key] = compute()
    return _CACHE[key]


@pytest.fixture
def sim_rows():
    """Five default pushes at 320 × 240, 50 frames each (~1 s in all)."""
    return _cached("rows", lambda: {row.fluid: row for row in compare_asymmetry()})


def _tilted_strip(slopes: np.ndarray, height=60, width=200, x0=20, x1=180) -> np.ndarray:
    masks = np.zeros((slopes.size, height, width), bool)
    x = np.arange(x0, x1)
    for i, slope in enumerate(slopes):
        top = 30 - slope * (x - (x0 + x1) / 2)  # higher surface on the right for slope > 0
        for col, row in zip(x, top, strict=True):
            masks[i, round(row) :, col] = True
    return masks


def test_measure_recovers_a_known_rocking_surface():
    # A straight surface of slope s: right-half mean minus left-half mean = s · L / 2.
    slopes = 0.08 * np.cos(2 * np.pi * np.arange(50) / 25)
    measured = surface_asymmetry(_tilted_strip(slopes), 0)
    assert measured.strip_length_px == 160 and measured.skipped_frames == 0
    expected = 100 * np.std(slopes * 160 / 2) / 160
    assert measured.percent == pytest.approx(expected, rel=0.03)
    still = surface_asymmetry(_tilted_strip(np.zeros(50)), 0)
    assert still.percent < 1e-9


def test_measure_starts_at_the_push_end_frame():
    slopes = np.concatenate([np.full(7, 0.3), 0.05 * np.sin(np.arange(50) / 3)])
    masks = _tilted_strip(slopes)
    assert surface_asymmetry(masks, 7).percent == pytest.approx(
        surface_asymmetry(masks[7:], 0).percent
    )
    assert surface_asymmetry(masks, 0).percent > surface_asymmetry(masks, 7).percent
    with pytest.raises(MaskError, match="too short"):
        surface_asymmetry(masks, 20)
    with pytest.raises(MaskError, match="no fluid"):
        surface_asymmetry(np.zeros((50, 20, 40), bool), 0)


def test_real_videos_give_the_recorded_figures(mask_videos_dir):
    measured = real_asymmetry_percent(mask_videos_dir)
    for fluid, value in REAL_ASYMMETRY_PERCENT.items():
        assert measured[fluid] == pytest.approx(value, abs=0.01), fluid


@pytest.mark.parametrize("fluid", list(REAL_ASYMMETRY_PERCENT))
def test_sim_asymmetry_within_tolerance_of_the_real_video(sim_rows, fluid: str):
    row = sim_rows[fluid]
    assert abs(row.relative_error) <= ASYMMETRY_TOLERANCE, (
        f"{fluid} at {row.viscosity_cp:g} cP: sim {row.sim_percent:.2f} % vs real "
        f"{row.real_percent:.2f} % ({row.relative_error:+.0%}, allowed ±{ASYMMETRY_TOLERANCE:.0%})"
    )


def test_sim_keeps_the_real_ordering(sim_rows):
    # Real: water, coffee, oil > mango juice > dish soap (mango 1.6× dish soap).
    sim = {fluid: row.sim_percent for fluid, row in sim_rows.items()}
    for thin in ("water", "coffee", "oil"):
        assert sim[thin] > 2 * sim["mango_juice"], thin
    assert sim["mango_juice"] > 1.3 * sim["dish_soap"]


def test_glycerol_levels_move_less_strictly_as_they_thicken():
    # 0, 20, 30, 40, 50, 60, 70, 90 wt % (1–224 cP, Cheng 2008): strictly decreasing,
    # each level at least 1 % (relative) below the previous one.
    rows = _cached("glycerol", glycerol_asymmetry_percent)
    for (wt_a, _cp_a, a), (wt_b, _cp_b, b) in itertools.pairwise(rows):
        assert b < 0.99 * a, f"{wt_b:g} wt % ({b:.3f} %) not below {wt_a:g} wt % ({a:.3f} %)"


@settings(max_examples=25, deadline=None)
@given(
    rocking_px=st.floats(2.0, 8.0),
    shorter_px=st.lists(st.floats(-4.0, 4.0), min_size=4, max_size=4),
)
def test_the_surface_motion_reads_the_rocking_and_not_the_shorter_waves(
    rocking_px: float, shorter_px: list[float]
):
    """Frozen shorter waves (modes 2-5) moving with the rocking's phase change the
    half-to-half asymmetry, but not the first wave the surface motion reads."""
    frames = MOTION_FRAMES
    phase = np.sin(2 * np.pi * np.arange(frames) / 30)
    x = (np.arange(200) + 0.5) / 200

    def surface(extra: list[float]) -> np.ndarray:
        waves = [a * np.cos(n * np.pi * x) for a, n in zip(extra, (2, 3, 4, 5), strict=True)]
        return rocking_px * np.cos(np.pi * x) + sum(waves)

    def clip(extra: list[float]) -> np.ndarray:
        masks = np.zeros((frames, 60, 240), np.uint8)
        shape = surface(extra)
        for t in range(frames):
            for column, lift in enumerate(np.rint(phase[t] * shape).astype(int)):
                masks[t, 25 - lift : 50, 20 + column] = 1
        return masks

    def half_to_half_px(shape: np.ndarray) -> float:
        return float(shape[100:].mean() - shape[:100].mean())

    plain, waved = clip([0.0] * 4), clip(shorter_px)
    assert surface_motion_percent(waved) == pytest.approx(surface_motion_percent(plain), abs=0.2)
    # The asymmetry moves by what modes 3 and 5 add to the half-to-half difference.
    leak_px = abs(half_to_half_px(surface(shorter_px))) - abs(half_to_half_px(surface([0.0] * 4)))
    expected = 100.0 * abs(leak_px) * phase[:50].std() / 200
    moved = abs(surface_asymmetry(waved, 0, 50).percent - surface_asymmetry(plain, 0, 50).percent)
    assert moved == pytest.approx(expected, abs=0.1)
