"""The simulated lab's masks against the real ones, and its late motion (issue 42).

The real videos' statistics are re-measured when ../shared/data/vid2visc-masks is present
(skips otherwise); the simulated recordings run without them.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from visclab.fluids import label_for_fluid, label_for_glycerol
from visclab.masks.blobs import keep_fluid_strip_clip
from visclab.masks.surface import surface_asymmetry
from visclab.sim.calibration import (
    GLYCEROL_REGRESSION_WT_PERCENT,
    REAL_VIDEO_FLUIDS,
    measure_sloshing,
    pushed_lab,
    read_mask_video,
    representative_viscosity_cp,
    simulate_push_masks,
)
from visclab.sim.config import BOTTLE_INNER_LENGTH_M, Nuisances, SimConfig
from visclab.sim.lab import SimLab
from visclab.sim.mask_statistics import (
    CLIP_FRAMES,
    REAL_MEAN_FILL_RATIO,
    REAL_MEAN_RAGGEDNESS,
    REAL_MEAN_SURFACE_JITTER_PERCENT,
    mask_statistics,
)
from visclab.sim.recorded_masks import simulate_recorded_masks
from visclab.sim.sloshing import DampingLaw

REAL_THICK_GLYCEROL_FREQUENCY_HZ = 0.94
"""Issue 42: the real 234.6 cP (90 wt %) glycerol video's dominant frequency."""


def _means(statistics: list) -> tuple[float, float, float]:
    return (
        float(np.mean([s.raggedness for s in statistics])),
        float(np.mean([s.surface_jitter_percent for s in statistics])),
        float(np.mean([s.fill_ratio for s in statistics])),
    )


def test_real_videos_give_the_recorded_statistics(mask_videos_dir):
    statistics = []
    for name in REAL_VIDEO_FLUIDS.values():
        masks, _fps = read_mask_video(mask_videos_dir / name, CLIP_FRAMES)
        statistics.append(mask_statistics(keep_fluid_strip_clip(masks, 0.2)))
    measured = _means(statistics)
    recorded = (REAL_MEAN_RAGGEDNESS, REAL_MEAN_SURFACE_JITTER_PERCENT, REAL_MEAN_FILL_RATIO)
    assert measured == pytest.approx(recorded, abs=1e-3)


def test_recorded_sim_masks_have_the_real_outline():
    """One recording per fluid, as the demo records and segments it: the outline's
    statistics lie near the real videos' means (the calibration of the outline nuisances)."""
    statistics = []
    for index, fluid in enumerate(REAL_VIDEO_FLUIDS):
        label = label_for_fluid(fluid, np.random.default_rng(index))
        masks = simulate_recorded_masks(
            fluid, label.viscosity_cp, label.density_kg_m3, seed=index, repetition=index
        )
        statistics.append(mask_statistics(masks))
    raggedness, jitter, fill = _means(statistics)
    assert raggedness == pytest.approx(REAL_MEAN_RAGGEDNESS, rel=0.5)
    assert jitter == pytest.approx(REAL_MEAN_SURFACE_JITTER_PERCENT, rel=0.35)
    assert fill == pytest.approx(REAL_MEAN_FILL_RATIO, abs=0.06)


def test_the_nominal_lab_draws_a_clean_outline():
    nominal = Nuisances.draw(SimConfig(nuisance_scale=0.0, start_time_ns=0))
    assert nominal.edge_softness_m == nominal.outline_bump_m == 0.0
    assert nominal.outline_jitter_m == nominal.outline_wander_m == 0.0
    drawn = Nuisances.draw(SimConfig(nuisance_scale=1.0, start_time_ns=0))  # on by default
    assert drawn.outline_bump_m > 0 and drawn.outline_wander_m > 0
    clean = Nuisances.draw(SimConfig(nuisance_scale=1.0, outline_scale=0.0, start_time_ns=0))
    assert clean.edge_softness_m == clean.outline_bump_m == 0.0
    assert clean.exposure_gain == drawn.exposure_gain  # the other draws keep their values


def _late_tilt_rms(viscosity_cp: float, density_kg_m3: float) -> float:
    """RMS of the true free surface's tilt 3–5 s after the push end (rear quarter minus
    front quarter of the height profile, over the bottle's length): the fluid's own
    motion, no pixels."""
    lab, push_end_ns = pushed_lab(
        SimLab(
            SimConfig(
                viscosity_cp=viscosity_cp,
                density_kg_m3=density_kg_m3,
                nuisance_scale=0.0,
                start_time_ns=0,
                width_px=64,
                height_px=48,
            )
        )
    )
    tilts = []
    for i in range(90, 150):
        lab.advance_to(push_end_ns + i * 33_333_333)
        x_m, height_m = lab.surface_profile()
        quarter = len(height_m) // 4
        tilts.append((height_m[:quarter].mean() - height_m[-quarter:].mean()) / np.ptp(x_m))
    return float(np.sqrt(np.mean(np.square(tilts))))


def test_late_motion_falls_with_viscosity_across_the_glycerol_levels():
    levels = [label_for_glycerol(p, "wt", 20.0) for p in GLYCEROL_REGRESSION_WT_PERCENT]
    late = [_late_tilt_rms(label.viscosity_cp, label.density_kg_m3) for label in levels]
    rho = spearmanr([label.viscosity_cp for label in levels], late)[0]
    assert rho <= -0.95, late
    assert late[0] >= 5 * late[-1], late


MID_CLIP_TOLERANCE = 0.35
"""The sim's mid-clip asymmetry within ±35 % of each real thin fluid's, as the calibration
holds the early one (``ASYMMETRY_TOLERANCE``)."""


def test_the_thin_fluids_rock_mid_clip_as_long_as_the_real_ones(mask_videos_dir):
    """Frames 50–99 after the push: the sim's 1 cP fluid (water's viscosity and the low end
    of coffee's range) rocks within ±35 % of the real water and coffee videos (docs/sim.md,
    "The thin fluids' decay"). 640 × 480 gives the sim's strip about the real strips'
    275–320 px; at 320 × 240 the rounding of the surface to whole rows adds its own
    rocking."""
    start, frames = 50, 50
    viscosity_cp, density_kg_m3 = representative_viscosity_cp("water")
    masks, _fps = simulate_push_masks(
        viscosity_cp,
        density_kg_m3,
        seconds_after_push=(start + frames + 1) / 30.0,
        resolution=(640, 480),
    )
    simulated = surface_asymmetry(masks, start, frames).percent
    for fluid in ("water", "coffee"):
        real_masks, _fps = read_mask_video(mask_videos_dir / REAL_VIDEO_FLUIDS[fluid], 150)
        real = surface_asymmetry(keep_fluid_strip_clip(real_masks, 0.2), start, frames).percent
        assert simulated == pytest.approx(real, rel=MID_CLIP_TOLERANCE), (fluid, real, simulated)


CANDIDATE_LAW = DampingLaw(
    zeta_floor=0.078,
    boundary_layer_gain=0.8,
    bulk_viscous_gain=1.0,
    stokes_depth_gain=0.7,
    womersley_gain=0.0,
)
"""The candidate damping law of docs/sim.md, "The fluid's late motion and the thick
fluid's frequency" (not the calibrated lab's)."""


def test_the_stokes_layer_lowers_a_viscous_fluids_frequency():
    geometry = SimLab(SimConfig(nuisance_scale=0.0, start_time_ns=0)).geometry
    plain = DampingLaw()
    nu_m2_s = 223.7e-3 / 1235.0
    assert plain.omega_rad_s(geometry, 1, nu_m2_s) == geometry.omega_rad_s(1)
    lowered = CANDIDATE_LAW.omega_rad_s(geometry, 1, nu_m2_s)
    water = CANDIDATE_LAW.omega_rad_s(geometry, 1, 1.0e-6)
    assert lowered < water < geometry.omega_rad_s(1)


def test_the_candidate_law_lets_the_thickest_glycerol_oscillate_as_the_real_one():
    """The issue's real 234.6 cP glycerol video oscillates at 0.94 Hz; the Stokes-depth
    candidate's 224 cP level is within 15 % of it (the calibrated lab's: test_womersley)."""
    label = label_for_glycerol(90, "wt", 20.0)
    masks, fps = simulate_push_masks(label.viscosity_cp, label.density_kg_m3, damping=CANDIDATE_LAW)
    measured = measure_sloshing(masks, fps)
    assert measured.oscillating
    assert measured.frequency_hz == pytest.approx(REAL_THICK_GLYCEROL_FREQUENCY_HZ, rel=0.15)


def test_the_outline_draws_the_bulge_at_the_hand_and_the_rising_bottom(monkeypatch):
    """The bottle's profile (docs/sim.md): against the same draws without it, the fluid at
    rest stands higher by the drawn bulge at the hand's column, and its bottom edge rises
    towards the cap end by the drawn rise; the base half of the bottom stays (to a pixel)."""
    import visclab.sim.config as sim_config

    config = SimConfig(width_px=640, height_px=480, seed=5, repetition=1, start_time_ns=0)
    with_profile = SimLab(config)
    monkeypatch.setattr(sim_config, "GRASP_BULGE_RANGE_M", (0.0, 0.0))
    monkeypatch.setattr(sim_config, "BOTTOM_RISE_RANGE_M", (0.0, 0.0))
    without = SimLab(config)
    drawn = with_profile.nuisances
    assert drawn.grasp_bulge_m > 0 and drawn.bottom_rise_m > 0
    assert without.nuisances.exposure_gain == drawn.exposure_gain  # the same other draws
    masks = [lab.true_fluid_mask() for lab in (with_profile, without)]
    camera = with_profile.renderer.camera
    px_per_m = camera.scale_px_per_m
    top = [np.argmax(m, axis=0).astype(int) for m in masks]
    bottom = [m.shape[0] - 1 - np.argmax(m[::-1], axis=0) for m in masks]
    wet = masks[0].any(axis=0) & masks[1].any(axis=0)
    raised = np.where(wet, top[1] - top[0], 0)  # rows the top stands higher
    hand_u, _ = camera.to_px(config.home_position_m[0], 0.0)
    centroid_u = float((np.arange(raised.size) * raised).sum() / raised.sum())
    assert abs(centroid_u - hand_u) <= 0.005 * px_per_m
    bulge_px = drawn.grasp_bulge_m * px_per_m
    assert 0.7 * bulge_px <= raised.max() <= bulge_px + 1
    centre_u, _ = camera.to_px(config.home_position_m[0] + drawn.placement_dx_m, 0.0)
    half_px = 0.5 * BOTTLE_INNER_LENGTH_M * px_per_m
    near_cap = round(centre_u + half_px - 0.01 * px_per_m)
    base_end, middle = centre_u - half_px + 0.02 * px_per_m, centre_u - 0.04 * px_per_m
    near_base = slice(round(base_end), round(middle))
    rise_px = bottom[1][near_cap] - bottom[0][near_cap]
    assert rise_px == pytest.approx(0.9 * drawn.bottom_rise_m * px_per_m, abs=1.5)
    # within the pixel that a 64-point bottom edge rasterises apart from a straight one
    assert np.abs(bottom[0][near_base] - bottom[1][near_base]).max() <= 1


SHORT_WAVE_SPANS = (
    "short_waves_early_percent",
    "short_waves_middle_percent",
    "short_waves_late_percent",
)


def test_recorded_sim_masks_have_the_real_short_waves(mask_videos_dir):
    """The segmentation's wobble along the surface (modes 2-4), strongest right after the
    push and calmer as the clip goes on: one recording per fluid as the demo records it,
    against the five real videos, span by span (docs/sim.md, "The surface's short waves")."""
    real, simulated = [], []
    for index, (fluid, name) in enumerate(REAL_VIDEO_FLUIDS.items()):
        masks, _fps = read_mask_video(mask_videos_dir / name, CLIP_FRAMES)
        real.append(mask_statistics(keep_fluid_strip_clip(masks, 0.2)))
        label = label_for_fluid(fluid, np.random.default_rng(index))
        recorded = simulate_recorded_masks(
            fluid, label.viscosity_cp, label.density_kg_m3, seed=index, repetition=index
        )
        simulated.append(mask_statistics(recorded))
    for span in SHORT_WAVE_SPANS:
        real_mean = np.mean([getattr(s, span) for s in real])
        sim_mean = np.mean([getattr(s, span) for s in simulated])
        assert sim_mean == pytest.approx(real_mean, rel=0.3), span
    early, late = (np.mean([getattr(s, span) for s in simulated]) for span in SHORT_WAVE_SPANS[::2])
    assert early > 2.5 * late


def test_the_wobble_grows_when_the_bottle_moves_and_calms_after():
    lab = SimLab(SimConfig(nuisance_scale=1.0, start_time_ns=0, width_px=160, height_px=120))
    assert lab.still_for_s() == float("inf")  # nothing has moved yet: the calm wobble
    lab, push_end_ns = pushed_lab(lab)
    lab.advance_to(push_end_ns)
    assert lab.still_for_s() < 0.2
    lab.render()  # the renderer draws its outline on its first frame
    eta = np.zeros_like(lab.renderer.surface_x_local_m)
    just_stopped = lab.renderer.drawn_elevation_m(eta, 7, lab.still_for_s())
    calm = lab.renderer.drawn_elevation_m(eta, 7, 10.0)
    settled = lab.renderer.drawn_elevation_m(eta, 7, float("inf"))
    fixed = settled - lab.renderer._waves_m[7]  # the same drawing without the waves
    assert np.std(just_stopped - fixed) > 4 * np.std(settled - fixed) > 0
    assert np.std(calm - fixed) == pytest.approx(np.std(settled - fixed), rel=0.01)
