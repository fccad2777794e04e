"""Logs of the format 2 layout (issue 43 item 3 changed the robot topics) still read.

The old log is written by today's writer switched back to the format 2 layout: its
``TOPICS`` and encoders (kept in :mod:`visclab.episode_log.codec`, byte-identical to what
format 2 wrote: ``test_codec`` checks them against mcap-ros2's reference encoder).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from visclab.episode_log import EpisodeReader, codec
from visclab.episode_log import writer as writer_module
from visclab.formats import log_schema

FORMAT_2_TOPICS = {
    topic: schema
    for topic, schema in log_schema.TOPICS.items()
    if schema[1] != "std_msgs/msg/Float64MultiArray"
} | {log_schema.TOPIC_GRIPPER: ("ros2msg", "sensor_msgs/msg/JointState")}


@pytest.fixture
def format_2_log(synth, tmp_path: Path, monkeypatch) -> object:
    monkeypatch.setattr(writer_module, "TOPICS", FORMAT_2_TOPICS)
    monkeypatch.setattr(codec, "encode_joint_state", codec.encode_legacy_joint_state)
    monkeypatch.setattr(
        codec,
        "encode_float_arrays",
        lambda sample: [(log_schema.TOPIC_GRIPPER, codec.encode_legacy_gripper(sample))],
    )
    meta = synth.metadata()
    meta.log_format_version = 2
    written = synth.write_episode(tmp_path / "format2.mcap", n_frames=60, n_states=200, meta=meta)
    monkeypatch.undo()
    return written


def test_the_format_2_log_has_the_old_layout(format_2_log) -> None:
    with open(format_2_log.path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics["/robot/gripper"] == "sensor_msgs/msg/JointState"
        assert "/robot/gripper/width" not in topics
        decoded = {}
        for _, channel, _, obj in reader.iter_decoded_messages(
            topics=["/robot/joint_states", "/robot/gripper"]
        ):
            decoded.setdefault(channel.topic, obj)
    assert len(decoded["/robot/joint_states"].name) == 9
    assert np.isnan(decoded["/robot/joint_states"].velocity[7])
    assert list(decoded["/robot/gripper"].name) == list(codec.GRIPPER_NAMES)


def test_a_format_2_log_reads_as_before(format_2_log) -> None:
    reader = EpisodeReader(format_2_log.path)
    assert reader.metadata.log_format_version == 2
    arrays = reader.robot_state()
    assert len(arrays) == 200
    for name in (
        "joint_positions_rad",
        "joint_velocities_rad_s",
        "joint_efforts_nm",
        "finger_positions_m",
        "gripper_width_m",
        "grasp_force_n",
        "grasped",
        "ee_force_n",
    ):
        expected = np.asarray([getattr(s, name) for s in format_2_log.states])
        np.testing.assert_array_equal(getattr(arrays, name), expected, err_msg=name)


def test_qa_reads_the_gripper_of_both_layouts(format_2_log, synth, tmp_path: Path) -> None:
    from visclab.qa.inputs import read_qa_inputs

    new = synth.write_episode(tmp_path / "format3.mcap", n_frames=60, n_states=200)
    for written in (format_2_log, new):
        inputs = read_qa_inputs(written.path)
        expected = np.asarray([s.gripper_width_m for s in written.states])
        np.testing.assert_array_equal(inputs.gripper_width_m, expected)
        np.testing.assert_array_equal(
            inputs.grasped, np.asarray([s.grasped for s in written.states])
        )
        np.testing.assert_array_equal(
            inputs.grasp_force_n, np.asarray([s.grasp_force_n for s in written.states])
        )


def test_a_new_log_says_format_3(synth, tmp_path: Path) -> None:
    written = synth.write_episode(tmp_path / "new.mcap", n_frames=5, n_states=20)
    assert EpisodeReader(written.path).metadata.log_format_version == 3
