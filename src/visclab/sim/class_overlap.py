"""Where two classification fluids' viscosity ranges meet in the simulated lab.

The paper's ranges touch: coffee (1–10 cP) starts at water's 1 cP, and mango juice (55–75
cP) ends near dish soap's 300 cP once both are damped as the thicker fluids they are at the
low shear rates of sloshing (``FluidClass.low_shear_viscosity_factor``). Near those edges
the two fluids move alike, so no video model can tell them apart there; a video drawn
inside such a zone is measured to be out of the lab's physical reach, not a model's miss.

The measure: the surface's end-to-end rocking as the clip head reads it (the standard
deviation of the first standing wave, :func:`~visclab.masks.surface.surface_modes`)
over frames 0–49 and 50–99 after the push end, on true masks of the default push with the
demo's nuisances (480 × 360, ``nuisance_scale`` 1), over ``repetitions`` seeds per fluid;
the separation d′ is the Mahalanobis distance of the two fluids' means under their pooled
covariance. Below :data:`SEPARABLE_D_PRIME` a threshold between them errs on more than
16 % of videos (Φ(−d′/2) for two Gaussians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visclab.fluids import fluid_class
from visclab.masks.surface import wave_spans_percent
from visclab.sim.calibration import ASYMMETRY_FRAMES, simulate_push_masks

SEPARABLE_D_PRIME = 2.0
OVERLAP_RESOLUTION = (480, 360)
OVERLAP_REPETITIONS = 16
_SPANS_START_FRAMES = (0, ASYMMETRY_FRAMES)


@dataclass(frozen=True, slots=True)
class OverlapZone:
    """The draws of ``fluid`` within :data:`SEPARABLE_D_PRIME` of ``neighbour`` drawn at
    ``neighbour_cp`` (the neighbour's range edge nearest ``fluid``)."""

    fluid: str
    low_cp: float
    high_cp: float
    neighbour: str
    neighbour_cp: float

    def contains(self, fluid: str, viscosity_cp: float) -> bool:
        return fluid == self.fluid and self.low_cp <= viscosity_cp <= self.high_cp

    def explains(self, fluid: str, viscosity_cp: float, predicted: str) -> bool:
        """Whether taking this video for ``predicted`` is the zone's confusion: a draw in
        the zone named as the neighbour it moves like. (Water, always at 1 cP, has no zone
        of its own: most coffee draws lie far from it, so a head that weighs the classes
        right names a water video water.)"""
        return self.contains(fluid, viscosity_cp) and predicted == self.neighbour

    @property
    def share_of_draws(self) -> float:
        """The fraction of the class's log-uniform draws that fall in the zone."""
        low, high = fluid_class(self.fluid).viscosity_range_cp
        inside = np.log(min(self.high_cp, high)) - np.log(max(self.low_cp, low))
        return float(max(inside, 0.0) / np.log(high / low))

    @property
    def edge_cp(self) -> float:
        """The zone's boundary away from the neighbour, where d′ reaches
        :data:`SEPARABLE_D_PRIME`."""
        return self.low_cp if self.neighbour_cp >= self.high_cp else self.high_cp

    def text(self) -> str:
        return (
            f"{self.fluid} at {self.low_cp:g}–{self.high_cp:g} cP against {self.neighbour} "
            f"at {self.neighbour_cp:g} cP ({self.share_of_draws:.0%} of {self.fluid} draws)"
        )


# Each zone ends where d′ against the neighbour reaches SEPARABLE_D_PRIME, as measured
# (docs/sim.md, "Where the classes meet"); ``tests/sim/test_class_overlap.py`` holds the edges.
OVERLAP_ZONES = (
    OverlapZone("coffee", 1.0, 1.5, "water", 1.0),
    OverlapZone("mango_juice", 62.0, 75.0, "dish_soap", 300.0),
    OverlapZone("dish_soap", 300.0, 800.0, "mango_juice", 75.0),
)


def zone_of(fluid: str, viscosity_cp: float) -> OverlapZone | None:
    """The overlap zone a video of ``fluid`` drawn at ``viscosity_cp`` lies in, if any."""
    return next((z for z in OVERLAP_ZONES if z.contains(fluid, viscosity_cp)), None)


def motion_features(
    fluid: str, viscosity_cp: float, *, repetitions: int = OVERLAP_REPETITIONS, seed: int = 0
) -> np.ndarray:
    """(repetitions, 2) the first standing wave's standard deviation (% of the strip) over
    frames 0–49 and 50–99."""
    density = fluid_class(fluid).density_kg_m3
    frames = _SPANS_START_FRAMES[-1] + ASYMMETRY_FRAMES
    rows = []
    for repetition in range(repetitions):
        masks, _fps = simulate_push_masks(
            viscosity_cp,
            density,
            seconds_after_push=(frames + 1) / 30.0,
            resolution=OVERLAP_RESOLUTION,
            seed=seed + repetition,
            nuisance_scale=1.0,
            fluid_class=fluid,
        )
        spans = wave_spans_percent(masks[:frames], (1,), _SPANS_START_FRAMES, ASYMMETRY_FRAMES)
        rows.append(spans[:, 0])
    return np.asarray(rows)


def separation(first: np.ndarray, second: np.ndarray) -> float:
    """d′ of two (n, k) feature samples: the Mahalanobis distance of their means under
    the pooled covariance (a tiny ridge keeps a still fluid's constant feature usable)."""
    pooled = (np.cov(first.T) + np.cov(second.T)) / 2.0
    pooled = np.atleast_2d(pooled) + 1e-9 * np.eye(first.shape[1])
    difference = first.mean(axis=0) - second.mean(axis=0)
    return float(np.sqrt(difference @ np.linalg.solve(pooled, difference)))


def zone_edge_separation(
    zone: OverlapZone, viscosity_cp: float, *, repetitions: int = OVERLAP_REPETITIONS
) -> float:
    """d′ between ``zone.fluid`` at ``viscosity_cp`` and its neighbour at its edge."""
    neighbour = motion_features(zone.neighbour, zone.neighbour_cp, repetitions=repetitions)
    fluid = motion_features(zone.fluid, viscosity_cp, repetitions=repetitions, seed=1000)
    return separation(neighbour, fluid)
