"""The simulated lab's configuration and its seeded per-episode nuisance draws.

:class:`SimConfig` holds what a protocol decides (fluid, fill, camera resolution, seed);
:class:`Nuisances` holds what varies between repetitions of the same sample in a real lab
(lighting, sensor noise, bottle placement, fill error), drawn from ``(seed, repetition)``
so the same pair always gives the same episode and different repetitions differ.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from visclab.fluids import FLUID_CLASSES, GLYCEROL_DYE_BGR
from visclab.sim.errors import SimError

BOTTLE_OUTER_LENGTH_M = 0.20
BOTTLE_OUTER_DIAMETER_M = 0.05
BOTTLE_WALL_M = 0.001
BOTTLE_INNER_LENGTH_M = BOTTLE_OUTER_LENGTH_M - 2 * BOTTLE_WALL_M
BOTTLE_INNER_RADIUS_M = BOTTLE_OUTER_DIAMETER_M / 2 - BOTTLE_WALL_M
BOTTLE_EMPTY_MASS_KG = 0.045  # a 20 cm PET bottle with its cap
FINGER_FRICTION_COEFFICIENT = 0.2
"""μ of the Franka Hand's hard plastic fingertips on a PET bottle (dry), see docs/sim.md."""

HOME_POSITION_M = (0.31, 0.0, 0.20)
"""End-effector (TCP) home in the base frame; the hand points down, the bottle's axis
lies along base +x at TCP height."""

GRAVITY_M_S2 = 9.81

# The outline of the fluid a real segmentation draws, calibrated on the five real mask
# videos with benchmarks/bench_sim_realism.py (docs/sim.md, "Masks that look real").
EDGE_SOFTNESS_RANGE_M = (0.0025, 0.005)
OUTLINE_BUMP_RANGE_M = (0.0015, 0.003)
OUTLINE_JITTER_RANGE_M = (0.0001, 0.0004)
OUTLINE_WANDER_RANGE_M = (0.00015, 0.0004)
OUTLINE_WAVES_RANGE_M = (0.0002, 0.0005)
# The real bottle's profile as the segmentation draws it, the same in all five real videos
# (docs/sim.md, "What the statistics above miss"): the fluid raised under the pads and
# the bottom edge rising towards the shoulder.
GRASP_BULGE_RANGE_M = (0.008, 0.016)
GRASP_BULGE_SIGMA_RANGE_M = (0.011, 0.015)
BOTTOM_RISE_RANGE_M = (0.002, 0.006)
BOTTOM_RISE_FROM_FRACTION = 0.45
"""Where along the inner length (from the base) the bottom edge starts to rise."""


def _default_start_time_ns() -> int:
    return time.time_ns()


@dataclass(frozen=True, slots=True)
class SimConfig:
    """What one simulated episode is made of.

    ``nuisance_scale`` scales every per-repetition variation (0 = the nominal lab, used
    by calibration and physics tests; 1 = the variation the issue asks for).
    ``outline_scale`` scales the outline a real segmentation draws (rounded corners, a
    bumpy, jittering, wandering surface; docs/sim.md, "Masks that look real") on top of
    ``nuisance_scale``: 1 (the default) is the calibrated outline, 0 a clean one.
    ``physics_dt_s`` is the fixed internal step of :meth:`SimLab.advance_to`.
    ``fluid_class`` (a ``visclab.fluids`` class name, or "" for glycerol solutions) lets
    the sim apply the class's low-shear viscosity factor (non-Newtonian mango juice).
    ``home_position_m`` is the TCP at the episode start (camera and table follow it).
    """

    width_px: int = 1920
    height_px: int = 1440
    fps: float = 30.0
    seed: int = 0
    repetition: int = 0
    viscosity_cp: float = 1.0
    density_kg_m3: float = 1000.0
    dye_bgr: tuple[int, int, int] = GLYCEROL_DYE_BGR
    fill_ml: float = 200.0
    temperature_c: float = 20.0
    start_time_ns: int = field(default_factory=_default_start_time_ns)
    nuisance_scale: float = 1.0
    outline_scale: float = 1.0
    physics_dt_s: float = 0.001
    friction_coefficient: float = FINGER_FRICTION_COEFFICIENT
    view_width_m: float = 0.64
    n_modes: int = 3
    home_position_m: tuple[float, float, float] = HOME_POSITION_M
    fluid_class: str = ""

    def __post_init__(self) -> None:
        problems = []
        if not (16 <= self.width_px <= 8192 and 16 <= self.height_px <= 8192):
            problems.append(
                f"resolution {self.width_px}x{self.height_px} px (use 16–8192 per side)"
            )
        if not (0 < self.fps <= 1000):
            problems.append(f"fps {self.fps} (use 0 < fps ≤ 1000)")
        if not (math.isfinite(self.viscosity_cp) and self.viscosity_cp > 0):
            problems.append(f"viscosity {self.viscosity_cp} cP (must be > 0)")
        if not (500 <= self.density_kg_m3 <= 2000):
            problems.append(f"density {self.density_kg_m3} kg/m³ (use 500–2000)")
        capacity_ml = math.pi * BOTTLE_INNER_RADIUS_M**2 * BOTTLE_INNER_LENGTH_M * 1e6
        if not (0.1 * capacity_ml <= self.fill_ml <= 0.85 * capacity_ml):
            problems.append(
                f"fill {self.fill_ml} mL (the bottle holds {capacity_ml:.0f} mL: use "
                f"{0.1 * capacity_ml:.0f}–{0.85 * capacity_ml:.0f} mL)"
            )
        if not (0 < self.physics_dt_s <= 0.005):
            problems.append(f"physics_dt_s {self.physics_dt_s} (use 0 < dt ≤ 0.005 s)")
        if not (0 <= self.nuisance_scale <= 3):
            problems.append(f"nuisance_scale {self.nuisance_scale} (use 0–3)")
        if not (0 <= self.outline_scale <= 3):
            problems.append(f"outline_scale {self.outline_scale} (use 0–3)")
        if not (0 < self.friction_coefficient <= 2):
            problems.append(f"friction_coefficient {self.friction_coefficient} (use 0–2)")
        if not (1 <= self.n_modes <= 6):
            problems.append(f"n_modes {self.n_modes} (use 1–6)")
        if len(self.dye_bgr) != 3 or not all(0 <= c <= 255 for c in self.dye_bgr):
            problems.append(f"dye_bgr {self.dye_bgr} (three integers 0–255)")
        if len(self.home_position_m) != 3 or not all(
            math.isfinite(v) and abs(v) < 2.0 for v in self.home_position_m
        ):
            problems.append(f"home_position_m {self.home_position_m} (three numbers in m)")
        if self.fluid_class and self.fluid_class not in FLUID_CLASSES:
            problems.append(
                f"fluid_class {self.fluid_class!r} (use one of {', '.join(FLUID_CLASSES)}, "
                "or '' for a Newtonian fluid such as a glycerol solution)"
            )
        if problems:
            raise SimError("invalid SimConfig: " + "; ".join(problems))

    @property
    def sloshing_viscosity_cp(self) -> float:
        """The viscosity the sloshing feels: the label times the class's low-shear factor."""
        if not self.fluid_class:
            return self.viscosity_cp
        return self.viscosity_cp * FLUID_CLASSES[self.fluid_class].low_shear_viscosity_factor

    @property
    def kinematic_viscosity_m2_s(self) -> float:
        """Kinematic viscosity of the sloshing (uses :attr:`sloshing_viscosity_cp`)."""
        return self.sloshing_viscosity_cp * 1e-3 / self.density_kg_m3

    @property
    def frame_period_ns(self) -> int:
        return round(1e9 / self.fps)


@dataclass(frozen=True, slots=True)
class Nuisances:
    """One repetition's draws; all zero/one when ``nuisance_scale`` is 0 (the outline's
    also when ``outline_scale`` is 0)."""

    exposure_gain: float  # multiplies the whole image
    white_balance: tuple[float, float, float]  # per-channel BGR gain
    light_direction: float  # angle of the illumination gradient, rad
    light_falloff: float  # brightness drop across the image, fraction
    noise_sigma: float  # sensor noise, grey levels
    jitter_amplitude_px: float  # camera shake, ≤ 2 px at the paper's 1920 px width
    placement_dx_m: float  # bottle offset in the hand along its axis
    placement_dz_m: float  # bottle offset in the hand, vertical
    placement_angle_rad: float  # bottle tilt in the hand
    fill_factor: float  # actual fill / nominal fill
    shadow_strength: float  # darkness of the soft shadow, fraction
    # How a real segmentation draws the fluid's outline (docs/sim.md, "Masks that look
    # real"): corners rounded over this σ, a fixed bumpy outline (meniscus, refraction by
    # the curved wall, the pads) of this RMS and a per-frame jitter of this RMS.
    edge_softness_m: float = 0.0
    outline_bump_m: float = 0.0
    outline_jitter_m: float = 0.0
    outline_wander_m: float = 0.0  # RMS of a slow end-to-end rocking of the outline
    # The bottle's profile (see GRASP_BULGE_RANGE_M): a bulge of this height and σ under
    # the pads, and a bottom edge rising by this much to the shoulder.
    grasp_bulge_m: float = 0.0
    grasp_bulge_sigma_m: float = GRASP_BULGE_SIGMA_RANGE_M[0]
    bottom_rise_m: float = 0.0
    # The segmentation's short waves along the surface (docs/sim.md, "The surface's short
    # waves"): a per-frame profile of this RMS at rest, larger just after the bottle stops.
    outline_waves_m: float = 0.0

    @classmethod
    def draw(cls, config: SimConfig) -> Nuisances:
        rng = np.random.default_rng(np.random.SeedSequence([config.seed, config.repetition, 3]))
        s = config.nuisance_scale
        o = s * config.outline_scale

        def u(limit: float) -> float:
            return float(rng.uniform(-limit, limit)) * s

        return cls(
            exposure_gain=1.0 + u(0.08),
            white_balance=(1.0 + u(0.03), 1.0 + u(0.02), 1.0 + u(0.03)),
            light_direction=float(rng.uniform(0, 2 * math.pi)),
            light_falloff=0.02 + abs(u(0.06)),
            noise_sigma=1.0 + abs(u(2.0)),
            jitter_amplitude_px=min(2.0, abs(u(2.0))),
            placement_dx_m=u(0.003),
            placement_dz_m=u(0.003),
            placement_angle_rad=u(math.radians(2.0)),
            fill_factor=1.0 + u(0.05),
            shadow_strength=0.18 + u(0.06),
            # Drawn after the others, so those keep their values for a given seed.
            edge_softness_m=o * float(rng.uniform(*EDGE_SOFTNESS_RANGE_M)),
            outline_bump_m=o * float(rng.uniform(*OUTLINE_BUMP_RANGE_M)),
            outline_jitter_m=o * float(rng.uniform(*OUTLINE_JITTER_RANGE_M)),
            outline_wander_m=o * float(rng.uniform(*OUTLINE_WANDER_RANGE_M)),
            grasp_bulge_m=o * float(rng.uniform(*GRASP_BULGE_RANGE_M)),
            grasp_bulge_sigma_m=float(rng.uniform(*GRASP_BULGE_SIGMA_RANGE_M)),
            bottom_rise_m=o * float(rng.uniform(*BOTTOM_RISE_RANGE_M)),
            outline_waves_m=o * float(rng.uniform(*OUTLINE_WAVES_RANGE_M)),
        )
