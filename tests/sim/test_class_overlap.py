"""Where the classification fluids' ranges meet in the simulated lab (issue 11).

The zones are constants measured once (``OVERLAP_ZONES``); these tests re-measure the
separation on fewer repetitions at points well inside, at and well outside each zone, so
a change to the sim's physics or nuisances that moves an edge fails here.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from visclab.fluids import FLUID_CLASSES
from visclab.sim.class_overlap import (
    OVERLAP_ZONES,
    SEPARABLE_D_PRIME,
    OverlapZone,
    motion_features,
    separation,
    zone_of,
)

REPETITIONS = 10
# (fluid, well inside, well outside): d′ measured with 16 repetitions at the inside point
# is ≤ 1.8 and at the outside one ≥ 2.3 (docs/sim.md, "Where the classes meet" and "The
# thick fluid oscillates"); the edge itself lies between them.
PROBES = {
    "coffee": (1.2, 2.0),
    "mango_juice": (70.0, 55.0),
    "dish_soap": (350.0, 1200.0),  # beyond the class's 1000 cP: d′ there is 2.29
}


@pytest.mark.parametrize(
    "zone", [z for z in OVERLAP_ZONES if z.fluid in PROBES], ids=lambda zone: zone.fluid
)
def test_a_zone_is_where_the_neighbour_moves_alike(zone: OverlapZone):
    neighbour = motion_features(zone.neighbour, zone.neighbour_cp, repetitions=REPETITIONS)
    inside_cp, outside_cp = PROBES[zone.fluid]
    assert zone.contains(zone.fluid, inside_cp) and not zone.contains(zone.fluid, outside_cp)

    def d_prime(viscosity_cp: float) -> float:
        fluid = motion_features(zone.fluid, viscosity_cp, repetitions=REPETITIONS, seed=1000)
        return separation(neighbour, fluid)

    inside, outside = d_prime(inside_cp), d_prime(outside_cp)
    assert inside < SEPARABLE_D_PRIME < outside, (inside, outside)
    edge = zone.edge_cp
    assert min(inside_cp, outside_cp) < edge < max(inside_cp, outside_cp)


def test_separation_of_identical_samples_is_zero_and_grows_with_the_gap():
    rng = np.random.default_rng(0)
    sample = rng.normal(size=(40, 2))
    assert separation(sample, sample) == pytest.approx(0.0, abs=1e-9)
    assert separation(sample, sample + np.array([1.0, 0.0])) < separation(
        sample, sample + np.array([3.0, 0.0])
    )


def test_a_still_fluid_with_a_constant_feature_still_separates():
    """Dish soap's second span is all zeros: the pooled covariance must not be singular."""
    rng = np.random.default_rng(1)
    first = np.column_stack([rng.normal(0.7, 0.1, 16), np.zeros(16)])
    second = np.column_stack([rng.normal(1.0, 0.1, 16), np.zeros(16)])
    assert np.isfinite(separation(first, second)) and separation(first, second) > 2.0


@given(
    fluid=st.sampled_from(sorted(FLUID_CLASSES)),
    fraction=st.floats(min_value=0.0, max_value=1.0),
)
def test_zone_of_names_only_a_zone_holding_the_draw(fluid: str, fraction: float):
    low, high = FLUID_CLASSES[fluid].viscosity_range_cp
    viscosity_cp = float(np.exp(np.log(low) + fraction * (np.log(high) - np.log(low))))
    zone = zone_of(fluid, viscosity_cp)
    holding = [z for z in OVERLAP_ZONES if z.contains(fluid, viscosity_cp)]
    assert (zone is None) == (not holding)
    if zone is not None:
        assert zone.fluid == fluid and zone.low_cp <= viscosity_cp <= zone.high_cp


def test_zone_shares_are_the_log_uniform_fractions_of_each_range():
    shares = {z.fluid: z.share_of_draws for z in OVERLAP_ZONES}
    assert "water" not in shares
    assert shares["coffee"] == pytest.approx(np.log10(1.5))
    assert shares["mango_juice"] == pytest.approx(np.log(75 / 62) / np.log(75 / 55))
    assert all(0.0 < share <= 1.0 for share in shares.values())
