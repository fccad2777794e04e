"""Push-end detection from measured state, and the paper's mask-video labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from visclab.formats.log_schema import EVENT_PUSH_END, EVENT_PUSH_START, RobotStateArrays
from visclab.processing import ProcessingConfig, ProcessingError
from visclab.processing.labels import LabelMap, paper_label, parse_mask_name
from visclab.processing.trim import find_push_end, motion_resumes_ns

RATE_HZ = 100


def _state(x_m: np.ndarray, start_ns: int = 10**18) -> RobotStateArrays:
    n = x_m.size
    zeros = lambda k: np.zeros((n, k))  # noqa: E731
    position = np.column_stack([x_m, np.zeros(n), np.full(n, 0.2)])
    return RobotStateArrays(
        time_ns=start_ns + np.arange(n, dtype=np.int64) * (10**9 // RATE_HZ),
        joint_positions_rad=zeros(7),
        joint_velocities_rad_s=zeros(7),
        joint_efforts_nm=zeros(7),
        finger_positions_m=zeros(2),
        ee_position_m=position,
        ee_orientation_xyzw=zeros(4),
        ee_force_n=zeros(3),
        ee_torque_nm=zeros(3),
        gripper_width_m=np.zeros(n),
        grasp_force_n=np.full(n, 60.0),
        grasped=np.ones(n, bool),
    )


def _push(start_s: float, duration_s: float, total_s: float, rng=None) -> np.ndarray:
    """A 0.3 m minimum-jerk push, then still (plus measurement noise)."""
    t = np.arange(int(total_s * RATE_HZ)) / RATE_HZ
    tau = np.clip((t - start_s) / duration_s, 0, 1)
    x = 0.3 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    if rng is not None:
        x = x + rng.normal(0, 2e-6, x.size)
    return x


def test_push_end_from_measured_speed() -> None:
    state = _state(_push(1.0, 1.0, 5.0, np.random.default_rng(0)))
    t0 = int(state.time_ns[0])
    events = {EVENT_PUSH_START: t0 + int(1.0e9), EVENT_PUSH_END: t0 + int(2.5e9)}
    push = find_push_end(state, events, ProcessingConfig(), "x.mcap")
    assert push.method == "robot_state"
    # Min-jerk speed falls under 0.01 m/s ≈ 0.04 s before the nominal end (2.0 s).
    assert 1.9e9 < push.time_ns - t0 <= 2.0e9


def test_pause_shorter_than_still_time_is_not_the_end() -> None:
    x = np.concatenate([_push(0.5, 0.6, 1.1), 0.3 + _push(0.1, 0.6, 3.0)])  # two strokes
    state = _state(x)
    t0 = int(state.time_ns[0])
    push = find_push_end(state, {}, ProcessingConfig(push_still_s=0.3), "x.mcap")
    assert push.time_ns - t0 > 1.1e9 + 0.6e9  # after the second stroke, not the first


def test_falls_back_to_the_event_then_fails() -> None:
    still = _state(np.zeros(300))
    t0 = int(still.time_ns[0])
    push = find_push_end(still, {EVENT_PUSH_END: t0 + 7}, ProcessingConfig(), "x.mcap")
    assert push.method == "event" and push.time_ns == t0 + 7
    with pytest.raises(ProcessingError, match=r"x\.mcap: no push found"):
        find_push_end(still, {}, ProcessingConfig(), "x.mcap")


def test_paper_labels() -> None:
    assert parse_mask_name(Path("dish_02_Masks.avi")) == ("dish", 2)
    assert parse_mask_name(Path("vol120_17_Masks.avi")) == ("vol120", 17)
    assert paper_label("dish")[:2] == ("dish_soap", 650.0)
    assert paper_label("mango")[0] == "mango_juice"
    expected = {
        0: 1.01,
        40: 1.77,
        60: 2.50,
        80: 3.75,
        100: 6.05,
        120: 10.96,
        140: 22.94,
        180: 234.6,
    }
    for ml, cp in expected.items():
        fluid, viscosity, provenance, percent = paper_label(f"vol{ml}")
        assert (fluid, viscosity, percent) == ("glycerol", cp, ml / 2)
        assert "Table 3" in provenance
    fluid, viscosity, provenance, _ = paper_label("vol20")  # 10 %: not a paper level
    assert 1.01 < viscosity < 1.77 and "Cheng" in provenance
    with pytest.raises(ProcessingError, match="unknown sample 'honey'"):
        paper_label("honey")
    with pytest.raises(ProcessingError, match="more than the 200 mL"):
        paper_label("vol250")


def test_label_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "labels.yaml"
    bad.write_text("samples:\n  coffee: {fluid_class: coffee}\n")
    with pytest.raises(ProcessingError, match=r"coffee.*viscosity_cp"):
        LabelMap(bad)
    with pytest.raises(ProcessingError, match="cannot read the label file"):
        LabelMap(tmp_path / "missing.yaml")


def test_motion_resuming_after_the_settle_is_found() -> None:
    x = np.concatenate([_push(0.5, 1.0, 4.0), 0.3 - _push(0.0, 1.0, 1.5)])  # push, settle, back
    state = _state(x)
    t0 = int(state.time_ns[0])
    config = ProcessingConfig()
    push = find_push_end(state, {}, config, "x.mcap")
    resumes = motion_resumes_ns(state, push.time_ns, config)
    assert resumes is not None and 4.0e9 < resumes - t0 < 4.2e9
    assert motion_resumes_ns(_state(_push(0.5, 1.0, 4.0)), push.time_ns, config) is None
