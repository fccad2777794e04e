"""Physics of the simulated lab: sloshing frequency and damping, grasp slip, wrench."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from visclab import fluids
from visclab.sim.calibration import dominant_frequency_hz, log_decrement
from visclab.sim.config import BOTTLE_INNER_LENGTH_M, BOTTLE_INNER_RADIUS_M, SimConfig
from visclab.sim.errors import SimError
from visclab.sim.lab import SimLab

PUSH_S = 1.0  # the protocols' default push duration
GRASP_END_S = 0.5


def _pushed_lab(viscosity_cp=1.0, density=998.0, force_n=60.0, **config) -> SimLab:
    config.setdefault("nuisance_scale", 0.0)
    lab = SimLab(
        SimConfig(
            width_px=64,
            height_px=48,
            viscosity_cp=viscosity_cp,
            density_kg_m3=density,
            start_time_ns=0,
            **config,
        )
    )
    lab.command_gripper(0.0, force_n, 0.1, True)
    lab.advance_to(int(GRASP_END_S * 1e9))
    lab.command_linear_move((0.30, 0.0, 0.0), PUSH_S)
    return lab


def _wall_signal(lab: SimLab, seconds: float, rate_hz: float = 1000.0) -> np.ndarray:
    start_ns = int((GRASP_END_S + PUSH_S) * 1e9)
    values = []
    for i in range(int(seconds * rate_hz)):
        lab.advance_to(start_ns + int(i * 1e9 / rate_hz))
        values.append(lab.slosh.wall_elevation_m())
    return np.array(values)


def test_water_first_mode_frequency_matches_analytic():
    lab = _pushed_lab()
    signal = _wall_signal(lab, 6.0, rate_hz=200.0)
    # Analytic: equivalent rectangular tank of the horizontal cylinder, independently here.
    area = 200e-6 / BOTTLE_INNER_LENGTH_M
    r = BOTTLE_INNER_RADIUS_M
    depth = lab.geometry.fill_depth_m
    segment = r * r * math.acos((r - depth) / r) - (r - depth) * math.sqrt(2 * r * depth - depth**2)
    assert segment == pytest.approx(area, rel=1e-6)
    h = area / (2 * math.sqrt(2 * r * depth - depth**2))
    k = math.pi / BOTTLE_INNER_LENGTH_M
    analytic_hz = math.sqrt(9.81 * k * math.tanh(k * h)) / (2 * math.pi)
    measured_hz = dominant_frequency_hz(signal, 200.0)
    assert measured_hz == pytest.approx(analytic_hz, rel=0.05)


def _thirteen_samples() -> list[tuple[str, float, float, str]]:
    """(name, label cP, density, fluid class) sorted by the kinematic viscosity the sim
    damps with: the non-Newtonian classes' low-shear viscosity (``FluidClass``)."""
    samples = [("water", 1.0, fluids.FLUID_CLASSES["water"].density_kg_m3, "water")]
    for percent in (0, 20, 30, 40, 50, 60, 70, 90):
        label = fluids.label_for_glycerol(percent, "wt", 20.0)
        samples.append((f"glycerol {percent} wt %", label.viscosity_cp, label.density_kg_m3, ""))
    for name in ("coffee", "oil", "mango_juice", "dish_soap"):
        fluid = fluids.FLUID_CLASSES[name]
        low, high = fluid.viscosity_range_cp
        samples.append((name, math.sqrt(low * high), fluid.density_kg_m3, name))
    return sorted(samples, key=lambda s: _damped_nu(*s[1:]))


def _damped_nu(viscosity_cp: float, density: float, fluid_class: str) -> float:
    config = SimConfig(viscosity_cp=viscosity_cp, density_kg_m3=density, fluid_class=fluid_class)
    return config.kinematic_viscosity_m2_s


def test_log_decrement_rises_with_viscosity_across_the_13_samples():
    decrements = []
    for name, viscosity, density, fluid_class in _thirteen_samples():
        lab = _pushed_lab(viscosity, density, fluid_class=fluid_class)
        signal = _wall_signal(lab, 5.0, rate_hz=1000.0)
        decrements.append((name, lab.config.kinematic_viscosity_m2_s, log_decrement(signal)))
    for (name_a, nu_a, d_a), (name_b, nu_b, d_b) in itertools.pairwise(decrements):
        if math.isinf(d_a):
            assert math.isinf(d_b), f"{name_b} oscillates although less viscous {name_a} does not"
        elif nu_b > 1.05 * nu_a:
            assert d_b > d_a, f"decrement {name_a} {d_a:.3f} ≥ {name_b} {d_b:.3f}"
        else:  # water and glycerol 0 % are the same fluid
            assert d_b >= 0.99 * d_a
    # water: under-damped, many periods visible (the first three periods carry the
    # large-amplitude bore losses, so the decrement is above the small-amplitude one)
    assert decrements[0][2] < 1.0
    # The Newtonian 224 cP glycerol still oscillates (the real 234.6 cP video does, at
    # 0.94 Hz); dish soap, at its low-shear viscosity, returns to rest without a swing.
    assert dict((n, d) for n, _nu, d in decrements)["glycerol 90 wt %"] < 3.0
    assert math.isinf(decrements[-1][2]) and decrements[-1][0] == "dish_soap"


def test_water_still_oscillates_4_s_after_push_and_dish_soap_settles_within_2_s():
    water = _wall_signal(_pushed_lab(1.0, 998.0), 5.0, rate_hz=200.0)
    late = water[4 * 200 : 5 * 200]
    # ≥ 0.25 mm of wall elevation is ≥ 0.75 px at 1920 × 1440 and it crosses zero (the
    # late RMS tilt at 3–5 s matches the real water video's, test_calibration.py).
    assert np.abs(late).max() > 0.25e-3
    assert np.any(np.diff(np.sign(late)) != 0)
    soap = fluids.FLUID_CLASSES["dish_soap"]
    dish = _wall_signal(_pushed_lab(math.sqrt(300 * 1000), soap.density_kg_m3), 4.0, 200.0)
    assert np.abs(dish[2 * 200 :]).max() < 0.5e-3
    lab = _pushed_lab(1000.0, soap.density_kg_m3)
    assert np.abs(_wall_signal(lab, 4.0, 200.0)[2 * 200 :]).max() < 0.5e-3


def _slip_after_push(force_n: float) -> float:
    lab = _pushed_lab(force_n=force_n)
    lab.advance_to(int((GRASP_END_S + PUSH_S + 0.5) * 1e9))
    return lab.slip_m()


def test_firm_grasp_holds_and_weak_grasp_slips():
    assert _slip_after_push(60.0) < 1e-3
    assert _slip_after_push(5.0) > 5e-3


def test_weak_grasp_shows_in_robot_state():
    lab = _pushed_lab(force_n=5.0)
    lab.advance_to(int((GRASP_END_S + PUSH_S) * 1e9))
    state = lab.robot_state()
    assert not state.grasped
    assert state.gripper_width_m < 0.05  # the fingers closed on nothing


def test_robot_state_follows_the_push():
    lab = _pushed_lab()
    before = lab.robot_state()
    assert before.grasped and before.gripper_width_m == pytest.approx(0.05)
    assert before.finger_positions_m == (0.025, 0.025)
    assert before.grasp_force_n == 60.0
    assert len(before.joint_positions_rad) == 7 and len(before.joint_efforts_nm) == 7
    # The hand carries the bottle's weight.
    assert before.ee_force_n[2] == pytest.approx(-lab.total_mass_kg * 9.81, abs=0.4)
    lab.advance_to(int((GRASP_END_S + PUSH_S / 2) * 1e9))
    middle = lab.robot_state()
    assert not lab.motion_done()
    assert middle.ee_position_m[0] == pytest.approx(before.ee_position_m[0] + 0.15, abs=1e-6)
    assert max(abs(v) for v in middle.joint_velocities_rad_s) > 0.1
    lab.advance_to(int((GRASP_END_S + PUSH_S + 0.01) * 1e9))
    assert lab.motion_done()
    end = lab.robot_state()
    assert end.ee_position_m[0] == pytest.approx(before.ee_position_m[0] + 0.30, abs=1e-6)
    assert end.joint_positions_rad != before.joint_positions_rad


def test_wrench_carries_the_sloshing_after_the_hand_stops():
    def force_x_after_push(viscosity_cp: float, density: float) -> np.ndarray:
        lab = _pushed_lab(viscosity_cp, density)
        start = int((GRASP_END_S + PUSH_S + 0.05) * 1e9)
        values = []
        for i in range(300):  # 3 s at 100 Hz
            lab.advance_to(start + i * 10_000_000)
            values.append(lab.robot_state().ee_force_n[0])
        return np.array(values)

    water = force_x_after_push(1.0, 998.0)
    soap = force_x_after_push(600.0, 1030.0)
    # Over the first second the sloshing reaction stands well above the 0.03 N noise.
    assert water[:100].std() > 2.5 * soap[:100].std()
    frequency = dominant_frequency_hz(water, 100.0)
    assert frequency == pytest.approx(_pushed_lab().geometry.first_mode_frequency_hz(), rel=0.1)


def test_stop_halts_the_hand_without_shaking_the_bottle_loose():
    lab = _pushed_lab()
    lab.advance_to(int((GRASP_END_S + 0.5) * 1e9))  # peak speed of the push
    x = lab.robot_state().ee_position_m[0]
    lab.stop()
    lab.advance_to(int((GRASP_END_S + 0.6) * 1e9))
    assert lab.motion_done()
    halted = lab.robot_state().ee_position_m[0]
    assert 0.0 < halted - x < 0.013
    lab.advance_to(int((GRASP_END_S + 1.5) * 1e9))
    assert lab.robot_state().ee_position_m[0] == pytest.approx(halted)
    assert lab.slip_m() < 1e-3 and lab.robot_state().grasped


def test_bad_commands_raise_sim_error():
    lab = _pushed_lab()
    lab.advance_to(int(0.8e9))
    with pytest.raises(SimError, match="never goes backwards"):
        lab.advance_to(int(0.7e9))
    with pytest.raises(SimError, match="in progress"):
        lab.command_linear_move((0.1, 0, 0), 1.0)
    lab.stop()
    lab.advance_to(int(1.0e9))
    with pytest.raises(SimError, match="duration ≥"):
        lab.command_linear_move((0.30, 0, 0), 0.2)
    with pytest.raises(SimError, match="grasp force"):
        lab.command_gripper(0.0, 500.0, 0.1, True)
    with pytest.raises(SimError, match="invalid SimConfig"):
        SimConfig(width_px=0, fill_ml=5000.0)


def test_fluid_class_applies_the_low_shear_factor():
    newtonian = SimLab(SimConfig(viscosity_cp=60.0, density_kg_m3=1050.0, start_time_ns=0))
    mango = SimLab(
        SimConfig(
            viscosity_cp=60.0, density_kg_m3=1050.0, fluid_class="mango_juice", start_time_ns=0
        )
    )
    assert mango.slosh.zeta[0] > 2 * newtonian.slosh.zeta[0]
    water = SimLab(SimConfig(fluid_class="water", start_time_ns=0))
    assert water.slosh.zeta == SimLab(SimConfig(start_time_ns=0)).slosh.zeta
    with pytest.raises(SimError, match="fluid_class 'honey'"):
        SimConfig(fluid_class="honey")
