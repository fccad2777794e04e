"""Benchmark: how the fluid's rocking decays, real against simulated, and what blurs the
thin glycerol levels (issue 42; docs/sim.md, "The thin fluids' decay").

``--case decay``: a damped sinusoid A e^(−σt) cos(2πft + φ) + c fitted to the surface
asymmetry series (frames 0–119) of each real mask video (as ``visclab process`` imports
it) and of the nominal lab's default push at 640 × 480 at the class's low end, with the
calibrated damping law and, side by side, the previous one (ζ₀ 0.06, c_nl 0.35).

``--case nuisances``: d′ (``class_overlap.separation``) of 20 against 30 wt % glycerol on
the five 50-frame spans (``calibration.glycerol_level_separations``: true 480 × 360 masks
with the demo's nuisances), ``--repetitions`` seeds per level, with each group of nuisances
held at its nominal value in turn.

Run: ``.venv/bin/python benchmarks/bench_sim_decay.py --case decay`` (~40 s) or
``--case nuisances [--repetitions 24]`` (~2 min).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

DEFAULT_VIDEOS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "vid2visc-masks"
FIT_FRAMES = 120
FPS = 30.0
REAL_PIECE_FRACTION = 0.2  # ProcessingConfig.mask_piece_fraction's default
HELD = {
    "none": {},
    "the fill": {"fill_factor": 1.0},
    "the placement": {"placement_dx_m": 0.0, "placement_dz_m": 0.0, "placement_angle_rad": 0.0},
    "the outline jitter": {"outline_jitter_m": 0.0},
    "the outline shape": {
        "edge_softness_m": 0.0,
        "outline_bump_m": 0.0,
        "grasp_bulge_m": 0.0,
        "bottom_rise_m": 0.0,
    },
    "the outline wander": {"outline_wander_m": 0.0},
}
HELD["the whole outline model"] = {
    **HELD["the outline jitter"],
    **HELD["the outline shape"],
    **HELD["the outline wander"],
}


def asymmetry_series_percent(masks: np.ndarray) -> np.ndarray:
    from visclab.masks.surface import surface_asymmetry

    measured = surface_asymmetry(masks, 0, FIT_FRAMES)
    return 100.0 * measured.difference_px / measured.strip_length_px


def fit_decay(series: np.ndarray) -> tuple[float, float, float]:
    """(σ 1/s, f Hz, ζ) of the best damped sinusoid over three starting frequencies."""
    from scipy.optimize import curve_fit

    t_s = np.arange(series.size) / FPS

    def model(t, amplitude, sigma, frequency, phase, offset):
        return amplitude * np.exp(-sigma * t) * np.cos(2 * np.pi * frequency * t + phase) + offset

    best, best_residual = None, np.inf
    for start_hz in (0.8, 1.0, 1.2):
        try:
            start = [np.ptp(series) / 2, 0.5, start_hz, 0, 0]
            p, _ = curve_fit(model, t_s, series, p0=start, maxfev=20000)
        except RuntimeError:
            continue
        residual = float(np.sqrt(np.mean((series - model(t_s, *p)) ** 2)))
        if residual < best_residual:
            best, best_residual = p, residual
    if best is None:
        return np.nan, np.nan, np.nan
    sigma, frequency = float(best[1]), abs(float(best[2]))
    return sigma, frequency, sigma / (2 * np.pi * frequency)


def decay_case(videos: Path) -> None:
    from visclab.masks.blobs import keep_fluid_strip_clip
    from visclab.sim.calibration import (
        REAL_VIDEO_FLUIDS,
        read_mask_video,
        representative_viscosity_cp,
        simulate_push_masks,
    )
    from visclab.sim.sloshing import DampingLaw

    laws = {
        "now": DampingLaw(),
        "before": DampingLaw(zeta_floor=0.06, amplitude_gain=0.35, womersley_gain=0.0),
    }
    print("fluid          real σ (1/s) / ζ    " + "    ".join(f"sim {n} σ / ζ" for n in laws))
    for fluid, name in REAL_VIDEO_FLUIDS.items():
        masks, _fps = read_mask_video(videos / name, FIT_FRAMES)
        real = fit_decay(
            asymmetry_series_percent(keep_fluid_strip_clip(masks, REAL_PIECE_FRACTION))
        )
        viscosity_cp, density = representative_viscosity_cp(fluid)
        simulated = []
        for law in laws.values():
            sim_masks, _fps = simulate_push_masks(
                viscosity_cp, density, fluid_class=fluid, resolution=(640, 480), damping=law
            )
            simulated.append(fit_decay(asymmetry_series_percent(sim_masks)))
        cells = "    ".join(f"{s[0]:.2f} / {s[2]:.3f}" for s in simulated)
        print(f"{fluid:12s}   {real[0]:.2f} / {real[2]:.3f}        {cells}")


def nuisances_case(repetitions: int) -> None:
    import visclab.sim.config as sim_config
    from visclab.sim.calibration import glycerol_level_separations

    draw = sim_config.Nuisances.draw.__func__  # type: ignore[attr-defined]
    try:
        for held, values in HELD.items():

            def held_draw(cls, config, values=values):
                return dataclasses.replace(draw(cls, config), **values)

            sim_config.Nuisances.draw = classmethod(held_draw)  # type: ignore[method-assign]
            d_prime = glycerol_level_separations((20, 30), repetitions=repetitions)[0]
            print(f"held: {held:26s} d′ 20–30 wt % {d_prime:.2f}", flush=True)
    finally:
        sim_config.Nuisances.draw = classmethod(draw)  # type: ignore[method-assign]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--case", choices=("decay", "nuisances"), required=True)
    parser.add_argument("--videos", type=Path, default=DEFAULT_VIDEOS)
    parser.add_argument("--repetitions", type=int, default=24)
    args = parser.parse_args()
    if args.case == "decay":
        decay_case(args.videos)
    else:
        nuisances_case(args.repetitions)


if __name__ == "__main__":
    main()
