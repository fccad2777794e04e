"""``camera.pose`` of the protocol: validated, passed to the real camera, logged on /tf."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from visclab.collection import parse_protocol
from visclab.collection.backends import CAMERAS
from visclab.collection.clock import WallClock
from visclab.episode_log import EpisodeWriter
from visclab.episode_log.errors import LogError
from visclab.episode_log.scene_codec import decode_frame_transforms
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import CAMERA_FRAME, TOPIC_TF, EpisodeMetadata, RobotStateSample

from .conftest import SMOKE

POSE = {"position_m": [0.45, -0.9, 0.3], "orientation_xyzw": [-0.7071068, 0.0, 0.0, 0.7071068]}


def _with_pose(pose: object) -> str:
    data = yaml.safe_load(SMOKE.read_text())
    data["camera"]["pose"] = pose
    return yaml.safe_dump(data, sort_keys=False)


def test_camera_pose_reaches_the_opencv_camera(tmp_path: Path) -> None:
    protocol = parse_protocol(_with_pose(POSE), "with-pose")
    assert protocol.camera.pose is not None
    camera = CAMERAS["opencv"](str(tmp_path / "v.avi"), WallClock(), protocol, (160, 120))
    position, orientation = camera.pose_in_base()  # type: ignore[misc]
    assert position == (0.45, -0.9, 0.3) and orientation[3] == pytest.approx(math.sqrt(0.5))
    no_pose = parse_protocol(SMOKE.read_text(), "smoke")
    assert no_pose.camera.pose is None
    camera = CAMERAS["opencv"](str(tmp_path / "v.avi"), WallClock(), no_pose, (160, 120))
    assert camera.pose_in_base() is None


@pytest.mark.parametrize(
    ("pose", "message"),
    [
        ({**POSE, "orientation_xyzw": [0, 0, 0, 2]}, "unit quaternion"),
        ({**POSE, "orientation_xyzw": [0, 0, 1]}, "orientation_xyzw"),
        ({**POSE, "position_m": [100, 0, 0]}, "more than 10 m"),
        ({**POSE, "position_m": [".nan", 0, 0]}, "position_m"),
        ({**POSE, "frame": "optical"}, "frame"),
        ({"position_m": [0, 0, 0]}, "orientation_xyzw"),
    ],
)
def test_bad_camera_pose_is_one_clear_error(pose: dict, message: str) -> None:
    text = _with_pose(pose).replace("'.nan'", ".nan")
    with pytest.raises(FormatError, match=message) as caught:
        parse_protocol(text, "bad-pose")
    assert "camera.pose" in str(caught.value)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4, max_size=4))
def test_any_quaternion_is_accepted_only_when_unit(values: list[float]) -> None:
    text = _with_pose({**POSE, "orientation_xyzw": values})
    finite = all(math.isfinite(v) for v in values)
    unit = finite and abs(math.sqrt(sum(v * v for v in values)) - 1.0) <= 1e-3
    if unit:
        assert parse_protocol(text, "q").camera.pose is not None
    else:
        with pytest.raises(FormatError):
            parse_protocol(text, "q")


def _meta() -> EpisodeMetadata:
    return EpisodeMetadata(
        episode_id="s/e",
        session_id="s",
        sample="water",
        repetition=0,
        fluid_class="water",
        viscosity_cp=1.0,
        viscosity_provenance="test",
    )


def _sample(time_ns: int) -> RobotStateSample:
    return RobotStateSample(
        time_ns=time_ns,
        joint_positions_rad=(0.0, -0.5, 0.0, -2.9, 0.0, 2.4, 0.8),
        joint_velocities_rad_s=(0.0,) * 7,
        joint_efforts_nm=(0.0,) * 7,
        finger_positions_m=(0.02, 0.02),
        ee_position_m=(0.3, 0.0, 0.2),
        ee_orientation_xyzw=(1.0, 0.0, 0.0, 0.0),
        ee_force_n=(0.0,) * 3,
        ee_torque_nm=(0.0,) * 3,
        gripper_width_m=0.04,
        grasp_force_n=0.0,
        grasped=False,
    )


def _children(path: Path) -> set[str]:
    with path.open("rb") as f:
        return {
            t.child
            for _, _, m in make_reader(f).iter_messages(topics=[TOPIC_TF])
            for t in decode_frame_transforms(m.data)
        }


def test_camera_transform_only_when_the_pose_is_known(tmp_path: Path) -> None:
    with_pose, without = tmp_path / "a.mcap", tmp_path / "b.mcap"
    with EpisodeWriter(with_pose, _meta()) as writer:
        writer.write_camera_pose(0, (0.45, -0.9, 0.3), (-0.7071068, 0.0, 0.0, 0.7071068))
        writer.write_state(_sample(1_000))
    with EpisodeWriter(without, _meta()) as writer:
        writer.write_state(_sample(1_000))
    assert CAMERA_FRAME in _children(with_pose)
    assert CAMERA_FRAME not in _children(without) and "panda_hand_tcp" in _children(without)
    with EpisodeWriter(tmp_path / "c.mcap", _meta()) as writer:
        for bad in [((math.nan, 0, 0), (0, 0, 0, 1)), ((0, 0, 0), (0, 0, 0, 0))]:
            with pytest.raises(LogError, match="unit quaternion"):
                writer.write_camera_pose(0, *bad)
