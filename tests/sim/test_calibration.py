"""The sim against reality: the paper authors' five real mask videos (skips when absent)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from visclab.sim.calibration import (
    EXEMPT_RATIO_GUARD_FACTOR,
    FIRST_SWING_PERIOD_FRAMES,
    FIRST_SWING_SEARCH_FRAMES,
    FREQUENCY_TOLERANCE,
    RATIO_TOLERANCE_FACTOR,
    compare_with_real,
    first_swing_retention,
    measure_sloshing,
)

_CACHE: dict[str, dict] = {}


@pytest.fixture
def rows(mask_videos_dir):
    """The comparison, computed once per test session (5 simulated pushes, ~2 s)."""
    key = str(mask_videos_dir)
    if key not in _CACHE:
        _CACHE[key] = {row.fluid: row for row in compare_with_real(mask_videos_dir)}
    return _CACHE[key]


@pytest.mark.parametrize("fluid", ["water", "coffee", "oil", "mango_juice", "dish_soap"])
def test_sim_matches_real_video(rows, fluid: str):
    row = rows[fluid]
    assert row.real.oscillating == row.sim.oscillating, (
        f"{fluid}: real early RMS {row.real.early_rms:.4f}, sim {row.sim.early_rms:.4f}"
    )
    assert row.frequency_error <= FREQUENCY_TOLERANCE, (
        f"{fluid}: sim {row.sim.frequency_hz:.3f} Hz vs real {row.real.frequency_hz:.3f} Hz"
    )
    limit = RATIO_TOLERANCE_FACTOR if row.ratio_checked else EXEMPT_RATIO_GUARD_FACTOR
    assert row.ratio_factor <= limit, (
        f"{fluid}: late/early sim {row.sim.late_early_ratio:.3f} "
        f"vs real {row.real.late_early_ratio:.3f}"
    )


def test_real_water_oscillates_longer_than_real_dish_soap(rows):
    # A sanity check of the measurement itself on the real videos.
    assert rows["water"].real.oscillating and not rows["dish_soap"].real.oscillating
    assert 0.9 < rows["water"].real.frequency_hz < 1.25


def test_measurement_recovers_a_known_synthetic_slosh():
    # A strip whose tilt is a decaying 1.1 Hz cosine: the measurement must find 1.1 Hz and
    # the analytic late/early RMS ratio.
    fps, frames, height, width = 30.0, 150, 60, 200
    t = np.arange(frames) / fps
    tilt = 0.08 * np.exp(-0.6 * t) * np.cos(2 * np.pi * 1.1 * t)
    masks = np.zeros((frames, height, width), bool)
    x = np.arange(20, 180)
    for i in range(frames):
        top = 30 - tilt[i] * 160 * (np.linspace(0.5, -0.5, x.size) / 0.6)
        for col, row in zip(x, top, strict=True):
            masks[i, round(row) :, col] = True
    measured = measure_sloshing(masks, fps)
    assert measured.frequency_hz == pytest.approx(1.1, rel=0.05)
    assert measured.oscillating
    assert not math.isnan(measured.late_early_ratio) and measured.late_early_ratio < 0.3


def test_mango_needs_its_low_shear_factor(mask_videos_dir):
    # Without the low-shear factor a 55 cP Newtonian fluid still sloshes visibly,
    # unlike the real mango juice: the factor is what the calibration rests on.
    from visclab.sim.calibration import REAL_VIDEO_FLUIDS, measure_mask_video, simulate_push_masks

    real = measure_mask_video(mask_videos_dir / REAL_VIDEO_FLUIDS["mango_juice"])
    masks, fps = simulate_push_masks(55.0, 1050.0)
    newtonian = measure_sloshing(masks, fps)
    assert newtonian.oscillating and not real.oscillating


def test_first_swing_retention_of_a_damped_cosine_is_its_half_period_decay():
    """A mode released at its extreme: the next half-swing keeps e^(−ζπ/√(1−ζ²))."""
    fps, frequency_hz, zeta = 30.0, 1.0, 0.1
    t = np.arange(150) / fps
    omega = 2 * np.pi * frequency_hz
    tilt = np.exp(-zeta * omega * t) * np.cos(omega * np.sqrt(1 - zeta**2) * t)
    expected = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert first_swing_retention(tilt) == pytest.approx(expected, rel=0.03)


FINITE_TILTS = arrays(
    np.float64,
    st.integers(FIRST_SWING_SEARCH_FRAMES + FIRST_SWING_PERIOD_FRAMES, 160),
    elements=st.integers(-(10**6), 10**6).map(lambda k: k * 1e-6),  # no subnormals to scale
)


@given(tilt=FINITE_TILTS, scale=st.floats(1e-3, 1e3))
def test_first_swing_retention_ignores_the_sign_and_the_scale_of_the_tilt(tilt, scale):
    kept = first_swing_retention(tilt)
    if math.isnan(kept):
        assert not np.abs(tilt[:FIRST_SWING_SEARCH_FRAMES]).max() > 0
        return
    assert kept >= 0.0
    assert first_swing_retention(-tilt) == pytest.approx(kept, rel=1e-9, abs=1e-12)
    assert first_swing_retention(scale * tilt) == pytest.approx(kept, rel=1e-9, abs=1e-12)


def test_first_swing_retention_is_nan_for_a_short_or_still_series():
    short = np.ones(FIRST_SWING_SEARCH_FRAMES + FIRST_SWING_PERIOD_FRAMES - 1)
    assert math.isnan(first_swing_retention(short))
    assert math.isnan(first_swing_retention(np.zeros(150)))
