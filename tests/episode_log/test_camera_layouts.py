"""The log's camera layout with several cameras (issue 41 item 4): the primary camera on
the one-camera topics, each further one on its own; logs from before read unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from visclab.episode_log import EpisodeReader
from visclab.episode_log.errors import LogError
from visclab.episode_log.writer import EpisodeWriter
from visclab.formats.log_schema import CameraFrame, EpisodeEvent, camera_topics

T0 = 1_765_000_000_000_000_000


def test_a_log_written_before_several_cameras_reads_as_one_camera(synth, tmp_path: Path) -> None:
    """A log whose ``visclab.episode`` record has no ``cameras`` (every log recorded
    before this change) reads exactly as before, its one camera called ``main``."""
    meta = synth.metadata()
    assert meta.cameras is None  # as an old record parses
    written = synth.write_episode(tmp_path / "old.mcap", n_frames=30, n_states=100, meta=meta)
    reader = EpisodeReader(written.path)
    assert reader.cameras == ["main"]
    assert "cameras" not in reader.metadata.to_record()
    assert reader.frame_count == 30
    assert camera_topics("main", primary=True).color in reader.topics
    assert [f.jpeg for f in reader.jpeg_frames()] == [
        f.jpeg for f in EpisodeReader(written.path, camera="main").jpeg_frames()
    ]
    with pytest.raises(LogError, match="its cameras: main"):
        EpisodeReader(written.path, camera="wide")


def test_the_writer_puts_each_camera_on_its_topics(synth, tmp_path: Path) -> None:
    meta = synth.metadata()
    meta.cameras = "main,top"
    path = tmp_path / "two.mcap"
    k = np.array([[50, 0, 32], [0, 50, 24], [0, 0, 1.0]])
    with EpisodeWriter(path, meta) as writer:
        assert writer.camera_names == ["main", "top"]
        writer.write_calibration(T0, 64, 48, k)
        writer.write_calibration(T0, 64, 48, k * 2, camera="top")
        writer.write_camera_pose(T0, (0.1, -1.0, 0.2), (0.0, 0.0, 0.0, 1.0))
        writer.write_camera_pose(T0, (0.1, -2.0, 0.2), (0.0, 0.0, 0.0, 1.0), camera="top")
        for i in range(5):
            writer.write_frame(CameraFrame(synth.jpeg(i), T0 + i, i, 64, 48))
            writer.write_frame(CameraFrame(synth.jpeg(i + 50), T0 + i, i, 64, 48, camera="top"))
        for i in range(5):
            writer.write_state(synth.state(i, T0 + i))
        writer.write_event(EpisodeEvent(T0, "record_start"))
        with pytest.raises(LogError, match="no camera 'side'"):
            writer.write_frame(CameraFrame(synth.jpeg(0), T0, 0, 64, 48, camera="side"))
    main, top = EpisodeReader(path), EpisodeReader(path, camera="top")
    assert [f.jpeg for f in main.jpeg_frames()] == [synth.jpeg(i) for i in range(5)]
    assert [f.jpeg for f in top.jpeg_frames()] == [synth.jpeg(i + 50) for i in range(5)]
    assert top.message_count(camera_topics("top", primary=False).color) == 5
    calibration = top.calibration()
    assert calibration is not None and calibration.k[0, 0] == 100
    pose = top.camera_pose()
    assert pose is not None and pose.child == "camera_top" and pose.translation_m[1] == -2.0
    primary_pose = main.camera_pose()
    assert primary_pose is not None and primary_pose.translation_m[1] == -1.0
