"""Depth images in the episode log: ``foxglove.RawImage`` 16UC1 (mm) on a camera's depth
topic, written only for a camera whose metadata says it records depth, read back as
written, and a damaged one named as damage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from mcap.reader import make_reader

from visclab.episode_log import EpisodeReader, EpisodeWriter, codec, inspect_log
from visclab.episode_log.errors import CorruptLogError, LogError
from visclab.formats.log_schema import DepthFrame

T0_NS = 1_765_000_000_000_000_000
WITH_DEPTH = {"camera.main.depth": "8x6"}


def _write(synth, path: Path, frames: list[DepthFrame], **extra: str) -> Path:
    with EpisodeWriter(path, synth.metadata(**extra)) as writer:
        for frame in frames:
            writer.write_depth(frame)
    return path


def _frames(count: int) -> list[DepthFrame]:
    rng = np.random.default_rng(0)
    return [
        DepthFrame(rng.integers(0, 2**16, (6, 8), dtype=np.uint16), T0_NS + i * 33_333_333, i)
        for i in range(count)
    ]


def test_depth_frames_read_back_as_written_on_their_topic(synth, tmp_path: Path) -> None:
    frames = _frames(5)
    log = _write(synth, tmp_path / "d.mcap", frames, **WITH_DEPTH)
    reader = EpisodeReader(log)
    assert reader.depth_count == 5
    for written, read in zip(frames, reader.depth_frames(), strict=True):
        np.testing.assert_array_equal(read.depth_mm, written.depth_mm)
        assert (read.capture_time_ns, read.frame_index) == (
            written.capture_time_ns,
            written.frame_index,
        )
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    depth = next(c for c in summary.channels.values() if c.topic == "/camera/depth")
    assert summary.schemas[depth.schema_id].name == "foxglove.RawImage"


def test_a_log_refuses_depth_for_a_camera_that_records_none(synth, tmp_path: Path) -> None:
    with (
        EpisodeWriter(tmp_path / "e.mcap", synth.metadata()) as writer,
        pytest.raises(LogError, match=r"camera 'main' records no depth"),
    ):
        writer.write_depth(_frames(1)[0])
    reader = EpisodeReader(tmp_path / "e.mcap")
    assert reader.depth_count == 0 and list(reader.depth_frames()) == []
    assert "/camera/depth" not in reader.topics


def test_a_damaged_depth_message_is_named_as_damage(synth, tmp_path: Path) -> None:
    log = _write(synth, tmp_path / "d.mcap", _frames(3), **WITH_DEPTH)
    damaged = synth.rewrite_messages(
        log, tmp_path / "bad.mcap", "/camera/depth", lambda data: data[: len(data) // 2]
    )
    with pytest.raises(CorruptLogError, match=r"/camera/depth message .* not a depth image"):
        list(EpisodeReader(damaged).depth_frames())


@settings(max_examples=50, deadline=None)
@given(
    depth=arrays(np.uint16, st.tuples(st.integers(1, 12), st.integers(1, 12))),
    time_ns=st.integers(0, 2**62),
)
def test_depth_images_round_trip_through_the_codec(depth: np.ndarray, time_ns: int) -> None:
    capture_ns, decoded = codec.decode_depth(codec.encode_depth(depth, time_ns, "camera"))
    assert capture_ns == time_ns and decoded.dtype == np.uint16
    np.testing.assert_array_equal(decoded, depth)


@settings(max_examples=100, deadline=None)
@given(data=st.binary(max_size=64))
def test_any_bytes_decode_as_a_depth_image_or_raise_a_value_error(data: bytes) -> None:
    try:
        _, depth = codec.decode_depth(data)
    except ValueError:
        return
    assert depth.dtype == np.uint16 and depth.ndim == 2


def test_info_counts_each_cameras_depth_images(synth, run_cli, tmp_path: Path) -> None:
    log = _write(synth, tmp_path / "d.mcap", _frames(4), **WITH_DEPTH)
    assert inspect_log(log).cameras["main"].depth_images == 4
    printed = run_cli("info", log)
    assert printed.returncode == 0, printed.stderr
    assert "main: 4 images" in printed.stdout
    plain = _write(synth, tmp_path / "plain.mcap", [])
    assert "images" not in run_cli("info", plain).stdout
