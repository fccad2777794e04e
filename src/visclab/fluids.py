"""The fluid catalog: the paper's five fluids and glycerol–water solutions.

One module, used by the simulated lab (physical properties, dye colour) and by protocols
(viscosity labels with their provenance).

Glycerol–water mixtures follow Cheng (2008), *Ind. Eng. Chem. Res.* 47:3285, for the
viscosity, with the density model of Volk & Kähler (2018), *Exp. Fluids* 59:75 (volume
contraction and an updated pure-glycerol density). Cheng's formula takes the glycerol
**mass** fraction; a volume percent is converted to a mass fraction through the pure
component densities at the same temperature (the volume fraction of glycerol measured
before mixing, as a lab measures it with graduated cylinders).

The paper's regression labels (1.01, 1.77, 2.50, 3.75, 6.05, 10.96, 22.94, 234.6 cP at
20 °C) are Cheng's viscosities for 0, 20, 30, 40, 50, 60, 70 and 90 % glycerol by
**weight**, although the paper writes vol %. This module reproduces them to within 5 %
(see ``docs/sim.md`` for the per-level comparison).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from visclab.errors import VisclabError

ConcentrationBasis = Literal["wt", "vol"]

GLYCEROL_DYE_BGR: tuple[int, int, int] = (200, 80, 30)
"""The dye the lab uses for every transparent sample (blue food dye, BGR)."""

WATER_VISCOSITY_PROVENANCE = "Cheng (2008) pure-water term"
_MIN_TEMPERATURE_C = 0.0
_MAX_TEMPERATURE_C = 100.0


class FluidCatalogError(VisclabError):
    """An unknown fluid or an out-of-range concentration, basis or temperature."""


@dataclass(frozen=True, slots=True)
class FluidClass:
    """One of the paper's classification fluids.

    ``viscosity_range_cp`` is the range the paper gives for the class; a repetition draws
    its label within it (see :func:`label_for_fluid`).

    ``low_shear_viscosity_factor`` is the ratio of the fluid's apparent viscosity at the
    low shear rates of sloshing (~1–10 s⁻¹) to its nominal label. It is 1 for Newtonian
    fluids. Mango juice (a pulp suspension with a yield stress) and dish soap (a
    shear-thinning surfactant solution) barely move in the real videos, while a Newtonian
    234.6 cP glycerol still sloshes; so the simulated lab damps them as fluids
    ``low_shear_viscosity_factor`` times thicker (calibrated, see docs/sim.md). The label
    stays the nominal viscosity.
    """

    name: str
    viscosity_range_cp: tuple[float, float]
    density_kg_m3: float
    dye_bgr: tuple[int, int, int]
    description: str
    low_shear_viscosity_factor: float = 1.0


@dataclass(frozen=True, slots=True)
class ViscosityLabel:
    """A sample's dynamic viscosity and density, with where the numbers come from."""

    viscosity_cp: float
    density_kg_m3: float
    provenance: str

    @property
    def kinematic_viscosity_m2_s(self) -> float:
        return self.viscosity_cp * 1e-3 / self.density_kg_m3


FLUID_CLASSES: dict[str, FluidClass] = {
    "water": FluidClass(
        "water", (1.0, 1.0), 998.0, GLYCEROL_DYE_BGR, "tap water, dyed blue (paper: 1 cP)"
    ),
    "coffee": FluidClass(
        "coffee", (1.0, 10.0), 1010.0, (30, 55, 95), "brewed coffee, dark brown (1–10 cP)"
    ),
    "oil": FluidClass(
        "oil", (25.0, 30.0), 915.0, (40, 190, 225), "vegetable oil, golden yellow (25–30 cP)"
    ),
    "mango_juice": FluidClass(
        "mango_juice",
        (55.0, 75.0),
        1050.0,
        (20, 150, 245),
        "mango juice, orange (55–75 cP)",
        low_shear_viscosity_factor=19.5,
    ),
    "dish_soap": FluidClass(
        "dish_soap",
        (300.0, 1000.0),
        1030.0,
        (60, 170, 40),
        "dish soap, green (300–1000 cP)",
        low_shear_viscosity_factor=4.5,
    ),
}

_ALIASES = {"dish": "dish_soap", "soap": "dish_soap", "mango": "mango_juice"}


def fluid_class(name: str) -> FluidClass:
    """The catalog entry called ``name`` (aliases ``dish``, ``mango`` accepted)."""
    key = name.strip().lower().replace("-", "_").replace(" ", "_")
    key = _ALIASES.get(key, key)
    try:
        return FLUID_CLASSES[key]
    except KeyError:
        known = ", ".join(FLUID_CLASSES)
        raise FluidCatalogError(
            f"unknown fluid {name!r}: use one of {known}, or 'glycerol' with a concentration"
        ) from None


def _check_temperature(temperature_c: float) -> None:
    if not math.isfinite(temperature_c) or not (
        _MIN_TEMPERATURE_C <= temperature_c <= _MAX_TEMPERATURE_C
    ):
        raise FluidCatalogError(
            f"temperature {temperature_c} °C is outside the glycerol model's range "
            f"{_MIN_TEMPERATURE_C:g}–{_MAX_TEMPERATURE_C:g} °C: give a temperature in °C"
        )


def _check_percent(percent: float, basis: str) -> None:
    if basis not in ("wt", "vol"):
        raise FluidCatalogError(
            f"unknown concentration basis {basis!r}: use 'wt' (mass %) or 'vol' (volume %)"
        )
    if not math.isfinite(percent) or not (0.0 <= percent <= 100.0):
        raise FluidCatalogError(
            f"glycerol concentration {percent} % is outside 0–100 %: give a percent, not a fraction"
        )


def water_density_kg_m3(temperature_c: float) -> float:
    """Pure water (Volk & Kähler 2018, eq. 2)."""
    return 1000.0 * (1.0 - abs((temperature_c - 3.98) / 615.0) ** 1.71)


def pure_glycerol_density_kg_m3(temperature_c: float) -> float:
    """Pure glycerol (Volk & Kähler 2018, eq. 1: the update of Cheng's 1277 − 0.654 T)."""
    return 1273.0 - 0.612 * temperature_c


def water_viscosity_cp(temperature_c: float) -> float:
    """Pure water, Cheng (2008) eq. 6."""
    t = temperature_c
    return 1.790 * math.exp((-1230.0 - t) * t / (36100.0 + 360.0 * t))


def pure_glycerol_viscosity_cp(temperature_c: float) -> float:
    """Pure glycerol, Cheng (2008) eq. 5."""
    t = temperature_c
    return 12100.0 * math.exp((-1233.0 + t) * t / (9900.0 + 70.0 * t))


def glycerol_mass_fraction(
    percent: float, basis: ConcentrationBasis, temperature_c: float
) -> float:
    """Glycerol mass fraction (0–1) of a solution given in wt % or vol %.

    Volume percent means the glycerol volume over the sum of the component volumes
    before mixing, converted with the pure densities at ``temperature_c``.
    """
    _check_percent(percent, basis)
    _check_temperature(temperature_c)
    fraction = percent / 100.0
    if basis == "wt":
        return fraction
    rho_g = pure_glycerol_density_kg_m3(temperature_c)
    rho_w = water_density_kg_m3(temperature_c)
    return fraction * rho_g / (fraction * rho_g + (1.0 - fraction) * rho_w)


def glycerol_density_kg_m3(
    percent: float, basis: ConcentrationBasis = "wt", temperature_c: float = 20.0
) -> float:
    """Density of a glycerol–water solution, Volk & Kähler (2018) eqs. 3–5.

    The ideal (volume-additive) density is multiplied by the contraction factor
    κ = 1 + A·sin(Cm^1.31·π)^0.81 with A = 1.78e-6 T² − 1.82e-4 T + 1.41e-2.
    """
    mass_fraction = glycerol_mass_fraction(percent, basis, temperature_c)
    t = temperature_c
    rho_g = pure_glycerol_density_kg_m3(t)
    rho_w = water_density_kg_m3(t)
    ideal = 1.0 / (mass_fraction / rho_g + (1.0 - mass_fraction) / rho_w)
    a = 1.78e-6 * t * t - 1.82e-4 * t + 1.41e-2
    kappa = 1.0 + a * math.sin(mass_fraction**1.31 * math.pi) ** 0.81
    return ideal * kappa


def glycerol_viscosity_cp(
    percent: float, basis: ConcentrationBasis = "wt", temperature_c: float = 20.0
) -> float:
    """Dynamic viscosity of a glycerol–water solution in cP, Cheng (2008) eqs. 4–11.

    ``percent`` is 0–100 with an explicit ``basis``: ``"wt"`` (mass %) or ``"vol"``.
    """
    cm = glycerol_mass_fraction(percent, basis, temperature_c)
    t = temperature_c
    a = 0.705 - 0.0017 * t
    b = (4.9 + 0.036 * t) * a**2.5
    denominator = a * cm + b * (1.0 - cm)
    alpha = 1.0 - cm + (a * b * cm * (1.0 - cm) / denominator if denominator > 0 else 0.0)
    mu_w = water_viscosity_cp(t)
    mu_g = pure_glycerol_viscosity_cp(t)
    return mu_w**alpha * mu_g ** (1.0 - alpha)


def label_for_glycerol(
    percent: float, basis: ConcentrationBasis = "wt", temperature_c: float = 20.0
) -> ViscosityLabel:
    """The label of a glycerol solution, its provenance naming formula and inputs."""
    viscosity = glycerol_viscosity_cp(percent, basis, temperature_c)
    density = glycerol_density_kg_m3(percent, basis, temperature_c)
    provenance = (
        f"Cheng (2008) viscosity with Volk & Kähler (2018) density; glycerol {percent:g} "
        f"{basis} % at {temperature_c:g} °C"
    )
    return ViscosityLabel(viscosity_cp=viscosity, density_kg_m3=density, provenance=provenance)


def label_for_fluid(name: str, rng: np.random.Generator) -> ViscosityLabel:
    """A repetition's label for a catalog fluid: viscosity drawn within the class range.

    The draw is log-uniform (the ranges span up to a decade); a class with a single value
    (water) always gets that value.
    """
    fluid = fluid_class(name)
    low, high = fluid.viscosity_range_cp
    viscosity = float(math.exp(rng.uniform(math.log(low), math.log(high)))) if high > low else low
    provenance = (
        f"catalog class {fluid.name}: drawn log-uniformly in the paper's range {low:g}–{high:g} cP"
    )
    return ViscosityLabel(
        viscosity_cp=viscosity, density_kg_m3=fluid.density_kg_m3, provenance=provenance
    )


PAPER_GLYCEROL_LABELS_CP: dict[float, float] = {
    0.0: 1.01,
    20.0: 1.77,
    30.0: 2.50,
    40.0: 3.75,
    50.0: 6.05,
    60.0: 10.96,
    70.0: 22.94,
    90.0: 234.6,
}
"""The paper's regression labels at 20 °C, keyed by glycerol wt %."""
