"""/tf, /robot_description and /sim/scene bytes against the protobuf library, and hostile
bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from hypothesis import given, settings
from hypothesis import strategies as st

from visclab.episode_log import scene_codec as sc
from visclab.robot_model.kinematics import joint_transforms

finite = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    time_ns=st.integers(0, 4_000_000_000_000_000_000),
    q=st.lists(finite, min_size=7, max_size=7),
    fingers=st.tuples(st.floats(0, 0.04), st.floats(0, 0.04)),
    camera=st.booleans(),
)
def test_frame_transforms_decode_like_the_protobuf_library(
    time_ns: int, q: list[float], fingers: tuple[float, float], camera: bool
) -> None:
    transforms = joint_transforms(q, fingers)
    extra: tuple[bytes, ...] = ()
    if camera:
        cam = sc.camera_transform((0.4, -1.0, 0.2), (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))
        transforms.append(cam)
        extra = (sc.constant_transform_bytes(cam),)
    ours, reference = FrameTransforms(), FrameTransforms()
    ours.ParseFromString(sc.encode_frame_transforms(time_ns, q, fingers, extra))
    reference.ParseFromString(sc.reference_encode_frame_transforms(time_ns, transforms))
    assert ours == reference
    decoded = sc.decode_frame_transforms(ours.SerializeToString())
    assert [t.child for t in decoded] == [t[1] for t in transforms]


def test_robot_description_string_round_trip_and_damage() -> None:
    text = "<robot name='panda'>é</robot>"
    data = sc.encode_string_cdr(text)
    assert sc.decode_string_cdr(data) == text
    for bad in (data[:6], b"\x01\x00" + data[2:], data[:4] + b"\xff\xff\xff\x7f" + data[8:]):
        with pytest.raises((ValueError, Exception)):
            sc.decode_string_cdr(bad)


def test_point_cloud_round_trip_and_foreign_layouts() -> None:
    points = np.array([[0.1, 0.2, 0.3], [-1.0, 0.0, 2.5]])
    colors = np.array([[1, 2, 3, 4], [250, 251, 252, 253]], dtype=np.uint8)
    time_ns, got_points, got_colors = sc.decode_point_cloud(
        sc.encode_point_cloud(123, points, colors)
    )
    assert time_ns == 123
    assert np.allclose(got_points, points, atol=1e-6) and np.array_equal(got_colors, colors)
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

    other = PointCloud(point_stride=12, data=bytes(24))
    with pytest.raises(ValueError, match="not a visclab scene"):
        sc.decode_point_cloud(other.SerializeToString())
    msg = PointCloud()
    msg.ParseFromString(sc.encode_point_cloud(1, points, colors))
    msg.data = msg.data[:-3]
    with pytest.raises(ValueError, match="whole number"):
        sc.decode_point_cloud(msg.SerializeToString())


def test_damaged_scene_messages_are_one_clear_error(tmp_path, synth) -> None:
    from visclab.episode_log import EpisodeReader, EpisodeWriter
    from visclab.episode_log.errors import CorruptLogError, LogError
    from visclab.formats.log_schema import TOPIC_SIM_SCENE, TOPIC_TF
    from visclab.view.recordings import save_recordings

    written = synth.write_episode(tmp_path / "ok.mcap", n_frames=3, n_states=5)
    reader = EpisodeReader(written.path)
    assert reader.camera_pose() is None  # the synthetic log has no camera pose
    assert list(reader.scene_points()) == []
    for topic in (TOPIC_TF, TOPIC_SIM_SCENE):
        bad = tmp_path / f"with{topic.replace('/', '_')}.mcap"
        with EpisodeWriter(bad, reader.metadata) as writer:
            for frame in reader.jpeg_frames():
                writer.write_frame(frame)
            writer._add(topic, 1, 1, b"\xff\xff\xff garbage", 0)  # a damaged message
        with pytest.raises(CorruptLogError, match="3D-scene message") as caught:
            if topic == TOPIC_TF:
                EpisodeReader(bad).camera_pose()
            else:
                list(EpisodeReader(bad).scene_points())
        assert "\n" not in str(caught.value)
        with pytest.raises(LogError):
            save_recordings([bad], tmp_path / f"{topic.replace('/', '_')}.rrd")
