"""A sample's labels (fluid class, viscosity, density, dye) from the fluid catalog."""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from visclab import fluids
from visclab.formats.protocol import GLYCEROL, SampleSpec


@dataclass(frozen=True, slots=True)
class SampleLabel:
    fluid_class: str
    viscosity_cp: float
    density_kg_m3: float | None
    provenance: str
    dye_bgr: tuple[int, int, int]


def sample_label(sample: SampleSpec, protocol_seed: int) -> SampleLabel:
    """The label of one sample (one bottle): the same for all its repetitions.

    Catalog fluids with a viscosity range get one value drawn within the range from a
    generator seeded by the protocol seed and the sample name (a bottle of coffee has one
    viscosity); glycerol solutions get the Cheng (2008) value for their concentration and
    temperature. A ``viscosity_cp`` given in the protocol (a measurement) wins, and the
    provenance says so.
    """
    if sample.fluid == GLYCEROL:
        assert sample.concentration_percent is not None  # checked by SampleSpec
        label = fluids.label_for_glycerol(
            sample.concentration_percent, sample.basis, sample.temperature_c
        )
        dye = tuple(fluids.GLYCEROL_DYE_BGR)
    else:
        seed = [protocol_seed & 0xFFFFFFFF, zlib.crc32(sample.name.encode())]
        label = fluids.label_for_fluid(sample.fluid, np.random.default_rng(seed))
        dye = tuple(fluids.FLUID_CLASSES[sample.fluid].dye_bgr)
    viscosity_cp, provenance = float(label.viscosity_cp), str(label.provenance)
    if sample.viscosity_cp is not None:
        provenance = (
            f"measured value from the protocol ({sample.viscosity_cp} cP); "
            f"catalog would give {viscosity_cp:.4g} cP ({provenance})"
        )
        viscosity_cp = float(sample.viscosity_cp)
    density = None if label.density_kg_m3 is None else float(label.density_kg_m3)
    return SampleLabel(
        fluid_class=sample.fluid,
        viscosity_cp=viscosity_cp,
        density_kg_m3=density,
        provenance=provenance,
        dye_bgr=(int(dye[0]), int(dye[1]), int(dye[2])),
    )
