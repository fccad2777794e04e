"""The Womersley-regime friction (a candidate damping law, off in the calibrated lab) and
the figures of issue 42 item 3 that docs/sim.md reports ("The fluid's late motion and the
thick fluid's frequency")."""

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
    glycerol_level_separations,
    glycerol_sloshing,
    measure_sloshing,
    pushed_lab,
    simulate_push_masks,
)
from visclab.sim.class_overlap import SEPARABLE_D_PRIME
from visclab.sim.config import SimConfig
from visclab.sim.lab import SimLab
from visclab.sim.sloshing import DampingLaw, womersley_number, womersley_root

WOMERSLEY_CANDIDATE = DampingLaw(womersley_gain=2.0)
"""The candidate of docs/sim.md, "The fluid's late motion and the thick fluid's frequency"."""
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


def test_the_calibrated_lab_keeps_the_thin_layer_law():
    geometry = _geometry()
    law = DampingLaw()
    for percent in GLYCEROL_REGRESSION_WT_PERCENT:
        nu = _nu(percent)
        omega = law.omega_rad_s(geometry, 1, nu)
        zeta = law.zeta(nu, omega, geometry.wavenumber(1), geometry.equivalent_depth_m)
        assert law.mode(geometry, 1, nu) == (omega, zeta)


def test_the_candidate_changes_only_modes_below_the_crossover_and_is_continuous():
    geometry = _geometry()
    h = geometry.equivalent_depth_m
    plain = DampingLaw()
    for n in (1, 3, 5):
        for percent in GLYCEROL_REGRESSION_WT_PERCENT:
            nu = _nu(percent)
            wo = womersley_number(h, plain.omega_rad_s(geometry, n, nu), nu)
            if wo >= WOMERSLEY_CANDIDATE.womersley_crossover:
                assert WOMERSLEY_CANDIDATE.mode(geometry, n, nu) == plain.mode(geometry, n, nu)
        nu_star = geometry.omega_rad_s(n) * (h / WOMERSLEY_CANDIDATE.womersley_crossover) ** 2
        above = WOMERSLEY_CANDIDATE.mode(geometry, n, nu_star * 0.999)
        below = WOMERSLEY_CANDIDATE.mode(geometry, n, nu_star * 1.001)
        assert below == pytest.approx(above, rel=2e-3)
    # The thin levels (0–50 wt %, first mode) are the calibrated lab's, bit for bit.
    for percent in (0, 20, 30, 40, 50):
        assert WOMERSLEY_CANDIDATE.mode(geometry, 1, _nu(percent)) == plain.mode(
            geometry, 1, _nu(percent)
        )
    # Damping rises and frequency falls with viscosity through the crossover, to 1000 cP.
    modes = [WOMERSLEY_CANDIDATE.mode(geometry, 1, nu) for nu in np.geomspace(1e-6, 1e-3, 30)]
    assert all(b[1] > a[1] and b[0] <= a[0] for a, b in itertools.pairwise(modes))


def test_the_candidate_lets_the_thickest_glycerol_oscillate_as_the_real_one():
    """Real 234.6 cP: 0.94 Hz. The candidate's 224 cP level oscillates within the
    calibration's frequency tolerance of it; the calibrated lab's is overdamped."""
    label = label_for_glycerol(90, "wt", 20.0)
    masks, fps = simulate_push_masks(
        label.viscosity_cp, label.density_kg_m3, damping=WOMERSLEY_CANDIDATE
    )
    measured = measure_sloshing(masks, fps)
    assert measured.oscillating
    assert measured.frequency_hz == pytest.approx(
        REAL_THICK_GLYCEROL_FREQUENCY_HZ, rel=FREQUENCY_TOLERANCE
    )


def _late_and_early_tilt_rms(percent: int, damping: DampingLaw | None) -> tuple[float, float]:
    """RMS of the true free surface's tilt 3–5 s and 0–1.5 s after the push end (rear
    quarter minus front quarter of the height profile over the bottle's length)."""
    label = label_for_glycerol(percent, "wt", 20.0)
    config = SimConfig(
        viscosity_cp=label.viscosity_cp,
        density_kg_m3=label.density_kg_m3,
        nuisance_scale=0.0,
        start_time_ns=0,
        width_px=64,
        height_px=48,
    )
    lab, push_end_ns = pushed_lab(SimLab(config, damping=damping))
    tilts = []
    for i in range(150):
        lab.advance_to(push_end_ns + i * config.frame_period_ns)
        x_m, height_m = lab.surface_profile()
        quarter = len(height_m) // 4
        tilts.append((height_m[:quarter].mean() - height_m[-quarter:].mean()) / np.ptp(x_m))
    tilts = np.asarray(tilts)
    return float(np.sqrt(np.mean(tilts[90:] ** 2))), float(np.sqrt(np.mean(tilts[:45] ** 2)))


def test_the_candidate_keeps_late_motion_falling_and_moves_the_mid_levels_more():
    levels = GLYCEROL_REGRESSION_WT_PERCENT
    candidate = [_late_and_early_tilt_rms(p, WOMERSLEY_CANDIDATE)[0] for p in levels]
    assert all(b < a for a, b in itertools.pairwise(candidate)), candidate
    assert spearmanr(levels, candidate)[0] <= -0.95
    # Measured 38×: the issue asks ≥ 5×.
    assert candidate[0] >= 5 * candidate[-1], candidate
    # Measured 1.8× (60 wt %) and 7× (70 wt %) the calibrated lab's late motion: the
    # direction of the real videos' gap (docs/sim.md); the bounds leave room for the step.
    calibrated = [_late_and_early_tilt_rms(p, None)[0] for p in (60, 70)]
    assert candidate[levels.index(60)] >= 1.5 * calibrated[0]
    assert candidate[levels.index(70)] >= 3.0 * calibrated[1]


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
def test_the_candidate_keeps_40_and_50_wt_percent_separable():
    """40/50 wt % is above SEPARABLE_D_PRIME in the calibrated lab; the candidate keeps it
    above (8 seeded repetitions; 0–40 wt % are unchanged, see the crossover test). Its
    50/60 wt % fell below it once the outline drew the bottle's profile (docs/sim.md)."""
    separations = glycerol_level_separations((40, 50), WOMERSLEY_CANDIDATE, repetitions=8)
    assert min(separations) >= SEPARABLE_D_PRIME, separations
