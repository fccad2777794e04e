"""Write a synthetic episode, read it back: bytes, values and timestamps must be identical."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from visclab.episode_log import EpisodeReader, EpisodeWriter, LogError, LogExistsError
from visclab.formats.log_schema import METADATA_NAME, TOPICS, EpisodeEvent


def test_jpeg_bytes_and_capture_times_come_back_identical(episode, synth) -> None:
    reader = EpisodeReader(episode.path)
    assert reader.frame_count == 300
    back = list(reader.jpeg_frames())
    assert [f.jpeg for f in back] == [f.jpeg for f in episode.frames]
    assert [f.capture_time_ns for f in back] == [f.capture_time_ns for f in episode.frames]
    assert [f.frame_index for f in back] == list(range(300))
    assert {(f.width, f.height) for f in back} == {(64, 48)}
    np.testing.assert_array_equal(
        reader.frame_times_ns(), [f.capture_time_ns for f in episode.frames]
    )
    np.testing.assert_array_equal(reader.frame_indices(), np.arange(300))


def test_robot_state_arrays_are_exact(episode, synth) -> None:
    arrays = EpisodeReader(episode.path).robot_state()
    assert len(arrays) == 1000
    expected = episode.states
    np.testing.assert_array_equal(arrays.time_ns, [s.time_ns for s in expected])
    for name in (
        "joint_positions_rad",
        "joint_velocities_rad_s",
        "joint_efforts_nm",
        "finger_positions_m",
        "ee_position_m",
        "ee_orientation_xyzw",
        "ee_force_n",
        "ee_torque_nm",
        "gripper_width_m",
        "grasp_force_n",
        "grasped",
    ):
        np.testing.assert_array_equal(
            getattr(arrays, name), np.asarray([getattr(s, name) for s in expected]), err_msg=name
        )
    assert arrays.time_ns.dtype == np.int64


def test_metadata_protocol_events_calibration_surface(episode, synth) -> None:
    reader = EpisodeReader(episode.path)
    assert reader.metadata == synth.metadata()
    assert reader.protocol_yaml == synth.protocol_yaml
    assert reader.events() == episode.events
    assert reader.close_status == "complete"
    calibration = reader.calibration()
    assert calibration is not None and (calibration.width, calibration.height) == (64, 48)
    assert calibration.k[0, 0] == 50 and calibration.k[1, 2] == 24
    surface = reader.fluid_surface()
    assert surface is not None and surface.height_m.shape == (300, 8)
    np.testing.assert_array_equal(surface.frame_index, np.arange(300))


def test_reduced_decode_matches_opencv(episode, synth) -> None:
    reader = EpisodeReader(episode.path)
    full = list(reader.frames(start=10, stop=13))
    assert [f.index for f in full] == [10, 11, 12]
    assert full[0].image.shape == (48, 64, 3) and full[0].image.dtype == np.uint8
    expected = cv2.imdecode(np.frombuffer(episode.frames[10].jpeg, np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(full[0].image, expected)
    for k in (2, 4, 8):
        (small,) = reader.frames(start=5, stop=6, reduce=k)
        assert small.image.shape == (48 // k, 64 // k, 3)
    with pytest.raises(LogError, match="reduce must be"):
        next(reader.frames(reduce=3))


def test_topics_and_schemas_match_the_design_card_for_a_foreign_reader(episode, synth) -> None:
    """The stock mcap readers (with their protobuf and ROS 2 decoders) decode every topic."""
    with open(episode.path, "rb") as f:
        reader = make_reader(f, decoder_factories=[ProtobufDecoderFactory(), Ros2DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        found = {
            c.topic: (c.message_encoding, summary.schemas[c.schema_id].name)
            for c in summary.channels.values()
        }
        encodings = {"protobuf": "protobuf", "ros2msg": "cdr", "json": "json"}
        assert found == {t: (encodings[e], s) for t, (e, s) in TOPICS.items()}
        assert all(chunk.compression in ("", "lz4") for chunk in summary.chunk_indexes)
        decoded = {}
        for _, channel, message, obj in reader.iter_decoded_messages(
            topics=[
                "/robot/ee_wrench",
                "/robot/joint_states",
                "/robot/gripper/width",
                "/robot/gripper/grasp_force",
                "/robot/gripper/grasped",
                "/robot/gripper/finger_positions",
                "/robot/ee_wrench/force",
                "/camera/color",
            ]
        ):
            decoded.setdefault(channel.topic, (message, obj))
        wrench = decoded["/robot/ee_wrench"][1]
        assert wrench.wrench.force.z == 60.0 and wrench.header.frame_id == "panda_link0"
        joints = decoded["/robot/joint_states"][1]
        assert list(joints.name) == [f"panda_joint{i}" for i in range(1, 8)]
        assert len(joints.velocity) == len(joints.effort) == 7  # the arm only: no NaN
        assert all(np.isfinite([*joints.position, *joints.velocity, *joints.effort]))
        first = synth.state(0, synth.t0_ns)
        for topic, label, values in (
            ("/robot/gripper/width", "gripper_width_m", [first.gripper_width_m]),
            ("/robot/gripper/grasp_force", "grasp_force_n", [0.0]),
            ("/robot/gripper/grasped", "grasped_0_or_1", [0.0]),
            ("/robot/gripper/finger_positions", "finger_positions_m", [*first.finger_positions_m]),
            ("/robot/ee_wrench/force", "ee_force_xyz_n", [*first.ee_force_n]),
        ):
            message, array = decoded[topic]
            assert [d.label for d in array.layout.dim] == [label], topic
            assert list(array.data) == values, topic
            assert message.publish_time == synth.t0_ns, topic
        image_message, image = decoded["/camera/color"]
        assert image.format == "jpeg" and image.timestamp.ToNanoseconds() == synth.t0_ns
        assert image_message.publish_time == synth.t0_ns and image_message.sequence == 0
        metadata_names = [m.name for m in reader.iter_metadata()]
        assert metadata_names[0] == METADATA_NAME


def test_chunks_span_at_most_half_a_second(episode, synth) -> None:
    with open(episode.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 10
    spans = [c.message_end_time - c.message_start_time for c in summary.chunk_indexes]
    assert max(spans) < 500_000_000


def test_writer_refuses_to_overwrite_and_leaves_the_old_log_intact(episode, synth) -> None:
    before = episode.path.read_bytes()
    with pytest.raises(LogExistsError, match="never overwritten"):
        EpisodeWriter(episode.path, synth.metadata())
    assert episode.path.read_bytes() == before


def test_partial_name_while_writing_then_renamed(tmp_path: Path, synth) -> None:
    path = tmp_path / "ep.mcap"
    writer = EpisodeWriter(path, synth.metadata())
    writer.write_state(synth.state(0, synth.t0_ns))
    assert not path.exists() and (tmp_path / "ep.mcap.partial").exists()
    assert writer.close() == path
    assert path.exists() and not (tmp_path / "ep.mcap.partial").exists()
    with pytest.raises(LogExistsError):
        EpisodeWriter(path, synth.metadata())


def test_exception_inside_with_still_finalises_a_readable_aborted_log(
    tmp_path: Path, synth
) -> None:
    path = tmp_path / "ep.mcap"
    with (
        pytest.raises(RuntimeError, match="camera unplugged"),
        EpisodeWriter(path, synth.metadata()) as w,
    ):
        for i in range(50):
            w.write_state(synth.state(i, synth.t0_ns + i * 10_000_000))
        w.write_event(EpisodeEvent(synth.t0_ns + 500_000_000, "aborted", "camera unplugged"))
        raise RuntimeError("camera unplugged")
    reader = EpisodeReader(path)
    assert reader.close_status == "aborted"
    assert len(reader.robot_state()) == 50
    assert reader.events()[-1] == EpisodeEvent(
        synth.t0_ns + 500_000_000, "aborted", "camera unplugged"
    )


def test_writer_into_missing_folder_is_a_clear_error(tmp_path: Path, synth) -> None:
    with pytest.raises(LogError, match="does not exist"):
        EpisodeWriter(tmp_path / "nope" / "ep.mcap", synth.metadata())


def test_empty_episode_has_zero_frames(tmp_path: Path, synth) -> None:
    written = synth.write_episode(tmp_path / "ep.mcap", n_frames=0, n_states=20)
    reader = EpisodeReader(written.path)
    assert reader.frame_count == 0 and list(reader.frames()) == []
    assert len(reader.robot_state()) == 20
