"""Our hand-built encoders must produce exactly what the reference libraries produce."""

from __future__ import annotations

import pytest

from visclab.episode_log import codec


@pytest.mark.parametrize("i", [0, 1, 37, 999])
def test_cdr_encoders_are_byte_identical_to_mcap_ros2(i: int, synth) -> None:
    sample = synth.state(i, synth.t0_ns + i * 1_234_567)
    joint_state = "sensor_msgs/msg/JointState"
    cases = [
        (joint_state, codec.encode_joint_state, codec.joint_state_message),
        (joint_state, codec.encode_legacy_joint_state, codec.legacy_joint_state_message),
        (joint_state, codec.encode_legacy_gripper, codec.legacy_gripper_message),
        ("geometry_msgs/msg/WrenchStamped", codec.encode_wrench, codec.wrench_message),
    ]
    for datatype, encode, message in cases:
        reference = codec.reference_ros2_encoder(datatype)(message(sample))
        assert encode(sample) == reference, encode.__name__
    array_reference = codec.reference_ros2_encoder("std_msgs/msg/Float64MultiArray")
    values = codec.float_array_values(sample)
    for topic, data in codec.encode_float_arrays(sample):
        assert data == array_reference(codec.float_array_message(topic, values[topic])), topic
        label = codec.FLOAT_ARRAY_LABELS[topic][0]
        assert codec.decode_float_array_cdr(data) == (label, values[topic]), topic


@pytest.mark.parametrize("time_ns", [0, 1, 999_999_999, 1_765_000_000_123_456_789])
@pytest.mark.parametrize("size", [0, 1, 127, 128, 300_000])
def test_image_encoder_is_byte_identical_to_protobuf(time_ns: int, size: int) -> None:
    jpeg = bytes(range(256)) * (size // 256) + bytes(size % 256)
    assert codec.encode_image(jpeg, time_ns) == codec.reference_encode_image(jpeg, time_ns)
    assert codec.decode_image(codec.encode_image(jpeg, time_ns)) == (jpeg, time_ns)


def test_event_detail_round_trips_even_with_colons() -> None:
    from visclab.formats.log_schema import EpisodeEvent

    for event in (
        EpisodeEvent(5, "fault", "joint 4: torque limit: 87 N m"),
        EpisodeEvent(6, "push_end"),
        EpisodeEvent(7, "free text event", ""),
    ):
        assert codec.decode_event(codec.encode_event(event)) == event


def test_cdr_decoders_agree_with_mcap_ros2(synth) -> None:
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()

    def reference(datatype: str, schema_id: int):
        msgdef = codec.ROS2_MSGDEFS[datatype].encode()
        schema = Schema(id=schema_id, data=msgdef, encoding="ros2msg", name=datatype)
        return factory.decoder_for("cdr", schema)

    joint_ref = reference("sensor_msgs/msg/JointState", 1)
    wrench_ref = reference("geometry_msgs/msg/WrenchStamped", 2)
    sample = synth.state(123, synth.t0_ns + 987_654_321)
    data = codec.encode_joint_state(sample)
    stamp_ns, names, position, velocity, effort = codec.decode_joint_state_cdr(data)
    expected = joint_ref(data)
    assert stamp_ns == codec.stamp_to_ns(expected.header.stamp) == sample.time_ns
    assert list(names) == list(expected.name)
    assert list(position) == list(expected.position)
    assert effort == tuple(expected.effort) and len(velocity) == len(names) == 7
    data = codec.encode_wrench(sample)
    stamp_ns, force, torque = codec.decode_wrench_stamped_cdr(data)
    expected = wrench_ref(data)
    assert force == (expected.wrench.force.x, expected.wrench.force.y, expected.wrench.force.z)
    assert torque == sample.ee_torque_nm and stamp_ns == sample.time_ns


def test_cdr_decoder_rejects_big_endian() -> None:
    with pytest.raises(ValueError, match="little-endian"):
        codec.decode_joint_state_cdr(b"\x00\x00\x00\x00" + bytes(40))
