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

``--case spans``: the clip head's surface motion (``surface_motion_percent`` over the five
spans of ``MOTION_STARTS``) of each real mask video against ``--repetitions`` recordings of each
class as the demo records them (``sim.recorded_masks``, drawn log-uniformly in the class's
range), and the class whose simulated videos lie nearest each real one (Mahalanobis
distance of the spans' logs under the classes' pooled covariance): what the motion alone
names each real video.

``--case crossover``: the choice of docs/sim.md, "The thick fluid oscillates": the 224 cP
level on the calibration's masks (frequency, early RMS) for each Womersley crossover
Wo*, and, at the calibrated Wo*, the still classes' asymmetry over frames 0–49 and whether
they oscillate for each low-shear factor (``visclab.sim.calibration``'s measures at the
class's low end).

``--case law``: the choice of docs/sim.md, "The first swing keeps its energy": for the
former law (ζ₀ 0.01, c_nl 0.4, Wo* 12, a 1.0 s push) and the calibrated one, the share of
the push's swing the next half-swing keeps (``calibration.first_swing_retention``) at 1 and
25 cP, against the real water, coffee and oil videos, and d′ of neighbouring glycerol levels
(``calibration.glycerol_level_separations``, ``--repetitions`` seeds per level).

Run: ``.venv/bin/python benchmarks/bench_sim_decay.py --case decay`` (~40 s),
``--case nuisances [--repetitions 24]`` (~2 min), ``--case spans [--repetitions 10]``
(~1 min), ``--case crossover`` (~10 s) or ``--case law [--repetitions 24]`` (~6 min).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from pathlib import Path

import numpy as np

DEFAULT_VIDEOS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "vid2visc-masks"
FIT_FRAMES = 120
FPS = 30.0
REAL_PIECE_FRACTION = 0.2  # ProcessingConfig.mask_piece_fraction's default
CROSSOVERS = (24.0, 16.0, 14.0, 12.0, 10.0)
FACTORS = {
    "dish_soap": (1.0, 2.0, 3.0, 3.5, 4.0, 4.5, 4.75, 5.0, 6.0),
    "mango_juice": (4.0, 8.0, 12.0, 16.0, 18.0, 19.0, 19.5, 20.0, 30.0),
}
FORMER_LAW = {"zeta_floor": 0.01, "amplitude_gain": 0.4, "womersley_crossover": 12.0}
FORMER_PUSH_DURATION_S = 1.0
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


def spans_case(videos: Path, repetitions: int) -> None:
    from visclab.fluids import FLUID_CLASSES
    from visclab.masks.blobs import keep_fluid_strip_clip
    from visclab.masks.surface import surface_motion_percent
    from visclab.sim.calibration import REAL_VIDEO_FLUIDS, read_mask_video
    from visclab.sim.recorded_masks import simulate_recorded_masks

    rng = np.random.default_rng(5)
    simulated = {}
    for fluid, entry in FLUID_CLASSES.items():
        low, high = entry.viscosity_range_cp
        rows = []
        for repetition in range(repetitions):
            viscosity_cp = float(np.exp(rng.uniform(np.log(low), np.log(high))))
            masks = simulate_recorded_masks(
                fluid, viscosity_cp, entry.density_kg_m3, seed=7, repetition=repetition
            )
            rows.append(np.log(surface_motion_percent(masks)))
        simulated[fluid] = np.asarray(rows)
    pooled = sum(np.cov(rows.T) for rows in simulated.values()) / len(simulated)
    inverse = np.linalg.inv(pooled + 1e-6 * np.eye(pooled.shape[0]))
    print("spans (asymmetry %, frames 0–49, 25–74, 50–99, 75–124, 100–149)")
    for fluid, rows in simulated.items():
        spans = " / ".join(f"{v:.2f}" for v in np.exp(rows.mean(axis=0)))
        print(f"  sim  {fluid:12s} {spans}")
    for fluid, name in REAL_VIDEO_FLUIDS.items():
        masks, _fps = read_mask_video(videos / name, 150)
        real = np.log(surface_motion_percent(keep_fluid_strip_clip(masks, REAL_PIECE_FRACTION)))
        gaps = {other: real - rows.mean(axis=0) for other, rows in simulated.items()}
        distance = {other: float(np.sqrt(gap @ inverse @ gap)) for other, gap in gaps.items()}
        nearest = min(distance, key=distance.__getitem__)
        spans = " / ".join(f"{v:.2f}" for v in np.exp(real))
        print(f"  real {fluid:12s} {spans}   nearest: {nearest} ({distance[nearest]:.1f})")


def crossover_case() -> None:
    from visclab import fluids
    from visclab.sim.calibration import (
        measure_sloshing,
        representative_viscosity_cp,
        simulate_push_masks,
        simulated_asymmetry_percent,
    )
    from visclab.sim.sloshing import DampingLaw

    thick = fluids.label_for_glycerol(90, "wt", 20.0)
    for crossover in CROSSOVERS:
        law = DampingLaw(womersley_crossover=crossover)
        masks, fps = simulate_push_masks(thick.viscosity_cp, thick.density_kg_m3, damping=law)
        measured = measure_sloshing(masks, fps)
        print(
            f"Wo* {crossover:4g}: 224 cP f {measured.frequency_hz:.3f} Hz, "
            f"early RMS {measured.early_rms:.4f}",
            flush=True,
        )
    calibrated = dict(fluids.FLUID_CLASSES)
    try:
        for fluid, factors in FACTORS.items():
            viscosity_cp, density = representative_viscosity_cp(fluid)
            for factor in factors:
                fluids.FLUID_CLASSES[fluid] = dataclasses.replace(
                    calibrated[fluid], low_shear_viscosity_factor=factor
                )
                masks, fps = simulate_push_masks(viscosity_cp, density, fluid_class=fluid)
                measured = measure_sloshing(masks, fps)
                asymmetry = simulated_asymmetry_percent(viscosity_cp, density, fluid_class=fluid)
                state = "oscillates" if measured.oscillating else "still"
                print(
                    f"{fluid} × {factor:g}: asymmetry {asymmetry:.2f} %, {state} "
                    f"(early RMS {measured.early_rms:.4f})",
                    flush=True,
                )
    finally:
        fluids.FLUID_CLASSES.update(calibrated)


def law_case(videos: Path, repetitions: int) -> None:
    from visclab.formats.protocol import DEFAULT_PUSH_DURATION_S
    from visclab.sim.calibration import (
        GLYCEROL_REGRESSION_WT_PERCENT,
        first_swing_retention,
        glycerol_level_separations,
        measure_mask_video,
        measure_sloshing,
        simulate_push_masks,
    )
    from visclab.sim.sloshing import DampingLaw

    for name in ("water_10_Masks.avi", "coffee_02_Masks.avi", "oil_04_Masks.avi"):
        kept = first_swing_retention(measure_mask_video(videos / name).tilt)
        print(f"real {name}: the first swing keeps {kept:.2f}", flush=True)
    laws = (
        ("former", DampingLaw(**FORMER_LAW), FORMER_PUSH_DURATION_S),
        ("calibrated", DampingLaw(), DEFAULT_PUSH_DURATION_S),
    )
    for label, law, push_s in laws:
        for fluid, viscosity_cp, density in (("water", 1.0, 998.0), ("oil", 25.0, 915.0)):
            masks, fps = simulate_push_masks(
                viscosity_cp, density, push_duration_s=push_s, damping=law, fluid_class=fluid
            )
            kept = first_swing_retention(measure_sloshing(masks, fps).tilt)
            print(f"{label} ({push_s:g} s push) {fluid}: the first swing keeps {kept:.2f}")
        separations = glycerol_level_separations(
            GLYCEROL_REGRESSION_WT_PERCENT, law, repetitions=repetitions, push_duration_s=push_s
        )
        pairs = itertools.pairwise(GLYCEROL_REGRESSION_WT_PERCENT)
        cells = "  ".join(f"{a}–{b}: {d:.2f}" for (a, b), d in zip(pairs, separations, strict=True))
        print(f"{label}: d′ {cells}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--case", choices=("decay", "nuisances", "spans", "crossover", "law"), required=True
    )
    parser.add_argument("--videos", type=Path, default=DEFAULT_VIDEOS)
    parser.add_argument("--repetitions", type=int, default=24)
    args = parser.parse_args()
    if args.case == "decay":
        decay_case(args.videos)
    elif args.case == "spans":
        spans_case(args.videos, args.repetitions)
    elif args.case == "crossover":
        crossover_case()
    elif args.case == "law":
        law_case(args.videos, args.repetitions)
    else:
        nuisances_case(args.repetitions)


if __name__ == "__main__":
    main()
