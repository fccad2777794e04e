"""The Womersley-regime friction of the calibrated lab's viscous modes, and the figures of
issue 42 item 3 that docs/sim.md reports ("The fluid's late motion and the thick fluid's
frequency", "The thick fluid oscillates")."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.stats import spearmanr

from visclab.fluids import label_for_glycerol
from visclab.sim.calibration import (
    FREQUENCY_TOLERANCE,
    GLYCEROL_REGRESSION_WT_PERCENT,
    first_swing_retention,
    glycerol_level_separations,
    glycerol_sloshing,
    measure_mask_video,
    measure_sloshing,
    simulate_push_masks,
)
from visclab.sim.class_overlap import SEPARABLE_D_PRIME
from visclab.sim.config import SimConfig
from visclab.sim.lab import SimLab
from visclab.sim.sloshing import DampingLaw, womersley_number, womersley_root

CALIBRATED = DampingLaw()
THIN_LAYER = DampingLaw(womersley_gain=0.0)
"""The thin-layer law alone: the calibrated lab until the thick fluid was made to oscillate."""
REAL_THICK_GLYCEROL_FREQUENCY_HZ = 0.94
"""Issue 42: the real 234.6 cP (90 wt %) glycerol video's dominant frequency."""
REAL_LATE_EARLY_SPAN = (0.04, 0.13)
"""Issue 42: the real glycerol videos' late/early ratio at 2.5–23 cP."""


def _geometry():
    return SimLab(SimConfig(nuisance_scale=0.0, start_time_ns=0)).geometry


def _nu(percent: int) -> float:
    label = label_for_glycerol(percent, "wt", 20.0)
    return label.viscosity_cp * 1e-3 / label.density_kg_m3


def test_the_womersley_root_has_the_stokes_layer_limit():
    """Thin boundary layer (Wo ≫ 1): c × the laminar bottom layer's δ/(4h), in the damping
    and, as a displacement thickness, in the frequency (first order in δ/h)."""
    depth, omega, nu, gain = 0.02, 7.0, 1e-7, 2.0
    delta = math.sqrt(2 * nu / omega)
    ratio, zeta = womersley_root(depth, omega, nu, gain)
    assert zeta == pytest.approx(gain * delta / (4 * depth), rel=0.03)
    assert 1 - ratio == pytest.approx(gain * delta / (4 * depth), rel=0.05)


def test_the_womersley_friction_rises_with_viscosity():
    zetas = [womersley_root(0.02, 7.0, nu, 2.0)[1] for nu in np.geomspace(1e-6, 1e-3, 12)]
    assert all(b > a for a, b in itertools.pairwise(zetas))


def test_the_calibrated_lab_keeps_the_thin_layer_law_up_to_60_wt_percent():
    """Up to 60 wt % the first mode keeps the thin-layer law bit for bit; the 70 wt % level
    (Wo 12.7) and the 90 wt % one (Wo 4.2) take the Womersley friction, which drops the
    thin-layer law's double count: less damping, the most at 90 wt %."""
    geometry = _geometry()
    h = geometry.equivalent_depth_m
    for percent in GLYCEROL_REGRESSION_WT_PERCENT:
        nu = _nu(percent)
        omega = THIN_LAYER.omega_rad_s(geometry, 1, nu)
        zeta = THIN_LAYER.zeta(nu, omega, geometry.wavenumber(1), h)
        assert THIN_LAYER.mode(geometry, 1, nu) == (omega, zeta)
        if percent <= 60:
            assert womersley_number(h, omega, nu) >= CALIBRATED.womersley_crossover
            assert CALIBRATED.mode(geometry, 1, nu) == (omega, zeta)
        elif percent == 70:
            assert zeta / 2 < CALIBRATED.mode(geometry, 1, nu)[1] < zeta
        else:
            assert CALIBRATED.mode(geometry, 1, nu)[1] < zeta / 2


def test_the_womersley_regime_changes_only_modes_below_the_crossover_and_is_continuous():
    geometry = _geometry()
    h = geometry.equivalent_depth_m
    for n in (1, 3, 5):
        for percent in GLYCEROL_REGRESSION_WT_PERCENT:
            nu = _nu(percent)
            wo = womersley_number(h, THIN_LAYER.omega_rad_s(geometry, n, nu), nu)
            if wo >= CALIBRATED.womersley_crossover:
                assert CALIBRATED.mode(geometry, n, nu) == THIN_LAYER.mode(geometry, n, nu)
        nu_star = geometry.omega_rad_s(n) * (h / CALIBRATED.womersley_crossover) ** 2
        above = CALIBRATED.mode(geometry, n, nu_star * 0.999)
        below = CALIBRATED.mode(geometry, n, nu_star * 1.001)
        assert below == pytest.approx(above, rel=2e-3)
    # Damping rises and frequency falls with viscosity through the crossover, to 1000 cP.
    modes = [CALIBRATED.mode(geometry, 1, nu) for nu in np.geomspace(1e-6, 1e-3, 30)]
    assert all(b[1] > a[1] and b[0] <= a[0] for a, b in itertools.pairwise(modes))


def test_the_thickest_glycerol_oscillates_as_the_real_one():
    """Real 234.6 cP: 0.94 Hz. The calibrated lab's 224 cP level oscillates within the
    calibration's frequency tolerance of it; under the thin-layer law alone it is still."""
    label = label_for_glycerol(90, "wt", 20.0)
    masks, fps = simulate_push_masks(label.viscosity_cp, label.density_kg_m3)
    measured = measure_sloshing(masks, fps)
    assert measured.oscillating
    assert measured.frequency_hz == pytest.approx(
        REAL_THICK_GLYCEROL_FREQUENCY_HZ, rel=FREQUENCY_TOLERANCE
    )
    thin, fps = simulate_push_masks(label.viscosity_cp, label.density_kg_m3, damping=THIN_LAYER)
    assert not measure_sloshing(thin, fps).oscillating


def test_the_demo_masks_late_motion_lies_in_the_real_glycerol_span():
    """On the masks the lab makes now (the outline model on, nuisance_scale 1), the 2.5–23 cP
    levels' unfloored late/early lies in the real videos' 0.04–0.13: the outline's wander
    sets it, as the real segmentation's does (docs/sim.md)."""
    rows = glycerol_sloshing(nuisance_scale=1.0, seed=0)
    ratios = {cp: m.late_rms / m.early_rms for _wt, cp, m in rows if 2.0 < cp < 25.0}
    assert len(ratios) == 5
    low, high = REAL_LATE_EARLY_SPAN
    assert all(low <= r <= high for r in ratios.values()), ratios
    late = [m.late_rms for _wt, _cp, m in rows]
    assert spearmanr([cp for _wt, cp, _m in rows], late)[0] <= -0.95, late


@pytest.mark.slow
def test_the_calibrated_lab_keeps_40_50_and_60_wt_percent_separable():
    """40/50 and 50/60 wt % are above SEPARABLE_D_PRIME (8 seeded repetitions). The 50/60
    pair fell below it once the outline drew the bottle's profile and rose above it again
    with the thin fluids' decay refitted (docs/sim.md)."""
    separations = glycerol_level_separations((40, 50, 60), repetitions=8)
    assert min(separations) >= SEPARABLE_D_PRIME, separations


FIRST_SWING_TOLERANCE = 0.3
"""The sim's thin fluid may keep up to 30 % less of its first swing than the real ones."""


def test_the_thin_fluids_first_swing_keeps_its_energy_as_the_real_ones(mask_videos_dir):
    """Real water and coffee keep 0.75 and 0.72 of the push's swing in the next half-swing;
    the 1 cP sim keeps 0.54 (docs/sim.md, "The first swing keeps its energy"). The former
    law's bore damping (ζ₀ 0.01, c_nl 0.4, after a 1.0 s push) kept 0.39."""
    real = [
        first_swing_retention(measure_mask_video(mask_videos_dir / name).tilt)
        for name in ("water_10_Masks.avi", "coffee_02_Masks.avi")
    ]
    assert all(0.7 <= r <= 0.8 for r in real), real
    masks, fps = simulate_push_masks(1.0, 998.0, fluid_class="water")
    simulated = first_swing_retention(measure_sloshing(masks, fps).tilt)
    assert (1 - FIRST_SWING_TOLERANCE) * min(real) <= simulated <= max(real), (simulated, real)


@pytest.mark.slow
def test_the_thin_glycerol_levels_separate():
    """0/20, 20/30 and 30/40 wt % are above SEPARABLE_D_PRIME (8 seeded repetitions; the
    former law read 2.34 / 1.62 / 2.36, and 24 repetitions read 2.80 / 2.15 / 2.99 now)."""
    separations = glycerol_level_separations((0, 20, 30, 40), repetitions=8)
    assert min(separations) >= SEPARABLE_D_PRIME, separations
