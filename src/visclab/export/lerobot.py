"""``visclab export lerobot``: sessions to one LeRobotDataset v3.0 folder.

The folder is written under a hidden temporary name beside ``--out`` (``meta/info.json``
last) and renamed to ``--out`` when every file is complete, so an export that stops
half-way (an error, Ctrl-C, a full disk) leaves no folder that looks like a dataset;
its temporary folder is removed.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from visclab.atomic_file import (
    FileWriteError,
    as_write_error,
    check_writable,
    fsync_folder,
    make_dirs,
    make_temp_dir,
)
from visclab.export import lerobot_format as fmt
from visclab.export import stats as st
from visclab.export.episode import EpisodeData, file_sha256, log10, read_episode, slot_images
from visclab.export.errors import ExportError
from visclab.export.resample import ResampleQuality
from visclab.export.sources import EpisodeSource, LeftOut, select_episodes
from visclab.export.video import CameraVideoWriter, next_file, video_info
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import PHASE_EVENTS
from visclab.formats.session_record import SessionManifest

ROBOT_TYPE = "franka_panda"


@dataclass
class ExportResult:
    out: Path
    episodes: list[str]
    frames: int
    left_out: list[LeftOut] = field(default_factory=list)


Progress = Callable[[str], None]


def export_lerobot(
    sessions: list[Path],
    out: Path,
    *,
    include_failed: bool = False,
    progress: Progress | None = None,
) -> ExportResult:
    """Write the episodes of ``sessions`` as a LeRobotDataset v3.0 at ``out``.

    Raises:
        ExportError: no sessions, a bad session or log, mixed frame rates or image
            sizes, or ``out`` exists and is not an empty folder, or cannot be written.
    """
    out = Path(out)
    if not sessions:
        raise ExportError("name at least one session folder to export")
    check_destination(out)
    sources, left_out = select_episodes([Path(s) for s in sessions], include_failed)
    fps = common_fps(sources)
    tasks = {s.session_dir: task_text(s.session_dir) for s in sources}
    try:
        make_dirs(out.parent)
        tmp = make_temp_dir(out.parent, f".{out.name}.tmp-")
    except FileWriteError as error:
        raise ExportError(f"cannot write {out}: {error}") from None
    try:
        frames = _write(tmp, sources, fps, tasks, progress or (lambda _: None))
        _install(tmp, out)
    except OSError as error:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ExportError(f"cannot write {out}: {as_write_error(out, error)}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ExportResult(out, [s.name for s in sources], frames, left_out)


def check_destination(out: Path) -> None:
    """``out`` must not exist, or be an empty folder; its parent must take new files."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ExportError(f"{out} exists and is not a folder: choose another --out")
    if out.is_dir() and any(out.iterdir()):
        raise ExportError(
            f"{out} is not empty: an export never writes over files; choose a new or empty "
            "--out folder"
        )
    try:  # the export is written beside ``out`` and renamed: the parent takes it
        check_writable(out.parent)
    except FileWriteError as error:
        raise ExportError(f"cannot write the export {out}: {error}") from None


def common_fps(sources: list[EpisodeSource]) -> int:
    """The one whole frame rate of every episode (LeRobot has one ``fps`` a dataset)."""
    rates: dict[float, list[str]] = {}
    for source in sources:
        rates.setdefault(source.fps, []).append(source.name)
    if len(rates) > 1:
        parts = "; ".join(
            f"{rate:g} fps: {', '.join(names[:3])}{'…' if len(names) > 3 else ''}"
            for rate, names in sorted(rates.items())
        )
        raise ExportError(
            f"the episodes have mixed frame rates ({parts}); a LeRobot dataset has one fps: "
            "export each rate to its own folder"
        )
    (rate,) = rates
    if not math.isclose(rate, round(rate), abs_tol=1e-6) or round(rate) < 1:
        raise ExportError(
            f"the nominal frame rate {rate:g} fps is not a whole number; LeRobot's fps is an "
            "integer"
        )
    return round(rate)


def task_text(session_dir: Path) -> str:
    """The task string of a session's episodes: what the protocol has the robot do."""
    try:
        protocol = SessionManifest.load(session_dir).stored_protocol()
    except FormatError as error:
        raise ExportError(str(error)) from None
    motion = protocol.motion
    distance = float(np.linalg.norm(np.asarray(motion.push_displacement_m, dtype=float)))
    return (
        f"grasp the bottle, push it {distance:.2f} m in {motion.push_duration_s:g} s "
        f"and hold it while the fluid settles (visclab protocol {protocol.name}, "
        f"sha256 {protocol.sha256[:12]})"
    )


def _install(tmp: Path, out: Path) -> None:
    if out.is_dir():
        out.rmdir()  # empty (checked before): the rename takes its place
    tmp.rename(out)
    fsync_folder(out.parent)


class _DataWriter:
    """``data/chunk-*/file-*.parquet``: episodes appended, a new file past the size limit."""

    def __init__(self, root: Path, schema: pa.Schema) -> None:
        self.root, self.schema = root, schema
        self.chunk_index, self.file_index = 0, 0
        self._writer: pq.ParquetWriter | None = None

    def _path(self) -> Path:
        return self.root / fmt.DATA_PATH.format(
            chunk_index=self.chunk_index, file_index=self.file_index
        )

    def add(self, table: pa.Table) -> dict[str, int]:
        full = self._writer is not None and (
            self._path().stat().st_size / (1024 * 1024) >= fmt.DATA_FILES_SIZE_IN_MB
        )
        if full and self._writer is not None:
            self._writer.close()
            self._writer = None
            self.chunk_index, self.file_index = next_file(self.chunk_index, self.file_index)
        if self._writer is None:
            self._path().parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(self._path(), self.schema, compression="snappy")
        self._writer.write_table(table)
        return {"data/chunk_index": self.chunk_index, "data/file_index": self.file_index}

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _features(state_info: dict[str, Any], timing_info: dict[str, Any], video: dict) -> dict:
    return {
        fmt.CAMERA_KEY: video,
        fmt.STATE_KEY: {
            "dtype": "float32",
            "shape": [len(fmt.STATE_NAMES)],
            "names": list(fmt.STATE_NAMES),
            "info": state_info,
        },
        fmt.CAPTURE_TIME_KEY: {
            "dtype": "float64",
            "shape": [1],
            "names": None,
            "info": timing_info,
        },
        fmt.CAMERA_INDEX_KEY: {"dtype": "int64", "shape": [1], "names": None},
        **fmt.LABEL_FEATURES,
        **fmt.INDEX_FEATURES,
    }


def _episode_table(
    episode: EpisodeData, episode_index: int, first_index: int, task_index: int, fps: int
) -> pa.Table:
    meta = episode.source.metadata
    n = len(episode)
    labels: dict[str, Any] = {
        "label.fluid_class": meta.fluid_class,
        "label.viscosity_cp": meta.viscosity_cp,
        "label.log10_viscosity_cp": log10(meta.viscosity_cp),
        "label.temperature_c": meta.temperature_c,
        "label.source": meta.viscosity_provenance,
        "qa.verdict": episode.source.qa_verdict,
    }
    columns: dict[str, pa.Array] = {
        fmt.STATE_KEY: pa.FixedSizeListArray.from_arrays(
            pa.array(episode.state.astype(np.float32).reshape(-1)), len(fmt.STATE_NAMES)
        ),
        fmt.CAPTURE_TIME_KEY: pa.array(episode.capture_time_s, pa.float64()),
        fmt.CAMERA_INDEX_KEY: pa.array(episode.camera_index, pa.int64()),
    }
    for key, value in labels.items():
        dtype = fmt.arrow_type(fmt.LABEL_FEATURES[key])
        columns[key] = pa.array([value] * n, dtype)
    frame_index = np.arange(n, dtype=np.int64)
    columns["timestamp"] = pa.array((frame_index / fps).astype(np.float32))
    columns["frame_index"] = pa.array(frame_index)
    columns["episode_index"] = pa.array(np.full(n, episode_index, np.int64))
    columns["index"] = pa.array(first_index + frame_index)
    columns["task_index"] = pa.array(np.full(n, task_index, np.int64))
    return pa.table(columns)


_STAT_COLUMNS = (fmt.STATE_KEY, fmt.CAPTURE_TIME_KEY, fmt.CAMERA_INDEX_KEY)


def _table_stats(table: pa.Table, features: dict) -> dict[str, st.Stats]:
    stats = {}
    for key, feature in features.items():
        if feature["dtype"] in ("video", "string"):
            continue
        column = table.column(key).combine_chunks()
        if pa.types.is_fixed_size_list(column.type):
            values = column.flatten().to_numpy(zero_copy_only=False).reshape(len(column), -1)
        else:
            values = column.to_numpy(zero_copy_only=False)
        stats[key] = st.array_stats(values)
    return stats


def _episode_row(
    episode: EpisodeData, episode_index: int, first_index: int, task: str
) -> dict[str, Any]:
    source, meta = episode.source, episode.source.metadata
    row: dict[str, Any] = {
        "episode_index": episode_index,
        "tasks": [task],
        "length": len(episode),
        "dataset_from_index": first_index,
        "dataset_to_index": first_index + len(episode),
        "meta/episodes/chunk_index": 0,
        "meta/episodes/file_index": 0,
        "episode_id": meta.episode_id,
        "session_id": meta.session_id,
        "sample": meta.sample,
        "repetition": meta.repetition,
        "status": source.entry.status.value,
        "fluid_class": meta.fluid_class,
        "viscosity_cp": meta.viscosity_cp,
        "log10_viscosity_cp": log10(meta.viscosity_cp),
        "temperature_c": meta.temperature_c,
        "label_source": meta.viscosity_provenance,
        "density_kg_m3": meta.density_kg_m3,
        "concentration_percent": meta.concentration_percent,
        "concentration_basis": meta.concentration_basis,
        "qa_verdict": source.qa_verdict,
        "qa_summary": source.qa_summary,
        "protocol_name": meta.protocol_name,
        "protocol_sha256": meta.protocol_sha256,
        "robot_backend": meta.robot_backend,
        "camera_backend": meta.camera_backend,
        "nominal_fps": source.fps,
        "capture_start_time_ns": episode.start_time_ns,
        "repeated_frames": episode.repeated_slots,
        "source_log": str(source.path.resolve()),
        "source_log_sha256": file_sha256(source.path),
    }
    for name in PHASE_EVENTS:
        row[f"event/{name}_s"] = episode.event_times_s.get(name)
    return row


def _episodes_table(rows: list[dict[str, Any]]) -> pa.Table:
    columns = {key: [row.get(key) for row in rows] for key in rows[0]}
    types = {
        "density_kg_m3": pa.float64(),
        "concentration_percent": pa.float64(),
        "concentration_basis": pa.string(),
        **{f"event/{name}_s": pa.float64() for name in PHASE_EVENTS},
    }
    arrays = {}
    for key, values in columns.items():
        arrays[key] = pa.array(values, types.get(key))
    return pa.table(arrays)


def _write(
    root: Path,
    sources: list[EpisodeSource],
    fps: int,
    tasks: dict[Path, str],
    progress: Progress,
) -> int:
    task_list = list(dict.fromkeys(tasks[s.session_dir] for s in sources))
    features = _features({}, {}, {"dtype": "video"})
    writer = _DataWriter(root, fmt.data_schema(features))
    video = CameraVideoWriter(root, fmt.CAMERA_KEY, fps)
    rows: list[dict[str, Any]] = []
    table_stats: list[pa.Table] = []
    image_parts: list[st.Stats] = []
    quality = ResampleQuality()
    size: tuple[int, int] | None = None
    first_index = 0
    largest_offset = 0.0
    try:
        for episode_index, source in enumerate(sources):
            progress(f"{source.name} ({episode_index + 1}/{len(sources)})")
            episode = read_episode(source, fps)
            task = tasks[source.session_dir]
            table = _episode_table(episode, episode_index, first_index, task_list.index(task), fps)
            samples: list[np.ndarray] = []
            step = st.image_sample_step(len(episode))

            def images(episode: EpisodeData = episode, samples: list = samples, step: int = step):
                nonlocal size
                for slot, image in enumerate(slot_images(episode)):
                    shape = (image.shape[1], image.shape[0])
                    if size is None:
                        size = shape
                    elif shape != size:
                        raise ExportError(
                            f"episode {episode.source.name}: frames of {shape[0]}×{shape[1]} px, "
                            f"but earlier episodes' are {size[0]}×{size[1]}; a LeRobot video "
                            "feature has one size: export each resolution to its own folder"
                        )
                    if shape[0] % 2 or shape[1] % 2:
                        raise ExportError(
                            f"episode {episode.source.name}: {shape[0]}×{shape[1]} px frames; "
                            "H.264 (yuv420p) needs an even width and height"
                        )
                    if slot % step == 0:
                        samples.append(image)
                    yield image

            row = _episode_row(episode, episode_index, first_index, task)
            row.update(video.add_episode(images()))
            row.update(writer.add(table))
            stats = _table_stats(table, features)
            stats[fmt.CAMERA_KEY] = st.image_stats(samples)
            image_parts.append(stats[fmt.CAMERA_KEY])
            for key, value in stats.items():
                for stat, array in value.items():
                    row[f"stats/{key}/{stat}"] = array.tolist()
            rows.append(row)
            table_stats.append(table)
            quality.merge(episode.quality)
            largest_offset = max(largest_offset, episode.largest_timestamp_offset_s)
            first_index += len(episode)
    finally:
        writer.close()
        video.close()

    assert size is not None and video.first_file is not None
    width, height = size
    video_feature = {
        "dtype": "video",
        "shape": [height, width, 3],
        "names": ["height", "width", "channels"],
        "info": video_info(video.first_file, fps),
    }
    features = _features(_state_info(quality), _timing_info(largest_offset), video_feature)
    dataset_stats = _table_stats(pa.concat_tables(table_stats), features)
    dataset_stats[fmt.CAMERA_KEY] = st.combine(image_parts)

    episodes_path = root / fmt.EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(_episodes_table(rows), episodes_path, compression="snappy")
    pq.write_table(fmt.tasks_table(task_list), root / fmt.TASKS_PATH)
    _write_json(root / fmt.STATS_PATH, {k: st.to_json(v) for k, v in dataset_stats.items()})
    info = {
        "codebase_version": fmt.CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": len(rows),
        "total_frames": first_index,
        "total_tasks": len(task_list),
        "chunks_size": fmt.CHUNKS_SIZE,
        "data_files_size_in_mb": fmt.DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": fmt.VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{len(rows)}"},
        "data_path": fmt.DATA_PATH,
        "video_path": fmt.VIDEO_PATH,
        "features": features,
    }
    _write_json(root / fmt.INFO_PATH, info)  # last: a folder without it is not a dataset
    return first_index


def _state_info(quality: ResampleQuality) -> dict[str, Any]:
    loo = quality.loo_error
    rates = [r for r in quality.state_rates_hz if math.isfinite(r)]
    return {
        "resampling": (
            "linear interpolation of each component, at the measured capture time of the "
            f"slot's frame ({fmt.CAPTURE_TIME_KEY}), between the two robot-state samples "
            "around it; the TCP quaternion (tcp.qx…qw) is hemisphere-aligned before and "
            "normalised after; a frame outside the state's span takes the end sample"
        ),
        "state_rate_hz": {"min": min(rates), "max": max(rates)} if rates else None,
        "largest_gap_to_state_sample_s": round(quality.largest_gap_s, 9),
        "largest_time_outside_state_s": round(quality.frames_outside_state_s, 9),
        "largest_error_estimate": (
            None
            if loo is None
            else {name: _finite(v) for name, v in zip(fmt.STATE_NAMES, loo, strict=True)}
        ),
        "largest_error_method": (
            "leave-one-out: each interior state sample predicted from its two neighbours "
            "(twice the real interpolation span, so an upper estimate), the largest "
            "|predicted - measured| per component over all episodes, in its unit"
        ),
    }


def _timing_info(largest_offset_s: float) -> dict[str, Any]:
    return {
        "unit": "s",
        "meaning": (
            "the measured capture time of the slot's frame, from the episode's first "
            "frame (capture_start_time_ns in the episode table); `timestamp` is the "
            "nominal frame_index / fps"
        ),
        "largest_offset_from_timestamp_s": round(largest_offset_s, 9),
    }


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=4, ensure_ascii=False) + "\n", encoding="utf-8")
