"""Labels of mask videos: the paper's mapping, or a user's mapping file.

Paper mapping (file names ``<sample>_<rep>_Masks.avi``):

* classification samples ``coffee``, ``dish``, ``mango``, ``oil``, ``water`` → the classes
  coffee, dish_soap, mango_juice, oil, water, with the middle of the paper's viscosity
  range (Table 1) as the nominal cP;
* regression samples ``vol0`` … ``vol180`` = mL of glycerol in 200 mL, i.e. ``N / 2`` %
  → the paper's labels (Table 3: 1.01 … 234.6 cP, which are Cheng's values by weight %);
  other levels use :func:`visclab.fluids.glycerol_viscosity_cp` (wt basis, 20 °C).

A mapping file (YAML or JSON) maps sample names to ``fluid_class`` and ``viscosity_cp``::

    samples:
      coffee: {fluid_class: coffee, viscosity_cp: 5.5}
      vol40:  {fluid_class: glycerol, viscosity_cp: 1.77}
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from visclab import fluids
from visclab.documents import DocumentError, load_yaml, read_text
from visclab.processing.errors import ProcessingError

MASK_NAME = re.compile(r"^(?P<sample>.+?)_(?P<rep>\d+)_Masks$", re.IGNORECASE)

PAPER_SAMPLES = ("coffee", "dish", "mango", "oil", "water")
"""The paper's classification sample names (catalog classes via :func:`fluids.fluid_class`)."""


@dataclass(frozen=True)
class SampleLabel:
    sample: str
    repetition: int | None
    fluid_class: str
    viscosity_cp: float
    provenance: str
    concentration_percent: float | None = None


def parse_mask_name(path: Path) -> tuple[str, int | None]:
    """``coffee_02_Masks.avi`` → (``"coffee"``, 2); other names → (stem, None)."""
    match = MASK_NAME.match(path.stem)
    if match is None:
        return path.stem, None
    return match["sample"].lower(), int(match["rep"])


def paper_label(sample: str) -> tuple[str, float, str, float | None]:
    """(fluid_class, viscosity_cp, provenance, glycerol %) of a paper sample name."""
    if sample in PAPER_SAMPLES:
        fluid = fluids.fluid_class(sample)
        low, high = fluid.viscosity_range_cp
        provenance = f"paper Table 1 range {low:g}–{high:g} cP, midpoint"
        return fluid.name, (low + high) / 2, provenance, None
    match = re.fullmatch(r"vol(\d+(?:\.\d+)?)", sample)
    if match is None:
        raise ProcessingError(
            f"unknown sample {sample!r}: the paper mapping knows "
            f"{', '.join(PAPER_SAMPLES)} and vol0…vol180; pass --labels FILE"
        )
    glycerol_ml = float(match[1])
    percent = glycerol_ml / 200.0 * 100.0
    if not 0.0 <= percent <= 100.0:
        raise ProcessingError(
            f"sample {sample!r}: {glycerol_ml:g} mL is more than the 200 mL bottle"
        )
    if percent in fluids.PAPER_GLYCEROL_LABELS_CP:
        provenance = f"paper Table 3 label for {percent:g} % glycerol (Cheng 2008, wt basis, 20 °C)"
        return "glycerol", fluids.PAPER_GLYCEROL_LABELS_CP[percent], provenance, percent
    viscosity = fluids.glycerol_viscosity_cp(percent, "wt", 20.0)
    return "glycerol", viscosity, f"Cheng (2008) at {percent:g} wt %, 20 °C", percent


class LabelMap:
    """Sample name → label, from ``"paper"`` or a mapping file."""

    def __init__(self, spec: str | Path = "paper") -> None:
        self.spec = str(spec)
        self._table: dict[str, tuple[str, float]] | None = None
        if self.spec != "paper":
            self._table = _read_mapping(Path(spec))

    def label(self, path: Path) -> SampleLabel:
        sample, repetition = parse_mask_name(path)
        if self._table is None:
            fluid, viscosity, provenance, percent = paper_label(sample)
            return SampleLabel(sample, repetition, fluid, viscosity, provenance, percent)
        if sample not in self._table:
            raise ProcessingError(
                f"{path.name}: sample {sample!r} is not in the label file {self.spec}; add it"
            )
        fluid, viscosity = self._table[sample]
        return SampleLabel(sample, repetition, fluid, viscosity, f"label file {self.spec}")


def _read_mapping(path: Path) -> dict[str, tuple[str, float]]:
    try:
        data = load_yaml(read_text(path))
    except (OSError, DocumentError) as error:
        raise ProcessingError(f"cannot read the label file {path}: {error}") from None
    except yaml.YAMLError as error:
        raise ProcessingError(f"label file {path} is not valid YAML/JSON: {error}") from error
    if isinstance(data, dict) and isinstance(data.get("samples"), dict):
        data = data["samples"]
    if not isinstance(data, dict) or not data:
        raise ProcessingError(
            f"label file {path} must map sample names to {{fluid_class, viscosity_cp}}"
        )
    table: dict[str, tuple[str, float]] = {}
    for sample, entry in data.items():
        try:
            table[str(sample).lower()] = (str(entry["fluid_class"]), float(entry["viscosity_cp"]))
        except (TypeError, KeyError, ValueError) as error:
            raise ProcessingError(
                f"label file {path}: sample {sample!r} needs fluid_class and a numeric "
                f"viscosity_cp ({error})"
            ) from error
    return table
