"""The 3D scene of a real simulated episode log (issue 14): forward kinematics of the
logged joints against the logged TCP, /tf connecting every frame to the base, the robot
description, the camera pose and the bottle / fluid points."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rich.console import Console

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader
from visclab.episode_log.scene_codec import (
    decode_frame_transforms,
    decode_point_cloud,
    decode_string_cdr,
)
from visclab.formats.log_schema import (
    BASE_FRAME,
    CAMERA_FRAME,
    ROBOT_DESCRIPTION_ATTACHMENT_NAME,
    TOPIC_ROBOT_DESCRIPTION,
    TOPIC_SIM_SCENE,
    TOPIC_TF,
)
from visclab.robot_model import kinematics
from visclab.robot_model.urdf import shipped_urdf

from .conftest import SMALL, SMOKE


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("scene")
    result = record_session(
        SMOKE,
        SessionOptions(
            out=out,
            fast=True,
            yes=True,
            resolution=SMALL,
            only=["water"],
            repetitions=1,
            console=Console(file=io.StringIO()),
            session_id="scene-1",
        ),
    )
    return result.episodes[0]


def _messages(path: Path, topic: str) -> list[bytes]:
    with path.open("rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def test_forward_kinematics_of_logged_joints_gives_the_logged_tcp(sim_log: Path) -> None:
    state = EpisodeReader(sim_log).robot_state()
    assert len(state) > 300
    travel = np.ptp(state.ee_position_m[:, 0])
    assert travel > 0.2  # the push moved the hand
    worst_m = worst_rad = 0.0
    for q, p, xyzw in zip(
        state.joint_positions_rad, state.ee_position_m, state.ee_orientation_xyzw, strict=True
    ):
        position, orientation = kinematics.tcp_pose(q)
        worst_m = max(worst_m, float(np.linalg.norm(position - p)))
        worst_rad = max(worst_rad, 2 * np.arccos(min(1.0, abs(float(np.dot(orientation, xyzw))))))
    assert worst_m < 1e-3 and worst_rad < 1e-3
    assert not any(kinematics.within_limits(q) for q in state.joint_positions_rad)
    # the joints really move with the hand (not a fixed configuration)
    assert np.ptp(state.joint_positions_rad[:, 1]) > 0.1


def test_tf_connects_every_frame_to_base_and_matches_fk(sim_log: Path) -> None:
    reader = EpisodeReader(sim_log)
    tf = _messages(sim_log, TOPIC_TF)
    assert len(tf) == reader.message_count("/robot/joint_states")
    state = reader.robot_state()
    for index in (0, len(tf) // 2, len(tf) - 1):
        transforms = decode_frame_transforms(tf[index])
        assert {t.time_ns for t in transforms} == {int(state.time_ns[index])}
        parents = {t.child: t.parent for t in transforms}
        for child in parents:
            frame, hops = child, 0
            while frame != BASE_FRAME:
                frame, hops = parents[frame], hops + 1
                assert hops < 20
        assert CAMERA_FRAME in parents and parents[CAMERA_FRAME] == BASE_FRAME
        poses = {BASE_FRAME: np.eye(4)}
        for t in transforms:  # parents come before children
            poses[t.child] = poses[t.parent] @ kinematics.pose_matrix(
                t.translation_m, t.rotation_xyzw
            )
        assert np.linalg.norm(poses["panda_hand_tcp"][:3, 3] - state.ee_position_m[index]) < 1e-3


def test_robot_description_camera_and_scene(sim_log: Path) -> None:
    (description,) = _messages(sim_log, TOPIC_ROBOT_DESCRIPTION)
    assert decode_string_cdr(description) == shipped_urdf()
    with sim_log.open("rb") as f:
        attachments = {a.name: a for a in make_reader(f).iter_attachments()}
    assert attachments[ROBOT_DESCRIPTION_ATTACHMENT_NAME].data.decode() == shipped_urdf()
    reader = EpisodeReader(sim_log)
    camera = next(
        t
        for t in decode_frame_transforms(_messages(sim_log, TOPIC_TF)[0])
        if t.child == CAMERA_FRAME
    )
    # the camera looks along +y at the bottle's plane from 1 m: the TCP projects into the image
    calibration = reader.calibration()
    assert calibration is not None
    pose = kinematics.pose_matrix(camera.translation_m, camera.rotation_xyzw)
    tcp = reader.robot_state().ee_position_m[0]
    in_camera = np.linalg.inv(pose) @ np.append(tcp, 1.0)
    assert in_camera[2] == pytest.approx(1.0, abs=1e-6)
    u, v, w = calibration.k @ in_camera[:3]
    assert 0 <= u / w <= calibration.width and 0 <= v / w <= calibration.height
    scenes = _messages(sim_log, TOPIC_SIM_SCENE)
    assert len(scenes) == reader.frame_count
    _, points, colors = decode_point_cloud(scenes[0])
    assert points.shape[0] == colors.shape[0] > 100 and np.all(np.isfinite(points))
    # the points are around the hand: the bottle is held at the TCP
    assert np.linalg.norm(points.mean(axis=0) - tcp) < 0.05
