"""QA's image scale: from the camera calibration and pose where the log has them, else
from the fluid strip's width; a shallow fill's rounded strip is no slip (issue 42)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from visclab.formats.protocol import CameraPose
from visclab.qa.checks import settle_creep, slip
from visclab.qa.episode import BOTTLE_LENGTH_CM
from visclab.qa.inputs import read_qa_inputs
from visclab.qa.run import limits_for
from visclab.sim.config import SimConfig
from visclab.sim.scene import CAMERA_DISTANCE_M

SMALL_WIDTH_PX = 320  # tests/qa/conftest.py records the session at 320 × 240


def _log(session: Path, stem: str) -> Path:
    return session / "episodes" / f"{stem}.mcap"


def test_the_wrong_fill_passes_the_slip_check_and_a_weak_grasp_fails_it(fault_reports) -> None:
    # clean_004 holds 0.3 of the fill: with the real-segmentation outline its strip is
    # shorter than the bottle, which the strip-width scale read as 2.7 cm of slip.
    wrong_fill = fault_reports["clean_004"].check("grasp.slip")
    assert wrong_fill is not None and wrong_fill.verdict == "pass", wrong_fill
    assert wrong_fill.value < 0.5
    assert "from the camera calibration" in wrong_fill.detail, wrong_fill.detail
    creep = fault_reports["clean_004"].check("grasp.settle_creep")
    assert creep is not None and creep.verdict == "pass", creep
    weak = fault_reports["weak_grasp_000"].check("grasp.slip")
    assert weak is not None and weak.verdict == "fail", weak
    assert weak.value > 1.0 and "from the camera calibration" in weak.detail, weak.detail


def test_the_calibrated_scale_is_the_sim_camera_s(fault_session: Path) -> None:
    episode, _ = limits_for(read_qa_inputs(_log(fault_session, "clean_000")))
    scale = episode.image_scale
    assert scale is not None and scale.source == "camera calibration"
    # the sim's camera: SimConfig.view_width_m across the frame, its pinhole 1 m away
    expected = SMALL_WIDTH_PX / SimConfig().view_width_m / CAMERA_DISTANCE_M / 100
    assert scale.px_per_cm == pytest.approx(expected, rel=1e-6)


def test_without_calibration_the_strip_width_gives_the_scale(fault_session: Path) -> None:
    inputs = read_qa_inputs(_log(fault_session, "clean_000"))
    assert inputs.calibration is not None and inputs.camera_pose is not None
    bare, _ = limits_for(dataclasses.replace(inputs, calibration=None))
    scale = bare.image_scale
    assert scale is not None and scale.source == "strip width"
    start = bare.push_start_ns
    widths = [s.width_px for t, s in bare.strips(0, start)]  # type: ignore[arg-type]
    assert scale.px_per_cm == pytest.approx(np.median(widths) / BOTTLE_LENGTH_CM)
    assert "from the strip width" in slip(bare).detail
    assert settle_creep(bare).detail == scale.describe()
    no_pose, _ = limits_for(dataclasses.replace(inputs, camera_pose=None))
    assert no_pose.image_scale.source == "strip width"  # type: ignore[union-attr]


def test_the_protocol_s_camera_pose_stands_in_for_a_missing_tf(fault_session: Path) -> None:
    inputs = read_qa_inputs(_log(fault_session, "clean_000"))
    logged, _ = limits_for(inputs)
    position, orientation = inputs.camera_pose  # type: ignore[misc]
    no_tf, _ = limits_for(dataclasses.replace(inputs, camera_pose=None))
    with_protocol = dataclasses.replace(
        no_tf, protocol_camera_pose=CameraPose(position_m=position, orientation_xyzw=orientation)
    )
    scale = with_protocol.image_scale
    assert scale is not None and scale.source == "camera calibration"
    assert scale.px_per_cm == pytest.approx(logged.image_scale.px_per_cm)  # type: ignore[union-attr]


def test_a_camera_looking_away_from_the_bottle_falls_back(fault_session: Path) -> None:
    inputs = read_qa_inputs(_log(fault_session, "clean_000"))
    position, _ = inputs.camera_pose  # type: ignore[misc]
    half = math.sqrt(0.5)
    away = dataclasses.replace(inputs, camera_pose=(position, (half, 0.0, 0.0, half)))
    episode, _ = limits_for(away)  # optical axis along base −y: the bottle is behind it
    assert episode.image_scale.source == "strip width"  # type: ignore[union-attr]
