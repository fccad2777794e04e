"""Datasets built from simulated-lab episode logs: trim, segment, crop, bad logs."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader, EpisodeWriter
from visclab.formats.dataset_manifest import SURFACE_MOTION_MEASURE, load_manifest
from visclab.formats.log_schema import (
    EVENT_PUSH_END,
    EVENT_PUSH_START,
    EVENT_SETTLE_END,
    RobotStateSample,
)
from visclab.processing import (
    DatasetStore,
    ProcessingConfig,
    ProcessingError,
    WindowDataset,
    build_dataset,
    clip_from_log,
)
from visclab.processing.from_logs import clip_positions, open_log, segment_clip
from visclab.processing.options import BuildOptions

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"


@pytest.fixture(scope="session")
def smoke_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The smoke protocol (water, dish soap × 2 repetitions) at 320 × 240, fast."""
    out = tmp_path_factory.mktemp("sessions")
    result = record_session(
        PROTOCOLS / "smoke.yaml",
        SessionOptions(fast=True, yes=True, resolution=(320, 240), out=out),
    )
    assert len(result.episodes) == 4
    return result.session_dir


@pytest.fixture(scope="session")
def smoke_store(smoke_session: Path, tmp_path_factory: pytest.TempPathFactory) -> DatasetStore:
    return build_dataset([smoke_session], tmp_path_factory.mktemp("ds") / "smoke")


def _episodes(session: Path) -> list[Path]:
    return sorted((session / "episodes").glob("*.mcap"))


def test_build_from_session(smoke_store: DatasetStore, smoke_session: Path) -> None:
    assert len(smoke_store.videos) == 4 and smoke_store.skipped == []
    assert smoke_store.classes == ["dish_soap", "water"]
    assert len(WindowDataset(smoke_store, "all")) == 4 * 138
    for i, video in enumerate(smoke_store.videos):
        reader = EpisodeReader(video.source)
        assert video.id == reader.metadata.episode_id
        assert video.fluid_class == reader.metadata.fluid_class
        assert video.viscosity_cp == reader.metadata.viscosity_cp
        assert smoke_store.windows(i).shape == (138, 12, 40, 100)
        assert video.fluid_kept_fraction >= 0.99 and video.warnings == []
        # Trimmed from the measured state: the clip starts after the hand stopped, at
        # most a few state samples from the orchestrator's push_end event.
        assert video.details.push_end_method == "robot_state"
        push_end_event = reader.event_time_ns(EVENT_PUSH_END)
        assert abs(video.details.push_end_ns - push_end_event) < 0.2e9
        first_frame_time = reader.frame_times_ns()[video.source_frame_start]
        assert 0 <= first_frame_time - video.details.push_end_ns < 1e9 / 30 + 1
        frames = smoke_store.video_frames(i)
        assert frames.reshape(150, -1).sum(axis=1).min() > 100
    scales = {tuple(v.crop_box[2:]) for v in smoke_store.videos}
    assert len(scales) == 1  # one scale for the whole dataset


def test_rebuild_identical_bytes_and_clip_from_log(
    smoke_store: DatasetStore, smoke_session: Path, tmp_path: Path
) -> None:
    again = build_dataset(
        _episodes(smoke_session)[::-1], tmp_path / "again", options=BuildOptions(workers=2)
    )
    for name in ("frames.npy", "manifest.json"):
        assert (again.path / name).read_bytes() == (smoke_store.path / name).read_bytes()
    video = smoke_store.videos[1]
    np.testing.assert_array_equal(
        clip_from_log(video.source, smoke_store.config), smoke_store.video_frames(1)
    )


def _rewrite(
    src: Path,
    dst: Path,
    *,
    keep_state: Callable[[int], bool] = lambda t: True,
    keep_frame: Callable[[int], bool] = lambda t: True,
    drop_events: tuple[str, ...] = (),
    move_events: dict[str, int] | None = None,
    metadata: dict[str, object] | None = None,
) -> Path:
    """Copy a log through the real writer, leaving out some records (``metadata``: fields
    of the episode metadata to change)."""
    reader = EpisodeReader(src)
    meta = dataclasses.replace(reader.metadata, episode_id=dst.stem, **(metadata or {}))
    state = reader.robot_state()
    with EpisodeWriter(dst, meta) as writer:
        for frame in reader.jpeg_frames():
            if keep_frame(frame.capture_time_ns):
                writer.write_frame(frame)
        for i in range(len(state)):
            t = int(state.time_ns[i])
            if not keep_state(t):
                continue
            writer.write_state(
                RobotStateSample(
                    time_ns=t,
                    joint_positions_rad=tuple(state.joint_positions_rad[i]),
                    joint_velocities_rad_s=tuple(state.joint_velocities_rad_s[i]),
                    joint_efforts_nm=tuple(state.joint_efforts_nm[i]),
                    finger_positions_m=tuple(state.finger_positions_m[i]),
                    ee_position_m=tuple(state.ee_position_m[i]),
                    ee_orientation_xyzw=tuple(state.ee_orientation_xyzw[i]),
                    ee_force_n=tuple(state.ee_force_n[i]),
                    ee_torque_nm=tuple(state.ee_torque_nm[i]),
                    gripper_width_m=float(state.gripper_width_m[i]),
                    grasp_force_n=float(state.grasp_force_n[i]),
                    grasped=bool(state.grasped[i]),
                )
            )
        for event in reader.events():
            if event.name in (move_events or {}):
                event = dataclasses.replace(event, time_ns=move_events[event.name])
            if event.name not in drop_events:
                writer.write_event(event)
    return dst


@pytest.fixture(scope="session")
def bad_logs(smoke_session: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    good = _episodes(smoke_session)[0]
    reader = EpisodeReader(good)
    push_start = reader.event_time_ns(EVENT_PUSH_START)
    push_end = reader.event_time_ns(EVENT_PUSH_END)
    folder = tmp_path_factory.mktemp("bad")
    logs = {"good": good}
    logs["no_push"] = _rewrite(
        good,
        folder / "no_push.mcap",
        keep_state=lambda t: t < push_start,
        drop_events=(EVENT_PUSH_END,),
    )
    logs["event_only"] = _rewrite(
        good, folder / "event_only.mcap", keep_state=lambda t: t < push_start
    )
    logs["short"] = _rewrite(
        good, folder / "short.mcap", keep_frame=lambda t: t < push_end + int(2e9)
    )
    logs["settles_early"] = _rewrite(
        good, folder / "settles_early.mcap", move_events={EVENT_SETTLE_END: push_end + int(3e9)}
    )
    logs["no_frames"] = _rewrite(good, folder / "no_frames.mcap", keep_frame=lambda t: False)
    data = good.read_bytes()
    (folder / "truncated.mcap").write_bytes(data[: len(data) * 2 // 3])
    logs["truncated"] = folder / "truncated.mcap"
    (folder / "garbage.mcap").write_bytes(b"this is not an MCAP file\n" * 10)
    logs["garbage"] = folder / "garbage.mcap"
    return logs


def test_bad_logs_are_skipped_with_their_reasons(bad_logs: dict[str, Path], tmp_path: Path):
    # QA off: these are processing's own skip reasons (the hand-made event_only log has
    # no push in its state, so QA would fail it; tests/qa covers QA's skips).
    config = ProcessingConfig(qa="off")
    store = build_dataset(list(bad_logs.values()), tmp_path / "ds", config)
    built = {Path(v.source).stem: v for v in store.videos}
    assert sorted(built) == sorted(["event_only", bad_logs["good"].stem])
    assert built["event_only"].details.push_end_method == "event"
    assert any("push_end event" in w for w in built["event_only"].warnings)
    reasons = {Path(s.source).stem: s.reason for s in store.skipped}
    assert set(reasons) == {
        "no_push",
        "short",
        "settles_early",
        "no_frames",
        "truncated",
        "garbage",
    }
    assert "before the robot moves again" in reasons["settles_early"]
    assert "no push found" in reasons["no_push"]
    assert "frames after the push end" in reasons["short"] and "need 150" in reasons["short"]
    assert "no camera frames" in reasons["no_frames"]
    assert "visclab recover" in reasons["truncated"]
    assert "garbage.mcap" in reasons["garbage"]
    for stem, reason in reasons.items():
        assert stem in reason  # every message names its file


def test_strict_stops_at_the_first_bad_log(bad_logs: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(ProcessingError, match=r"truncated\.mcap.*visclab recover.*--strict"):
        build_dataset(
            [bad_logs["good"], bad_logs["truncated"]],
            tmp_path / "ds",
            options=BuildOptions(strict=True),
        )
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    with pytest.raises(ProcessingError, match="none of the 1 inputs"):
        build_dataset([bad_logs["no_push"]], tmp_path / "ds")
    with pytest.raises(ProcessingError, match="no episode logs"):
        build_dataset([tmp_path], tmp_path / "ds")


def test_existing_dataset_is_kept_without_force(smoke_store: DatasetStore, tmp_path: Path):
    target = tmp_path / "copy"
    shutil.copytree(smoke_store.path, target)
    before = (target / "manifest.json").read_bytes()
    with pytest.raises(ProcessingError, match="already exists"):
        build_dataset([smoke_store.videos[0].source], target)
    assert (target / "manifest.json").read_bytes() == before


@pytest.fixture(scope="session")
def sim_truth_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[int, np.ndarray]]:
    """One water episode at 640 × 480, with the sim's true mask of every rendered frame.

    The truth is taken where the simulated camera renders (``SimRig._capture``), keyed by
    capture time, which the log stores with each frame.
    """
    from visclab.collection.sim_backend import SimRig

    truths: dict[int, np.ndarray] = {}
    original = SimRig._capture

    def capture_with_truth(self: SimRig) -> None:
        original(self)
        truths[self.latest.capture_time_ns] = np.packbits(self.lab.true_fluid_mask())

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(SimRig, "_capture", capture_with_truth)
        result = record_session(
            PROTOCOLS / "smoke.yaml",
            SessionOptions(
                only=["water"],
                repetitions=1,
                fast=True,
                yes=True,
                resolution=(640, 480),
                out=tmp_path_factory.mktemp("truth"),
            ),
        )
    return result.episodes[0], truths


def test_color_segmenter_iou_on_a_sim_log(sim_truth_log) -> None:
    path, truths = sim_truth_log
    config = ProcessingConfig()
    reader = open_log(path)
    first, _ = clip_positions(reader, config)
    masks, reduce = segment_clip(reader, first, config)
    assert reduce == 1  # 640 px wide: decoding smaller would go under 400 px
    times = reader.frame_times_ns()[first : first + config.frames]
    ious = []
    for mask, time_ns in zip(masks, times, strict=True):
        truth = np.unpackbits(truths[int(time_ns)], count=mask.size).reshape(mask.shape)
        union = (mask | truth).sum()
        ious.append((mask & truth).sum() / union)
    assert np.mean(ious) >= 0.95, (np.mean(ious), min(ious))


def test_two_copies_of_one_episode_are_built_once(smoke_session: Path, tmp_path: Path) -> None:
    good = _episodes(smoke_session)[0]
    copy = tmp_path / "copies" / "recovered.mcap"
    copy.parent.mkdir()
    shutil.copy(good, copy)
    store = build_dataset([good, copy], tmp_path / "ds")
    assert len(store.videos) == 1
    [skipped] = store.skipped
    assert "same video id" in skipped.reason and skipped.source in (str(good), str(copy))


def test_reuse_takes_unchanged_logs_and_matches_a_full_build(
    smoke_store: DatasetStore, smoke_session: Path, tmp_path: Path
) -> None:
    logs = _episodes(smoke_session)
    first_two = build_dataset(logs[:2], tmp_path / "old")
    grown = build_dataset(logs, tmp_path / "grown", reuse=first_two.path)
    reused = json.loads((grown.path / "build.json").read_text())["reused_videos"]
    assert sorted(reused) == sorted(v.id for v in first_two.videos)
    full = build_dataset(logs, tmp_path / "full", first_two.config)
    for name in ("frames.npy", "manifest.json"):
        assert (grown.path / name).read_bytes() == (full.path / name).read_bytes()
    other = first_two.config.model_copy(update={"crop_width_cm": 25.0})
    with pytest.raises(ProcessingError, match=r"config differs \(crop_width_cm\)"):
        build_dataset(logs, tmp_path / "x", other, reuse=first_two.path)


def test_logs_with_bad_labels_are_skipped_and_flagged(smoke_session: Path, tmp_path: Path) -> None:
    from visclab.episode_log import inspect_log

    good = _episodes(smoke_session)[0]
    bad = {
        "negative_cp": {"viscosity_cp": -5.0},
        "lava": {"fluid_class": "lava"},
    }
    (tmp_path / "in").mkdir()
    logs = [_rewrite(good, tmp_path / "in" / f"{stem}.mcap", metadata=m) for stem, m in bad.items()]
    for log in logs:
        assert any("build-dataset leaves this log out" in w for w in inspect_log(log).warnings)
    store = build_dataset([good, *logs], tmp_path / "ds")
    assert [Path(v.source).stem for v in store.videos] == [good.stem]
    reasons = {Path(s.source).stem: s.reason for s in store.skipped}
    assert "viscosity_cp -5.0" in reasons["negative_cp"]
    assert "fluid_class 'lava'" in reasons["lava"]


def _edit_episode_metadata():
    """``tests/logging/edited_log.py`` (tests are imported by path)."""
    path = Path(__file__).parents[1] / "episode_log" / "edited_log.py"
    spec = importlib.util.spec_from_file_location("edited_log", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.edit_episode_metadata


@pytest.mark.parametrize("qa", ["strict", "off"])
def test_logs_with_edited_metadata_numbers_are_each_one_bad_input(
    smoke_session: Path, tmp_path: Path, qa: str
) -> None:
    """Hand-edited numbers (mcap's own writer: visclab's refuses them) in the episode
    metadata: each such log is skipped with the field and value, the others are built."""
    edit = _edit_episode_metadata()
    logs = _episodes(smoke_session)
    edits = {
        "camera_fps_nan": {"camera_fps": "nan"},
        "temperature_nan": {"temperature_c": "nan"},
        "temperature_hot": {"temperature_c": "400"},
        "viscosity_nan": {"viscosity_cp": "nan"},
        "viscosity_huge": {"viscosity_cp": "1e400"},
    }
    (tmp_path / "in").mkdir()
    for (stem, fields), log in zip(edits.items(), logs * 2, strict=False):
        edit(log, tmp_path / "in" / f"{stem}.mcap", episode_id=stem, **fields)
    store = build_dataset([*logs, tmp_path / "in"], tmp_path / "ds", ProcessingConfig(qa=qa))
    assert sorted(Path(v.source).stem for v in store.videos) == sorted(p.stem for p in logs)
    reasons = {Path(s.source).stem: s.reason for s in store.skipped}
    assert sorted(reasons) == sorted(edits)
    for stem, fields in edits.items():
        [(field, text)] = fields.items()
        assert f"{field} = {text!r}" in reasons[stem] and "edited or is damaged" in reasons[stem]
    with pytest.raises(ProcessingError, match=r"camera_fps = 'nan'.*--strict"):
        build_dataset([tmp_path / "in"], tmp_path / "strict", options=BuildOptions(strict=True))


def test_more_folds_than_inputs_are_refused_before_any_input_is_processed(
    smoke_session: Path, tmp_path: Path
) -> None:
    seen: list[str] = []
    with pytest.raises(ProcessingError, match=r"--folds 5 needs at least 5 videos.* 4 inputs"):
        build_dataset(
            [smoke_session],
            tmp_path / "ds",
            options=BuildOptions(folds=5, on_progress=lambda source, reason: seen.append(source)),
        )
    assert seen == [] and not (tmp_path / "ds").exists()


def test_reuse_refuses_damaged_frames(smoke_session: Path, tmp_path: Path) -> None:
    logs = _episodes(smoke_session)
    old = build_dataset(logs[:2], tmp_path / "old").path
    data = bytearray((old / "frames.npy").read_bytes())
    start = len(data) // 3
    data[start : start + 20_000] = bytes(255 - b for b in data[start : start + 20_000])
    (old / "frames.npy").write_bytes(bytes(data))
    with pytest.raises(ProcessingError, match=r"do not match their sha256.*damaged"):
        build_dataset(logs, tmp_path / "new", reuse=old)
    assert not (tmp_path / "new").exists()


def test_a_bad_segmentation_model_is_one_error_for_the_build(
    smoke_session: Path, tmp_path: Path
) -> None:
    model = tmp_path / "model.pt"
    model.write_bytes(b"not a torchscript model")
    config = ProcessingConfig(segmenter="torchscript", model_path=str(model))
    seen: list[str | None] = []
    with pytest.raises(ProcessingError, match="not a TorchScript model") as caught:
        build_dataset(
            _episodes(smoke_session),
            tmp_path / "ds",
            config,
            options=BuildOptions(on_progress=lambda source, reason: seen.append(reason)),
        )
    assert seen == [] and str(caught.value).count("TorchScript") == 1
    assert not (tmp_path / "ds").exists()


def test_each_video_carries_its_surface_motion_measured_before_the_resize(
    smoke_store: DatasetStore,
) -> None:
    """The entry's motion is the surface asymmetry of the segmented masks inside the crop,
    at their own resolution (not of the stored 0/1 frames); `predict`'s processing of the
    same log gives the same figures."""
    from visclab.masks.surface import surface_motion_percent
    from visclab.processing import processed_clip_from_log
    from visclab.processing.crop import crop_and_resize

    config = smoke_store.config
    early = {}
    for i, video in enumerate(smoke_store.videos):
        reader = open_log(Path(video.source))
        first, _ = clip_positions(reader, config)
        masks, _ = segment_clip(reader, first, config)
        crop = crop_and_resize(masks, config, video.source)
        assert crop.window.shape[2] > config.width  # measured at more columns than stored
        expected = surface_motion_percent(crop.window)
        assert video.surface_motion_percent == pytest.approx(expected, abs=1e-6)
        assert video.surface_motion_percent != surface_motion_percent(smoke_store.video_frames(i))
        again = processed_clip_from_log(video.source, config)
        assert again.surface_motion_percent == video.surface_motion_percent
        np.testing.assert_array_equal(again.frames, smoke_store.video_frames(i))
        early.setdefault(video.fluid_class, []).append(video.surface_motion_percent[0])
    assert min(early["water"]) > 3 * max(early["dish_soap"])  # water rocks, dish soap barely


def _without_motion(video: dict) -> None:
    """A dataset built before the surface motion was measured."""
    video.pop("surface_motion_percent")
    video.pop("surface_motion_measure")


def _older_measure(video: dict) -> None:
    """An older visclab's motion (the half-to-half asymmetry): figures, no measure."""
    video.pop("surface_motion_measure")
    video["surface_motion_percent"] = [9.0] * 5


@pytest.mark.parametrize("age", [_without_motion, _older_measure], ids=lambda f: f.__name__)
def test_reuse_measures_the_motion_an_older_dataset_lacks(
    smoke_session: Path, tmp_path: Path, age: Callable[[dict], None]
) -> None:
    """An entry from a dataset built before today's surface motion (none, or another
    measure's figures) is processed again rather than reused: a head reading its figures
    beside today's would be fed two scales. Entries that carry it are reused."""
    logs = _episodes(smoke_session)
    old = build_dataset(logs[:2], tmp_path / "old")
    manifest_path = old.path / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    aged = manifest["videos"][0]
    age(aged)
    manifest_path.write_text(json.dumps(manifest, indent=2))
    assert load_manifest(old.path).videos[0].current_surface_motion() is None
    grown = build_dataset(logs, tmp_path / "grown", reuse=old.path)
    reused = json.loads((grown.path / "build.json").read_text())["reused_videos"]
    assert sorted(reused) == sorted(v.id for v in old.videos if v.id != aged["id"])
    for video in grown.videos:
        assert video.surface_motion_measure == SURFACE_MOTION_MEASURE
        assert video.current_surface_motion() not in (None, (9.0,) * 5)
