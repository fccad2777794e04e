"""``visclab export lerobot``: a simulated session exported, then read back by real
readers (pyarrow, PyAV, Rerun's own LeRobot importer) and checked against info.json."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml
from rich.console import Console

from visclab.collection import parse_protocol, record_session
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader
from visclab.export import lerobot_format as fmt
from visclab.export.errors import ExportError
from visclab.export.lerobot import export_lerobot
from visclab.export.sources import select_episodes
from visclab.formats.session_record import EpisodeStatus, SessionManifest

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"
SMALL = (160, 120)
TOLERANCE_S = 1e-4  # LeRobot's default tolerance_s


def _protocol(*faults: dict, **camera: object) -> object:
    """The smoke protocol, the second dish_soap repetition pushed short (QA fails it)."""
    data = yaml.safe_load(SMOKE.read_text())
    data["camera"].update(camera)
    short = {"kind": "short_push", "sample": "dish_soap", "repetitions": [1]}
    data["sim_faults"] = [short, *faults]
    return parse_protocol(yaml.safe_dump(data, sort_keys=False), "smoke-export")


def _record(out: Path, session_id: str, **options: object) -> Path:
    record_session(
        options.pop("protocol", None) or _protocol(),
        SessionOptions(
            out=out,
            fast=True,
            yes=True,
            resolution=SMALL,
            console=Console(file=io.StringIO()),
            session_id=session_id,
            **options,
        ),
    )
    return out / session_id


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record(tmp_path_factory.mktemp("sessions"), "smoke-x")


@pytest.fixture(scope="module")
def exported(session: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("exports") / "lerobot"
    result = export_lerobot([session], out)
    assert [o.episode for o in result.left_out] == ["smoke-x/dish_soap_001"]
    assert "QA fail (motion.push_displacement" in result.left_out[0].reason
    return out


def _info(root: Path) -> dict:
    return json.loads((root / fmt.INFO_PATH).read_text())


def _episodes(root: Path) -> list[dict]:
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    return pa.concat_tables([pq.read_table(f) for f in files]).to_pylist()


def _data(root: Path) -> pa.Table:
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    return pa.concat_tables([pq.read_table(f) for f in files])


def test_every_parquet_file_matches_info_json(exported: Path, session: Path) -> None:
    info = _info(exported)
    assert info["codebase_version"] == "v3.0"
    assert info["fps"] == 30 and info["total_episodes"] == 3 and info["total_tasks"] == 1
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    features = info["features"]
    assert set(fmt.INDEX_FEATURES) <= set(features)
    table_features = {k: v for k, v in features.items() if v["dtype"] != "video"}
    for path in sorted((exported / "data").glob("chunk-*/file-*.parquet")):
        schema = pq.read_schema(path)
        assert schema.names == list(table_features), path
        for key, feature in table_features.items():
            assert schema.field(key).type == fmt.arrow_type(feature), key
    data = _data(exported)
    assert data.num_rows == info["total_frames"]
    state = np.asarray(data.column(fmt.STATE_KEY).to_pylist(), dtype=np.float32)
    assert state.shape == (info["total_frames"], len(features[fmt.STATE_KEY]["names"]))
    assert np.all(np.isfinite(state))
    assert data.column("index").to_pylist() == list(range(info["total_frames"]))

    episodes = _episodes(exported)
    assert [e["episode_index"] for e in episodes] == [0, 1, 2]
    assert [e["episode_id"] for e in episodes] == [
        "smoke-x/water_000",
        "smoke-x/water_001",
        "smoke-x/dish_soap_000",
    ]
    tasks = pq.read_table(exported / fmt.TASKS_PATH)
    assert tasks.column_names == ["task_index", fmt.TASK_INDEX_COLUMN]
    (task,) = tasks.column(fmt.TASK_INDEX_COLUMN).to_pylist()
    assert "visclab protocol smoke" in task
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == [fmt.TASK_INDEX_COLUMN]
    episode_of = np.asarray(data.column("episode_index"))
    timestamps = np.asarray(data.column("timestamp"), dtype=np.float64)
    frames = np.asarray(data.column("frame_index"))
    for episode in episodes:
        start, stop = episode["dataset_from_index"], episode["dataset_to_index"]
        assert stop - start == episode["length"]
        assert np.all(episode_of[start:stop] == episode["episode_index"])
        assert episode["tasks"] == [task]
        # LeRobot's timestamps are frame_index / fps within tolerance_s
        k = frames[start:stop]
        assert np.array_equal(k, np.arange(episode["length"]))
        assert np.max(np.abs(timestamps[start:stop] - k / info["fps"])) < TOLERANCE_S
        log = Path(episode["source_log"])
        assert log == (session / "episodes" / f"{episode['episode_id'].split('/')[1]}.mcap")
        assert episode["source_log_sha256"] == _sha256(log)
        assert episode["qa_verdict"] == "pass" and episode["status"] == "recorded"
    stats = json.loads((exported / fmt.STATS_PATH).read_text())
    numeric = {k for k, v in features.items() if v["dtype"] not in ("string",)}
    assert set(stats) == numeric
    for key in numeric:
        assert set(stats[key]) == {"min", "max", "mean", "std", "count", *fmt_quantiles()}
    assert np.asarray(stats[fmt.CAMERA_KEY]["mean"]).shape == (3, 1, 1)
    assert np.asarray(stats[fmt.STATE_KEY]["mean"]).shape == (21,)
    assert stats["index"]["count"] == [info["total_frames"]]
    assert np.allclose(stats[fmt.STATE_KEY]["max"], state.max(axis=0), atol=1e-6)
    assert all(f"stats/{fmt.STATE_KEY}/mean" in e for e in episodes)


def fmt_quantiles() -> set[str]:
    return {"q01", "q10", "q50", "q90", "q99"}


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_every_video_decodes_to_the_frames_and_times_the_tables_claim(exported: Path) -> None:
    info = _info(exported)
    fps = info["fps"]
    key = fmt.CAMERA_KEY
    assert info["features"][key]["info"]["video.codec"] == "h264"
    episodes = _episodes(exported)
    by_file: dict[Path, list[dict]] = {}
    for episode in episodes:
        path = exported / info["video_path"].format(
            video_key=key,
            chunk_index=episode[f"videos/{key}/chunk_index"],
            file_index=episode[f"videos/{key}/file_index"],
        )
        by_file.setdefault(path, []).append(episode)
    for path, in_file in by_file.items():
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            assert (stream.height, stream.width) == tuple(info["features"][key]["shape"][:2])
            times = [float(frame.pts * frame.time_base) for frame in container.decode(stream)]
        assert len(times) == sum(e["length"] for e in in_file)
        for episode in in_file:
            start = episode[f"videos/{key}/from_timestamp"]
            stop = episode[f"videos/{key}/to_timestamp"]
            assert stop - start == pytest.approx(episode["length"] / fps)
            inside = np.asarray([t for t in times if start - TOLERANCE_S <= t < stop - TOLERANCE_S])
            assert inside.size == episode["length"]
            assert np.max(np.abs(inside - start - np.arange(inside.size) / fps)) < TOLERANCE_S


def test_state_is_the_log_resampled_at_the_measured_capture_times(
    exported: Path, session: Path
) -> None:
    data = _data(exported)
    first = _episodes(exported)[0]
    reader = EpisodeReader(session / "episodes" / "water_000.mcap")
    rows = slice(first["dataset_from_index"], first["dataset_to_index"])
    capture = np.asarray(data.column(fmt.CAPTURE_TIME_KEY))[rows]
    times = reader.frame_times_ns()
    assert np.allclose(capture, (times - times[0]) * 1e-9, atol=1e-9)
    assert first["capture_start_time_ns"] == times[0]
    state = reader.robot_state()
    exported_state = np.asarray(data.column(fmt.STATE_KEY).to_pylist())[rows]
    names = _info(exported)["features"][fmt.STATE_KEY]["names"]
    expected_x = np.interp(times, state.time_ns, state.ee_position_m[:, 0])
    assert np.allclose(exported_state[:, names.index("tcp.x_m")], expected_x, atol=1e-6)
    expected_width = np.interp(times, state.time_ns, state.gripper_width_m)
    assert np.allclose(exported_state[:, names.index("gripper.width_m")], expected_width, atol=1e-6)
    assert np.allclose(np.linalg.norm(exported_state[:, 10:14], axis=1), 1.0, atol=1e-6)
    info = _info(exported)["features"][fmt.STATE_KEY]["info"]
    assert "linear interpolation" in info["resampling"]
    assert 0 < info["largest_gap_to_state_sample_s"] <= 0.005  # 100 Hz state
    assert set(info["largest_error_estimate"]) == set(names)


def test_labels_are_per_frame_columns_and_in_the_episode_table(
    exported: Path, session: Path
) -> None:
    data = _data(exported)
    for episode in _episodes(exported):
        meta = EpisodeReader(Path(episode["source_log"])).metadata
        assert episode["fluid_class"] == meta.fluid_class
        assert episode["viscosity_cp"] == meta.viscosity_cp
        assert episode["log10_viscosity_cp"] == pytest.approx(np.log10(meta.viscosity_cp))
        assert episode["label_source"] == meta.viscosity_provenance
        assert episode["event/push_start_s"] > 0
        rows = slice(episode["dataset_from_index"], episode["dataset_to_index"])
        for column, value in (
            ("label.fluid_class", meta.fluid_class),
            ("label.source", meta.viscosity_provenance),
            ("qa.verdict", "pass"),
        ):
            assert set(data.column(column).to_pylist()[rows]) == {value}
        viscosity = np.asarray(data.column("label.viscosity_cp"))[rows]
        assert np.allclose(viscosity, meta.viscosity_cp, rtol=1e-6)
        temperature = np.asarray(data.column("label.temperature_c"))[rows]
        assert np.allclose(temperature, meta.temperature_c)


def test_rerun_loads_the_export_one_recording_an_episode(exported: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from visclab.view.viewer import rerun_binary

    rrd = tmp_path / "export.rrd"
    done = subprocess.run(
        [rerun_binary(), str(exported), "--save", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    log = done.stdout + done.stderr
    assert done.returncode == 0, log
    assert "ERROR" not in log and "Failed" not in log, log
    reader = RrdReader(str(rrd))
    recordings = reader.recordings()
    assert len(recordings) == _info(exported)["total_episodes"]
    for store in recordings:
        entities = {chunk.entity_path for chunk in reader.stream(store=store)}
        assert {
            f"/{fmt.CAMERA_KEY}",
            f"/{fmt.STATE_KEY}",
            "/task",
            "/label.fluid_class",
        } <= entities


def test_include_failed_keeps_failed_and_qa_failed_episodes(session: Path, tmp_path: Path) -> None:
    copy = shutil.copytree(session, tmp_path / "smoke-x")
    manifest = SessionManifest.load(copy)
    manifest.set_status("water_001", EpisodeStatus.FAILED, reason="operator saw a spill")
    chosen, left_out = select_episodes([copy], include_failed=False)
    assert {o.episode: o.reason.split(" (")[0] for o in left_out} == {
        "smoke-x/water_001": "failed",
        "smoke-x/dish_soap_001": "QA fail",
    }
    assert [s.name for s in chosen] == ["smoke-x/water_000", "smoke-x/dish_soap_000"]
    with_failed = export_lerobot([copy], tmp_path / "with", include_failed=True)
    assert with_failed.left_out == [] and len(with_failed.episodes) == 4
    episodes = _episodes(tmp_path / "with")
    assert [e["status"] for e in episodes] == ["recorded", "failed", "recorded", "recorded"]
    assert episodes[3]["qa_verdict"] == "fail"
    data = _data(tmp_path / "with")
    rows = slice(episodes[3]["dataset_from_index"], episodes[3]["dataset_to_index"])
    assert set(data.column("qa.verdict").to_pylist()[rows]) == {"fail"}


def _no_leftovers(parent: Path, name: str) -> None:
    assert not (parent / name).exists()
    assert not [p for p in parent.iterdir() if p.name.startswith(f".{name}.tmp-")]


def test_a_non_empty_destination_is_one_message_and_untouched(
    session: Path, tmp_path: Path
) -> None:
    out = tmp_path / "taken"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    done = subprocess.run(
        [sys.executable, "-m", "visclab.cli", "export", "lerobot", str(session), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"error: {out} is not empty: an export never writes over files; choose a new or "
        "empty --out folder"
    ]
    assert "Traceback" not in done.stderr
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_an_empty_destination_folder_is_used(session: Path, tmp_path: Path) -> None:
    manifest = SessionManifest.load(shutil.copytree(session, tmp_path / "s"))
    for stem in ("water_001", "dish_soap_000"):
        manifest.set_status(stem, EpisodeStatus.DISCARDED, reason="test")
    out = tmp_path / "empty"
    out.mkdir()
    result = export_lerobot([manifest.session_dir], out)
    assert result.episodes == ["smoke-x/water_000"] and (out / fmt.INFO_PATH).is_file()


def test_a_read_only_destination_is_one_message(session: Path, small_disk, read_only) -> None:
    disk = read_only(small_disk(1 << 20))
    with pytest.raises(ExportError, match=r"cannot write the export .*read-only"):
        export_lerobot([session], disk / "out")


def test_a_damaged_log_stops_the_export_and_leaves_nothing(session: Path, tmp_path: Path) -> None:
    copy = shutil.copytree(session, tmp_path / "smoke-x")
    log = copy / "episodes" / "water_001.mcap"
    data = bytearray(log.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)
    log.write_bytes(bytes(data))
    with pytest.raises(ExportError, match=r"water_001.*damaged.*visclab recover") as caught:
        export_lerobot([copy], tmp_path / "out")
    assert "\n" not in str(caught.value)
    _no_leftovers(tmp_path, "out")


def test_mixed_frame_rates_and_empty_sessions_are_one_message(
    session: Path, tmp_path: Path
) -> None:
    fast_camera = _record(
        tmp_path, "sixty", protocol=_protocol(fps=60), only=["water"], repetitions=1
    )
    mixed = r"mixed frame rates \(30 fps: smoke-x/water_000.*; 60 fps: sixty/water_000\)"
    with pytest.raises(ExportError, match=mixed):  # (fast 60 fps sim fails QA's timing)
        export_lerobot([session, fast_camera], tmp_path / "out", include_failed=True)
    _no_leftovers(tmp_path, "out")
    pending = SessionManifest.load(shutil.copytree(session, tmp_path / "pending"))
    for entry in pending.entries:
        pending.set_status(entry.stem, EpisodeStatus.PENDING, save=False)
    pending.save()
    with pytest.raises(ExportError, match=r"has no recorded episodes to export .*4 pending"):
        export_lerobot([pending.session_dir], tmp_path / "out")
    with pytest.raises(ExportError, match="no session at"):
        export_lerobot([tmp_path / "nowhere"], tmp_path / "out")
    _no_leftovers(tmp_path, "out")


def test_dropped_frames_keep_their_slots_showing_the_frame_before(tmp_path: Path) -> None:
    drops = {"kind": "dropped_frames", "sample": "water", "every": 5, "duration_s": 0.6}
    session = _record(tmp_path, "drops", protocol=_protocol(drops), only=["water"], repetitions=1)
    reader = EpisodeReader(session / "episodes" / "water_000.mcap")
    logged = reader.frame_indices()
    assert logged.size < logged[-1] - logged[0] + 1  # the camera dropped some
    out = tmp_path / "out"
    export_lerobot([session], out, include_failed=True)
    (episode,) = _episodes(out)
    assert episode["length"] == logged[-1] - logged[0] + 1
    assert episode["repeated_frames"] == episode["length"] - logged.size
    data = _data(out)
    shown = np.asarray(data.column(fmt.CAMERA_INDEX_KEY))
    assert set(shown) == set(logged) and np.all(np.diff(shown) >= 0)
    with av.open(str(next((out / "videos").rglob("*.mp4")))) as container:
        assert sum(1 for _ in container.decode(video=0)) == episode["length"]
