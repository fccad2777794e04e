"""Two cameras in one episode (issue 41 item 4), on the simulated lab, real files only.

A two-camera protocol (the side camera and ``sim:wide``, the same side view from twice
the distance) is recorded with ``visclab record``; the log is read back with the MCAP
reader, checked by QA, built into a dataset from the second camera and saved as a Rerun
recording. A one-camera protocol's log keeps its layout and reads as before.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from visclab.collection.session import SessionOptions, record_session
from visclab.episode_log import EpisodeReader, inspect_log
from visclab.episode_log.errors import LogError
from visclab.formats.protocol import parse_protocol
from visclab.processing import build_dataset
from visclab.processing.errors import ProcessingError
from visclab.processing.store import DatasetStore
from visclab.qa.run import check_episode, stored_report
from visclab.view.recordings import rrd_row_counts

from .conftest import SMOKE

QUIET = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}
SIDE = (320, 240)
WIDE = (160, 120)


def _visclab(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "from visclab.cli import main; main()", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        env=QUIET,
    )


def _two_camera_protocol(folder: Path) -> Path:
    data = yaml.safe_load((SMOKE.parent / "two-cameras.yaml").read_text())
    data["cameras"][0].update(width_px=SIDE[0], height_px=SIDE[1])
    data["cameras"][1].update(width_px=WIDE[0], height_px=WIDE[1])
    data["samples"] = data["samples"][:1]
    data["repetitions"] = 1
    path = folder / "two.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def two_camera_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("two-cameras")
    protocol = _two_camera_protocol(folder)
    result = _visclab("record", protocol, "--camera", "sim", "--fast", "--yes", "--out", folder)
    assert result.returncode == 0, result.stderr
    (log,) = sorted(folder.glob("*/episodes/*.mcap"))
    return log


@pytest.fixture(scope="module")
def one_camera_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("one-camera")
    data = yaml.safe_load(SMOKE.read_text())
    data["camera"].update(width_px=SIDE[0], height_px=SIDE[1])
    protocol = parse_protocol(yaml.safe_dump(data, sort_keys=False), "smoke-small")
    options = SessionOptions(out=folder, only=["water"], repetitions=1, fast=True, yes=True)
    record_session(protocol, options)
    (log,) = sorted(folder.glob("*/episodes/*.mcap"))
    return log


def _topics(path: Path) -> dict[str, int]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    return {c.topic: counts.get(cid, 0) for cid, c in summary.channels.items()}


def test_each_camera_has_its_topics_frames_calibration_and_tf(two_camera_log: Path) -> None:
    topics = _topics(two_camera_log)
    for topic in ("/camera/color", "/camera/wide/color"):
        assert topics[topic] > 150  # the clip after the push end needs 150
    assert topics["/camera/color"] == topics["/camera/wide/color"]  # both at 30 fps
    assert topics["/camera/calibration"] == topics["/camera/wide/calibration"] == 1
    assert not any(t.startswith("/camera/side") for t in topics)  # the primary: old topics

    side, wide = EpisodeReader(two_camera_log), EpisodeReader(two_camera_log, camera="wide")
    assert side.cameras == wide.cameras == ["side", "wide"]
    assert (side.camera_name, wide.camera_name) == ("side", "wide")
    assert side.frame_count == topics["/camera/color"]
    assert wide.frame_count == topics["/camera/wide/color"]
    first_side, first_wide = next(side.jpeg_frames()), next(wide.jpeg_frames())
    assert (first_side.width, first_side.height) == SIDE
    assert (first_wide.width, first_wide.height) == WIDE
    assert first_wide.camera == "wide" and first_side.camera is None
    assert np.array_equal(side.frame_times_ns(), wide.frame_times_ns())

    calibration_side, calibration_wide = side.calibration(), wide.calibration()
    assert calibration_side is not None and calibration_wide is not None
    assert (calibration_side.width, calibration_side.height) == SIDE
    assert (calibration_wide.width, calibration_wide.height) == WIDE
    pose_side, pose_wide = side.camera_pose(), wide.camera_pose()
    assert pose_side is not None and pose_wide is not None
    assert (pose_side.child, pose_wide.child) == ("camera", "camera_wide")
    assert pose_side.translation_m[1] == pytest.approx(-1.0)  # 1 m in front of the bottle
    assert pose_wide.translation_m[1] == pytest.approx(-2.0)  # the wide one twice as far

    record = side.metadata.to_record()
    assert record["cameras"] == "side,wide"
    assert record["extra.camera.wide.backend"] == "sim:wide"
    assert record["extra.camera.wide.resolution"] == f"{WIDE[0]}x{WIDE[1]}"
    summary = inspect_log(two_camera_log)
    assert list(summary.cameras) == ["side", "wide"]
    assert summary.cameras["wide"].topic == "/camera/wide/color"
    assert summary.cameras["wide"].frames == wide.frame_count
    assert summary.cameras["wide"].dropped_frames == 0


def test_an_unknown_camera_is_one_error_listing_the_logs_cameras(two_camera_log: Path) -> None:
    with pytest.raises(LogError, match="no camera 'top'; its cameras: side, wide"):
        EpisodeReader(two_camera_log, camera="top")


def test_qa_reports_each_camera(two_camera_log: Path) -> None:
    stored = stored_report(two_camera_log)  # the QA written at close
    assert stored is not None
    for report in (stored, check_episode(two_camera_log)):
        names = {c.name for c in report.checks}
        assert {"camera.frames_dropped", "camera.frame_jitter", "camera.largest_gap"} <= names
        wide = {
            "camera.wide.frames_dropped",
            "camera.wide.frame_jitter",
            "camera.wide.largest_gap",
            "timing.wide.frames_after_push",
        }
        assert wide <= names
        for name in wide:
            check = report.check(name)
            assert check is not None and check.verdict == "pass", check


def test_build_dataset_camera_picks_the_second_cameras_frames(
    two_camera_log: Path, tmp_path: Path
) -> None:
    built = {}
    for camera in (None, "wide"):
        out = tmp_path / f"ds-{camera}"
        build_dataset([two_camera_log], out, camera=camera)
        store = DatasetStore.open(out)
        (video,) = store.videos
        built[camera] = (video, np.array(store.video_frames(0)))
    (primary, primary_frames), (wide, wide_frames) = built[None], built["wide"]
    assert tuple(primary.source_size) == SIDE
    assert tuple(wide.source_size) == WIDE  # segmented from the wide camera's frames
    assert wide.details.camera_backend == "sim:wide (camera wide)"
    assert primary.details.camera_backend == "sim"
    assert wide_frames.shape == primary_frames.shape


def test_build_dataset_with_an_unknown_camera_lists_the_logs_cameras(
    two_camera_log: Path, tmp_path: Path
) -> None:
    with pytest.raises(ProcessingError, match="no camera 'top'; cameras: side, wide"):
        build_dataset([two_camera_log], tmp_path / "ds", camera="top")
    result = _visclab("build-dataset", two_camera_log, "--out", tmp_path / "d2", "--camera", "x")
    assert result.returncode != 0
    assert "no camera 'x'; cameras: side, wide" in result.stderr + result.stdout
    assert "Traceback" not in result.stderr


def test_view_holds_both_cameras_images(two_camera_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "two.rrd"
    result = _visclab("view", two_camera_log, "--save", out)
    assert result.returncode == 0, result.stderr
    counts = rrd_row_counts(out)
    reader = EpisodeReader(two_camera_log)
    wide = EpisodeReader(two_camera_log, camera="wide")
    assert counts[("/camera/color", "EncodedImage:blob")] == reader.frame_count
    assert counts[("/camera/wide/color", "EncodedImage:blob")] == wide.frame_count
    assert counts[("/world/camera", "Pinhole:image_from_camera")] == 1
    assert counts[("/world/camera_wide", "Pinhole:image_from_camera")] == 1


def test_a_one_camera_log_keeps_its_layout(one_camera_log: Path) -> None:
    topics = _topics(one_camera_log)
    cameras = [t for t in topics if t.startswith("/camera")]
    assert sorted(cameras) == ["/camera/calibration", "/camera/color", "/camera/timing"]
    reader = EpisodeReader(one_camera_log)
    assert reader.cameras == ["main"] and reader.camera_name == "main"
    named = EpisodeReader(one_camera_log, camera="main")  # its one camera, by name
    assert [f.jpeg for f in named.jpeg_frames(0, 5)] == [f.jpeg for f in reader.jpeg_frames(0, 5)]
    assert named.calibration() is not None and named.camera_pose() is not None
    report = check_episode(one_camera_log)
    assert not [c.name for c in report.checks if c.name.count(".") > 1]  # no further camera
    summary = inspect_log(one_camera_log)
    assert list(summary.cameras) == ["main"]
    assert json.loads(json.dumps(summary.to_dict()))["cameras"]["main"]["topic"] == "/camera/color"


def test_a_protocol_with_a_slow_further_camera_needs_its_settle() -> None:
    data = copy.deepcopy(yaml.safe_load((SMOKE.parent / "two-cameras.yaml").read_text()))
    data["cameras"][1]["fps"] = 15
    from visclab.formats.errors import FormatError

    with pytest.raises(FormatError, match=r"150 frames at 15.0 fps \(camera 'wide'\)"):
        parse_protocol(yaml.safe_dump(data))


def test_a_further_real_camera_films_beside_the_simulated_one(make_video, tmp_path: Path) -> None:
    """A protocol's further camera on a real backend (an MJPG file through OpenCV) is made
    per episode on the episode's clock; its frames, stored as the file holds them, and
    their timing go to its own topics beside the simulated primary camera's."""
    video = make_video(tmp_path / "ext.avi", 600, (160, 120), 30.0)
    data = yaml.safe_load(SMOKE.read_text())
    del data["camera"]
    data["cameras"] = [
        {"name": "side", "width_px": SIDE[0], "height_px": SIDE[1]},
        {"name": "ext", "backend": f"opencv:{video}", "width_px": 160, "height_px": 120},
    ]
    protocol = parse_protocol(yaml.safe_dump(data, sort_keys=False), "with-a-file-camera")
    options = SessionOptions(out=tmp_path / "s", only=["water"], repetitions=1, yes=True)
    result = record_session(protocol, options)
    assert list(result.statuses.values()) == ["recorded"]
    (log,) = sorted((tmp_path / "s").glob("*/episodes/*.mcap"))
    topics = _topics(log)
    assert topics["/camera/ext/color"] > 150 and topics["/camera/color"] > 150
    assert topics["/camera/ext/timing"] == topics["/camera/ext/color"]  # a real camera's clock
    ext = EpisodeReader(log, camera="ext")
    assert set(ext.camera_timing()) == set(ext.frame_indices().tolist())
    first = next(ext.jpeg_frames())
    assert (first.width, first.height) == (160, 120)
    assert ext.metadata.extra["camera.ext.backend"] == f"opencv:{video}"


def test_the_live_view_shows_each_camera(tmp_path: Path) -> None:
    """``record --live`` (to a folder of .rrd files: no viewer here) streams each camera's
    images to its own entity and places each camera in the 3D scene."""
    protocol = parse_protocol(_two_camera_protocol(tmp_path).read_text(), "two")
    live = tmp_path / "live"
    live.mkdir()
    options = SessionOptions(out=tmp_path / "s", fast=True, yes=True, live=live)
    result = record_session(protocol, options)
    assert list(result.statuses.values()) == ["recorded"]
    (rrd,) = sorted(live.glob("*.rrd"))
    counts = rrd_row_counts(rrd)
    assert counts[("/camera/color", "EncodedImage:blob")] > 10
    assert counts[("/camera/wide/color", "EncodedImage:blob")] > 10
    assert counts[("/world/camera_wide", "Pinhole:image_from_camera")] == 1
