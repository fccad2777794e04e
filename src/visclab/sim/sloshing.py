"""Reduced-order sloshing of the fluid in the horizontal bottle.

The fluid is treated as the equivalent rectangular tank of the bottle: length ``L`` (the
bottle's inner length along the push axis) and depth ``h`` (fluid cross-section area over
free-surface width, so the tank holds the same volume with the same surface). The free
surface along the axis is a sum of standing waves

    η(x, t) = Σ a_n(t) · cos(k_n (x + L/2)),   k_n = nπ/L,  n = 1, 3, 5, …

(only the antisymmetric, odd modes are excited by an axial acceleration). Each mode obeys

    ä_n + 2 ζ_n ω_n ȧ_n + ω_n² a_n = (ω_n² / g) · 4 L / (n² π²) · a_x(t),
    ω_n² = g k_n tanh(k_n h),

the linear potential-flow result for a tank accelerated along x (the right-hand side is
ω_n² times the mode's share of the static tilt a_x/g). The damping law is

    ζ_n = ζ_0 + c_bl · √(ν / (2 ω_n)) / h + c_v · (ν k_n² / ω_n) · (2 + 1.5 / (k_n h)²),

a small floor ζ_0 (contact-line and wall losses beyond laminar theory), the laminar boundary
layer term (∝ √ν, dominant for thin fluids) and the bulk viscous term (∝ ν: deep-water
viscous decay plus the shallow-layer lubrication limit, dominant for very viscous fluids,
driving them into the overdamped regime). On top of it every mode gets the
amplitude-dependent term

    ζ_nl = c_nl · A_1 / h,   A_1 = √(a_1² + (ȧ_1/ω_1)²)  (the first mode's envelope),

the losses of finite-amplitude shallow-water sloshing: once the wall elevation is a
sizeable fraction of the depth (the linear model reaches A_1/h ≈ 1 for water after the
default push, i.e. the surface would touch the bore's top at one end and uncover the bottom
at the other) the wave steepens into a bore whose dissipation per cycle grows with A/h.
It limits thin fluids' amplitude during and after the push and vanishes for the small
motions of viscous fluids. ζ_0, c_bl, c_v and c_nl are calibrated against the real videos
(``visclab.sim.calibration``): ζ_0 and c_nl on how the thin fluids' rocking decays over the
clip and how much of it the first swing after the push keeps, c_v on the viscous classes'
stillness (numbers in docs/sim.md).

Optionally (``DampingLaw.stokes_depth_gain`` c_δ, 0 in the calibrated lab) the mode
frequencies are taken over the depth the viscous bottom layer leaves moving,
ω_n² = g k_n tanh(k_n (h − c_δ √(2ν/ω_n))): the real videos' frequency falls with
viscosity (water 1.06 Hz, oil 0.97, 234.6 cP glycerol 0.94) more than damping alone gives.

Below the Womersley crossover (``DampingLaw.womersley_gain`` c_W, ``womersley_crossover``
Wo*) a mode leaves the thin-layer law. There, with Wo = h √(ω_n/ν), the oscillating
boundary layer is no longer thin against the depth (δ/h = √2/Wo), the Stokes-layer (∝ √ν)
and lubrication (∝ ν) terms, which are the two limits of one friction, would double count,
and the mode takes the exact laminar friction of an oscillating layer (no slip at the
wall, free surface), scaled by c_W, from the shallow-water dispersion relation

    ω² (1 + c_W T / (1 − T)) = ω_n²,   T = tanh(x) / x,   x = h √(iω/ν),

whose complex root λ gives the mode's natural frequency |λ| and damping Im λ / |λ|. The
frequency and the damping are shifted so both are continuous at Wo*, and above Wo* the
thin-layer law holds unchanged. Wo* is set so every glycerol level up to 60 wt % keeps the
thin-layer law, the 224 cP level oscillates near the real 234.6 cP video's frequency, and
oil's comes nearest the real oil's (numbers in docs/sim.md, "The thick fluid oscillates"
and "The first swing keeps its energy").

The fluid's reaction on the bottle is minus the rate of change of its momentum; the part
beyond the rigid-body term is −m_f · ẍ_cm with the centre-of-mass shift
x_cm = −Σ 2 L a_n / (h n² π²).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

GRAVITY_M_S2 = 9.81

ZETA_FLOOR = 0.04
BOUNDARY_LAYER_GAIN = 2.0
BULK_VISCOUS_GAIN = 8.0
AMPLITUDE_GAIN = 0.22
STOKES_DEPTH_GAIN = 0.0
"""c_δ of the Stokes-layer depth correction; 0 in the calibrated lab, 0.7 in the candidate
law of docs/sim.md, "The fluid's late motion and the thick fluid's frequency"."""
STOKES_ITERATIONS = 8
STOKES_MIN_DEPTH_FRACTION = 0.25
WOMERSLEY_GAIN = 2.0
"""c_W of the Womersley-regime friction: more wetted wall than a flat bottom (the circular
bore's wetted arc is 1.67 × the surface width; docs/sim.md, "The Womersley-regime
candidate")."""
WOMERSLEY_CROSSOVER = 16.0
"""Wo* below which a mode takes the Womersley-regime friction: the boundary layer is then
thicker than 9 % of the depth (the 10.9 cP level's first mode lies at 18.3, the 23 cP
level's at 12.7, oil's at 10.8, the 224 cP level's at 4.2)."""
WOMERSLEY_ITERATIONS = 30


@dataclass(frozen=True, slots=True)
class DampingLaw:
    """ζ_n(ν, ω_n, k_n, h) and the amplitude gain c_nl, see the module docstring."""

    zeta_floor: float = ZETA_FLOOR
    boundary_layer_gain: float = BOUNDARY_LAYER_GAIN
    bulk_viscous_gain: float = BULK_VISCOUS_GAIN
    amplitude_gain: float = AMPLITUDE_GAIN
    stokes_depth_gain: float = STOKES_DEPTH_GAIN
    womersley_gain: float = WOMERSLEY_GAIN
    womersley_crossover: float = WOMERSLEY_CROSSOVER

    def mode(self, geometry: TankGeometry, n: int, nu_m2_s: float) -> tuple[float, float]:
        """(ω_n rad/s, linear ζ_n) of mode ``n``: the thin-layer law, or below the
        Womersley crossover the Womersley-regime friction (module docstring)."""
        k = geometry.wavenumber(n)
        h = geometry.equivalent_depth_m
        omega = self.omega_rad_s(geometry, n, nu_m2_s)
        zeta = self.zeta(nu_m2_s, omega, k, h)
        if self.womersley_gain <= 0.0 or womersley_number(h, omega, nu_m2_s) >= (
            self.womersley_crossover
        ):
            return omega, zeta
        # ν at the crossover for this mode: Wo* = h √(ω/ν*).
        nu_star = omega * (h / self.womersley_crossover) ** 2
        ratio, zeta_w = womersley_root(h, omega, nu_m2_s, self.womersley_gain)
        ratio_star, zeta_w_star = womersley_root(h, omega, nu_star, self.womersley_gain)
        zeta_star = self.zeta(nu_star, omega, k, h)
        return omega * ratio / ratio_star, zeta_w + (zeta_star - zeta_w_star)

    def omega_rad_s(self, geometry: TankGeometry, n: int, nu_m2_s: float) -> float:
        """ω_n of the mode over the depth the viscous bottom layer leaves moving:
        ω² = g k tanh(k (h − c_δ √(2ν/ω))), solved by fixed-point iteration."""
        k = geometry.wavenumber(n)
        h = geometry.equivalent_depth_m
        omega = geometry.omega_rad_s(n)
        for _ in range(STOKES_ITERATIONS):
            layer = self.stokes_depth_gain * math.sqrt(2.0 * nu_m2_s / omega)
            depth = max(h - layer, STOKES_MIN_DEPTH_FRACTION * h)
            omega = math.sqrt(GRAVITY_M_S2 * k * math.tanh(k * depth))
        return omega

    def zeta(self, nu_m2_s: float, omega_rad_s: float, k_per_m: float, depth_m: float) -> float:
        boundary = math.sqrt(nu_m2_s / (2.0 * omega_rad_s)) / depth_m
        kh = k_per_m * depth_m
        bulk = nu_m2_s * k_per_m**2 / omega_rad_s * (2.0 + 1.5 / kh**2)
        return self.zeta_floor + self.boundary_layer_gain * boundary + self.bulk_viscous_gain * bulk


def womersley_number(depth_m: float, omega_rad_s: float, nu_m2_s: float) -> float:
    """Wo = h √(ω/ν): the depth over the oscillating boundary layer's thickness (× √2)."""
    return depth_m * math.sqrt(omega_rad_s / nu_m2_s)


def womersley_root(
    depth_m: float, omega_rad_s: float, nu_m2_s: float, gain: float
) -> tuple[float, float]:
    """(|λ| / ω, Im λ / |λ|) of ω² (1 + c T/(1 − T)) = ω_n², T = tanh(x)/x,
    x = h √(iω/ν): a shallow layer's mode with c × the exact laminar oscillatory friction."""
    magnitude = omega_rad_s
    root = complex(omega_rad_s)
    for _ in range(WOMERSLEY_ITERATIONS):
        x = np.sqrt(1j * magnitude / nu_m2_s) * depth_m
        t = np.tanh(x) / x
        root = omega_rad_s / np.sqrt(1.0 + gain * t / (1.0 - t))
        magnitude = abs(root)
    return magnitude / omega_rad_s, float(root.imag) / magnitude


def segment_area_m2(radius_m: float, depth_m: float) -> float:
    """Area of a circle's segment of height ``depth_m`` (fluid cross-section)."""
    d = min(max(depth_m, 0.0), 2 * radius_m)
    return radius_m**2 * math.acos((radius_m - d) / radius_m) - (radius_m - d) * math.sqrt(
        max(2 * radius_m * d - d * d, 0.0)
    )


def fill_depth_m(radius_m: float, area_m2: float) -> float:
    """Depth of fluid in a horizontal cylinder whose cross-section holds ``area_m2``."""
    low, high = 0.0, 2 * radius_m
    for _ in range(60):
        mid = 0.5 * (low + high)
        if segment_area_m2(radius_m, mid) < area_m2:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


@dataclass(frozen=True, slots=True)
class TankGeometry:
    """The equivalent rectangular tank of a horizontal cylinder partly filled."""

    length_m: float
    radius_m: float
    volume_m3: float
    # Solved once (a 60-step bisection): the physics step and the renderer read it often.
    _fill_depth_m: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "_fill_depth_m", fill_depth_m(self.radius_m, self.cross_section_m2)
        )

    @property
    def cross_section_m2(self) -> float:
        return self.volume_m3 / self.length_m

    @property
    def fill_depth_m(self) -> float:
        """Depth of the fluid at rest, from the cylinder's bottom."""
        return self._fill_depth_m

    @property
    def surface_width_m(self) -> float:
        d = self.fill_depth_m
        r = self.radius_m
        return 2.0 * math.sqrt(max(2 * r * d - d * d, 0.0))

    @property
    def equivalent_depth_m(self) -> float:
        return self.cross_section_m2 / self.surface_width_m

    def mode_numbers(self, n_modes: int) -> list[int]:
        return [2 * i + 1 for i in range(n_modes)]

    def wavenumber(self, n: int) -> float:
        return n * math.pi / self.length_m

    def omega_rad_s(self, n: int) -> float:
        k = self.wavenumber(n)
        return math.sqrt(GRAVITY_M_S2 * k * math.tanh(k * self.equivalent_depth_m))

    def first_mode_frequency_hz(self) -> float:
        return self.omega_rad_s(1) / (2 * math.pi)


class SloshModel:
    """The modal state of the free surface, stepped with the bottle's axial acceleration.

    The damping is treated implicitly, so even overdamped modes of very viscous fluids
    are stable at the physics step.
    """

    def __init__(
        self,
        geometry: TankGeometry,
        kinematic_viscosity_m2_s: float,
        density_kg_m3: float,
        *,
        n_modes: int = 3,
        damping: DampingLaw | None = None,
    ) -> None:
        self.geometry = geometry
        self.nu_m2_s = kinematic_viscosity_m2_s
        self.fluid_mass_kg = density_kg_m3 * geometry.volume_m3
        self.damping = damping or DampingLaw()
        h = self.depth_m = geometry.equivalent_depth_m
        length = geometry.length_m
        self.modes = geometry.mode_numbers(n_modes)
        self.k = [geometry.wavenumber(n) for n in self.modes]
        modes = [self.damping.mode(geometry, n, kinematic_viscosity_m2_s) for n in self.modes]
        self.omega = [omega for omega, _zeta in modes]
        self.zeta = [zeta for _omega, zeta in modes]
        self.gain = [
            w * w / GRAVITY_M_S2 * 4.0 * length / (n * n * math.pi**2)
            for w, n in zip(self.omega, self.modes, strict=True)
        ]
        self.cm_coefficient = [-2.0 * length / (h * n * n * math.pi**2) for n in self.modes]
        self.a = [0.0] * len(self.modes)
        self.a_dot = [0.0] * len(self.modes)
        self.a_ddot = [0.0] * len(self.modes)

    def step(self, accel_x_m_s2: float, dt_s: float) -> None:
        """Advance by ``dt_s`` under the bottle's axial acceleration (semi-implicit)."""
        h = self.depth_m
        w1 = self.omega[0]
        envelope = math.hypot(self.a[0], self.a_dot[0] / w1)
        extra = self.damping.amplitude_gain * envelope / h
        for i in range(len(self.modes)):
            w = self.omega[i]
            z = self.zeta[i] + extra
            a = self.a[i]
            v = self.a_dot[i]
            force = self.gain[i] * accel_x_m_s2 - w * w * a
            v_new = (v + dt_s * force) / (1.0 + 2.0 * z * w * dt_s)
            self.a_ddot[i] = (v_new - v) / dt_s
            self.a_dot[i] = v_new
            self.a[i] = a + dt_s * v_new

    def center_of_mass_shift_m(self) -> float:
        """Axial shift of the fluid's centre of mass from rest (m)."""
        return sum(c * a for c, a in zip(self.cm_coefficient, self.a, strict=True))

    def reaction_force_x_n(self) -> float:
        """Sloshing part of the fluid's axial force on the bottle: −m_f ẍ_cm."""
        cm_accel = sum(c * a for c, a in zip(self.cm_coefficient, self.a_ddot, strict=True))
        return -self.fluid_mass_kg * cm_accel

    def elevation_m(self, x_local_m: np.ndarray) -> np.ndarray:
        """Free-surface elevation η(x) above the rest level, x from the bottle centre."""
        phase = x_local_m + 0.5 * self.geometry.length_m
        eta = np.zeros_like(x_local_m, dtype=float)
        for k, a in zip(self.k, self.a, strict=True):
            eta += a * np.cos(k * phase)
        return eta

    def wall_elevation_m(self) -> float:
        """η at the rear wall (x = −L/2): the mode-sum the tilt measurement sees."""
        return float(sum(self.a))

    def energy_j(self) -> float:
        """Modal energy, ~½ρgW∫η² + kinetic: used to tell when the fluid has settled."""
        w_surface = self.geometry.surface_width_m
        rho_g = self.fluid_mass_kg / self.geometry.volume_m3 * GRAVITY_M_S2
        half_length = 0.5 * self.geometry.length_m
        total = 0.0
        for w, a, v in zip(self.omega, self.a, self.a_dot, strict=True):
            total += 0.5 * rho_g * w_surface * half_length * (a * a + (v / w) ** 2)
        return total
