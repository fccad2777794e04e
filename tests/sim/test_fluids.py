"""The fluid catalog against published values, and the `visclab fluids` command."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest

from visclab import fluids

# Glycerine Producers' Association (1963) / Segur (1953) table at 20 °C by wt %, which the
# paper uses as its regression labels. Cheng's (2008) correlation fits this table.
PAPER_LABELS_CP = {
    0: 1.005,
    20: 1.77,
    30: 2.50,
    40: 3.75,
    50: 6.05,
    60: 10.96,
    70: 22.94,
    90: 234.6,
}
# Measured densities at 20 °C, wt % -> kg/m³ (Glycerine Producers' Association 1963).
TABLE_DENSITIES = {0: 998.2, 20: 1047.0, 50: 1126.3, 80: 1208.5, 100: 1261.1}


@pytest.mark.parametrize(("percent", "published_cp"), sorted(PAPER_LABELS_CP.items()))
def test_glycerol_viscosity_matches_paper_labels_by_weight(percent: int, published_cp: float):
    # Cheng states ~2 % typical error, larger near pure glycerol: 5 % covers all 8 levels.
    value = fluids.glycerol_viscosity_cp(percent, "wt", 20.0)
    assert value == pytest.approx(published_cp, rel=0.05)


def test_labels_are_by_weight_not_volume():
    # 60 vol % is ~65 wt %: its viscosity is far from the paper's 60 % label.
    assert fluids.glycerol_viscosity_cp(60, "vol", 20.0) > 1.3 * PAPER_LABELS_CP[60]


@pytest.mark.parametrize(("percent", "density"), sorted(TABLE_DENSITIES.items()))
def test_glycerol_density_matches_table(percent: int, density: float):
    assert fluids.glycerol_density_kg_m3(percent, "wt", 20.0) == pytest.approx(density, abs=1.5)


def test_volume_percent_converts_through_densities():
    mass_fraction = fluids.glycerol_mass_fraction(50, "vol", 20.0)
    rho_g = fluids.pure_glycerol_density_kg_m3(20.0)
    rho_w = fluids.water_density_kg_m3(20.0)
    assert mass_fraction == pytest.approx(rho_g / (rho_g + rho_w))
    assert fluids.glycerol_mass_fraction(0, "vol", 20.0) == 0.0
    assert fluids.glycerol_mass_fraction(100, "vol", 20.0) == pytest.approx(1.0)


def test_viscosity_falls_with_temperature_and_rises_with_concentration():
    by_temperature = [fluids.glycerol_viscosity_cp(60, "wt", t) for t in (10, 20, 30, 40)]
    assert all(a > b for a, b in itertools.pairwise(by_temperature))
    by_percent = [fluids.glycerol_viscosity_cp(p, "wt", 20) for p in range(0, 101, 10)]
    assert all(a < b for a, b in itertools.pairwise(by_percent))
    # Water at 40 °C is 0.653 cP (CRC handbook).
    assert fluids.glycerol_viscosity_cp(0, "wt", 40.0) == pytest.approx(0.653, rel=0.02)


@pytest.mark.parametrize(
    ("percent", "basis", "temperature"),
    [(-1, "wt", 20), (101, "wt", 20), (50, "mol", 20), (50, "wt", 150)],
)
def test_bad_inputs_raise_catalog_error(percent: float, basis: str, temperature: float):
    with pytest.raises(fluids.FluidCatalogError):
        fluids.glycerol_viscosity_cp(percent, basis, temperature)  # type: ignore[arg-type]


def test_label_for_fluid_draws_within_range_and_is_seeded():
    for name, fluid in fluids.FLUID_CLASSES.items():
        low, high = fluid.viscosity_range_cp
        draws = [
            fluids.label_for_fluid(name, np.random.default_rng(s)).viscosity_cp for s in range(20)
        ]
        assert all(low <= d <= high for d in draws)
        if high > low:
            assert len(set(draws)) == 20
    a = fluids.label_for_fluid("coffee", np.random.default_rng(3))
    b = fluids.label_for_fluid("coffee", np.random.default_rng(3))
    assert a == b
    assert "coffee" in a.provenance
    with pytest.raises(fluids.FluidCatalogError, match="unknown fluid"):
        fluids.label_for_fluid("honey", np.random.default_rng(0))


def test_label_for_glycerol_names_its_inputs():
    label = fluids.label_for_glycerol(70, "wt", 20.0)
    assert label.viscosity_cp == pytest.approx(22.94, rel=0.05)
    assert "Cheng" in label.provenance and "70 wt" in label.provenance
    assert label.kinematic_viscosity_m2_s == pytest.approx(
        label.viscosity_cp * 1e-3 / label.density_kg_m3
    )


def _visclab(*args: str) -> subprocess.CompletedProcess[str]:
    code = "import sys; from visclab.cli import main; sys.argv = ['visclab', *sys.argv[1:]]; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=60
    )


def test_cli_fluids_lists_and_queries():
    listing = _visclab("fluids")
    assert listing.returncode == 0, listing.stderr
    for name in fluids.FLUID_CLASSES:
        assert name in listing.stdout
    query = _visclab("fluids", "glycerol", "60", "--basis", "wt", "--temperature", "20")
    assert query.returncode == 0, query.stderr
    assert "10.9" in query.stdout and "cP" in query.stdout and "Cheng" in query.stdout
    bad = _visclab("fluids", "glycerol", "60", "--basis", "mol")
    assert bad.returncode == 1
    assert "basis" in bad.stderr and "Traceback" not in bad.stderr
