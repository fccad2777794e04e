"""``visclab view``: episode logs -> Rerun recordings (one per episode, id = episode id).

What comes from where:

* Rerun's own MCAP loader (``rerun.chunk.McapReader``) brings in the camera images
  (``/camera/color``), joint states and gripper series (``/robot/joint_states/*``,
  ``/robot/gripper/*``), the end-effector pose and the event log (``/episode/events``).
* This module logs beside them with the SDK, on the same timelines
  (``message_publish_time`` and ``timestamp`` = sample time): the wrench
  (``/plots/wrench/force_n``, ``/plots/wrench/torque_nm``), gripper width and grasp force
  (``/plots/gripper/*``), end-effector position (``/plots/ee/position_m``), phase markers
  (``/plots/phase``: the current phase's ordinal as a step series), for simulated logs the
  true free-surface height at the walls and middle (``/plots/sim/surface_height_m``), and
  the labels with a
  table of events (``/episode/labels`` markdown document); plus a blueprint laying out
  camera, plots, labels and the event log.

Saving: ``--save out.rrd`` with one episode writes exactly that file; with several
episodes ``--save`` names a folder that receives ``<episode_id>.rrd`` per episode
(``/`` in ids becomes ``_``) (one
recording per file, so each can be shared or deleted on its own). Each file is written
as ``.partial``, re-opened with ``rerun.chunk.RrdReader`` and checked to hold every camera
frame and the joint and wrench series before it is renamed; otherwise the command fails.

Live viewing starts the ``rerun`` viewer bound to 127.0.0.1 and streams to it over gRPC;
on a machine without a display that fails with a clear error suggesting ``--save``.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from visclab.logging.errors import LogError, LogExistsError
from visclab.logging.reader import EpisodeReader
from visclab.logging.schema import PHASE_EVENTS, TOPIC_CAMERA, EpisodeEvent, EpisodeMetadata

APPLICATION_ID = "visclab"
TIMELINE = "message_publish_time"  # shared by every natively loaded topic
IMAGE_TIMELINE = "timestamp"  # foxglove messages' own stamp, also the images' timeline
ENTITY_WRENCH_FORCE = "/plots/wrench/force_n"
ENTITY_WRENCH_TORQUE = "/plots/wrench/torque_nm"
ENTITY_GRIPPER_WIDTH = "/plots/gripper/width_m"
ENTITY_GRIPPER_FORCE = "/plots/gripper/grasp_force_n"
ENTITY_EE_POSITION = "/plots/ee/position_m"
ENTITY_PHASE = "/plots/phase"
ENTITY_SURFACE = "/plots/sim/surface_height_m"
PHASE_ORDER = {name: i for i, name in enumerate(PHASE_EVENTS)}
ENTITY_LABELS = "/episode/labels"
ENTITY_JOINT_POSITION = "/robot/joint_states/position"


@dataclass(frozen=True)
class SavedRecording:
    """One verified .rrd file."""

    path: Path
    episode_id: str
    frames: int
    joint_rows: int
    wrench_rows: int


def blueprint() -> Any:
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin=TOPIC_CAMERA, name="camera"),
                rrb.Horizontal(
                    rrb.TextDocumentView(origin=ENTITY_LABELS, name="labels"),
                    rrb.TextLogView(origin="/episode/events", name="events"),
                ),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=ENTITY_JOINT_POSITION, name="joint positions"),
                rrb.TimeSeriesView(origin=ENTITY_EE_POSITION, name="end-effector position (m)"),
                # one unit per plot: N and N m, m and N differ by orders of magnitude
                rrb.Tabs(
                    rrb.TimeSeriesView(origin=ENTITY_WRENCH_FORCE, name="force (N)"),
                    rrb.TimeSeriesView(origin=ENTITY_WRENCH_TORQUE, name="torque (N m)"),
                ),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin=ENTITY_GRIPPER_FORCE, name="grasp force (N)"),
                    rrb.TimeSeriesView(origin=ENTITY_GRIPPER_WIDTH, name="gripper width (m)"),
                ),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin=ENTITY_PHASE, name="phase"),
                    rrb.TimeSeriesView(origin=ENTITY_SURFACE, name="sim: true surface (m)"),
                ),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=False,
    )


def labels_markdown(meta: EpisodeMetadata) -> str:
    rows = [
        ("episode", meta.episode_id),
        ("session", meta.session_id),
        ("sample", meta.sample),
        ("repetition", meta.repetition),
        ("fluid class", meta.fluid_class),
        ("viscosity", f"{meta.viscosity_cp:g} cP"),
        ("provenance", meta.viscosity_provenance),
        ("concentration", _concentration(meta)),
        ("temperature", f"{meta.temperature_c:g} °C"),
        ("protocol", f"{meta.protocol_name} ({meta.protocol_sha256[:12]})"),
        ("robot / camera", f"{meta.robot_backend} / {meta.camera_backend}"),
        ("software", meta.software_version),
    ]
    body = "\n".join(f"| {k} | {v} |" for k, v in rows)
    return f"# {meta.sample} — {meta.episode_id}\n\n| field | value |\n|---|---|\n{body}\n"


def phases_markdown(events: list[EpisodeEvent]) -> str:
    """The phase markers as a table: ordinal (the value of the phase plot), name, time."""
    if not events:
        return ""
    start = events[0].time_ns
    rows = [
        f"| {PHASE_ORDER.get(e.name, '—')} | {e.name} | {(e.time_ns - start) * 1e-9:.3f} "
        f"| {e.detail} |"
        for e in events
    ]
    return (
        "\n## Events\n\n| phase | event | t (s) | detail |\n|---|---|---|---|\n"
        + "\n".join(rows)
        + "\n"
    )


def phase_staircase(events: list[EpisodeEvent]) -> tuple[np.ndarray, np.ndarray]:
    """(times ns, values) drawing the current phase's ordinal as steps: each phase value
    is held until 1 ns before the next phase marker."""
    phases = [e for e in events if e.name in PHASE_ORDER]
    times: list[int] = []
    values: list[float] = []
    for i, event in enumerate(phases):
        times.append(event.time_ns)
        values.append(float(PHASE_ORDER[event.name]))
        if i + 1 < len(phases) and phases[i + 1].time_ns > event.time_ns:
            times.append(phases[i + 1].time_ns - 1)
            values.append(float(PHASE_ORDER[event.name]))
    return np.asarray(times, dtype=np.int64), np.asarray(values, dtype=np.float64)


def _concentration(meta: EpisodeMetadata) -> str:
    if meta.concentration_percent is None:
        return "—"
    return f"{meta.concentration_percent:g} % {meta.concentration_basis or ''}".strip()


def _time_columns(times_ns: np.ndarray) -> list[Any]:
    import rerun as rr

    stamps = times_ns.astype("datetime64[ns]")
    return [
        rr.TimeColumn(TIMELINE, timestamp=stamps),
        rr.TimeColumn(IMAGE_TIMELINE, timestamp=stamps),
    ]


def log_episode(rec: Any, log: EpisodeReader) -> None:
    """Send one episode to ``rec``: Rerun's MCAP loader, then our SDK series and blueprint."""
    import rerun as rr
    from rerun.chunk import McapReader

    rec.send_chunks(McapReader(log.path).stream())

    meta = log.metadata
    rec.log(
        ENTITY_LABELS,
        rr.TextDocument(
            labels_markdown(meta) + phases_markdown(log.events()), media_type="text/markdown"
        ),
        static=True,
    )
    state = log.robot_state()
    if len(state):
        t = _time_columns(state.time_ns)
        series = [
            (ENTITY_WRENCH_FORCE, state.ee_force_n, ["fx", "fy", "fz"]),
            (ENTITY_WRENCH_TORQUE, state.ee_torque_nm, ["tx", "ty", "tz"]),
            (ENTITY_EE_POSITION, state.ee_position_m, ["x", "y", "z"]),
            (ENTITY_GRIPPER_WIDTH, state.gripper_width_m[:, None], ["width"]),
            (ENTITY_GRIPPER_FORCE, state.grasp_force_n[:, None], ["grasp force"]),
        ]
        for entity, values, names in series:
            rec.log(entity, rr.SeriesLines(names=names), static=True)
            rec.send_columns(entity, indexes=t, columns=rr.Scalars.columns(scalars=values))

    surface = log.fluid_surface()
    if surface is not None and surface.height_m.shape[1] >= 2:
        # Simulated lab only: the true free surface at the walls and the middle (sloshing).
        h = surface.height_m
        columns = np.stack([h[:, 0], h[:, h.shape[1] // 2], h[:, -1]], axis=1)
        rec.log(
            ENTITY_SURFACE,
            rr.SeriesLines(names=["trailing wall (-x)", "middle", "leading wall (+x)"]),
            static=True,
        )
        rec.send_columns(
            ENTITY_SURFACE,
            indexes=_time_columns(surface.time_ns),
            columns=rr.Scalars.columns(scalars=columns),
        )

    events = log.events()
    phase_times, phase_values = phase_staircase(events)
    if phase_times.size:
        rec.log(ENTITY_PHASE, rr.SeriesLines(names=["phase (see labels)"]), static=True)
        rec.send_columns(
            ENTITY_PHASE,
            indexes=_time_columns(phase_times),
            columns=rr.Scalars.columns(scalars=phase_values),
        )
    rec.send_blueprint(blueprint())


def _new_recording(episode_id: str) -> Any:
    import rerun as rr

    return rr.RecordingStream(APPLICATION_ID, recording_id=episode_id)


def rrd_row_counts(path: Path) -> Counter[tuple[str, str]]:
    """Rows per (entity, component) in the first recording of an .rrd, read with Rerun's
    own reader."""
    from rerun.chunk import RrdReader

    counts: Counter[tuple[str, str]] = Counter()
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                counts[(chunk.entity_path, name)] += chunk.num_rows
    return counts


def verify_rrd(path: Path, episode_id: str, frames: int, state_samples: int) -> SavedRecording:
    """Re-open a saved .rrd with Rerun's reader and ``rerun rrd verify``, and check it
    holds what the log held.

    Raises:
        LogError: the file is unreadable, belongs to another recording, or lacks frames
            or series.
    """
    from rerun.chunk import RrdReader

    try:
        recordings = RrdReader(path).recordings()
        counts = rrd_row_counts(path)
    except Exception as error:
        raise LogError(f"the saved {path} cannot be read back by Rerun ({error})") from error
    check = subprocess.run(
        [_rerun_binary(), "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        env={**os.environ, "RERUN_TELEMETRY_ENABLED": "false"},
        timeout=300,
    )
    if check.returncode != 0:
        detail = (check.stderr.strip().splitlines() or ["no output"])[-1]
        raise LogError(f"`rerun rrd verify` rejects the saved {path}: {detail}")
    ids = [r.recording_id for r in recordings]
    if ids != [episode_id]:
        raise LogError(f"{path} holds recordings {ids}, expected exactly [{episode_id!r}]")
    got_frames = counts[(TOPIC_CAMERA, "EncodedImage:blob")]
    joint_rows = counts[(ENTITY_JOINT_POSITION, "Scalars:scalars")]
    wrench_rows = counts[(ENTITY_WRENCH_FORCE, "Scalars:scalars")]
    problems = []
    if got_frames != frames:
        problems.append(f"{got_frames} of {frames} camera frames")
    if joint_rows != state_samples:
        problems.append(f"{joint_rows} of {state_samples} joint-state rows")
    if wrench_rows != state_samples:
        problems.append(f"{wrench_rows} of {state_samples} wrench rows")
    if problems:
        raise LogError(
            f"the Rerun recording for {episode_id} is incomplete ({'; '.join(problems)}); "
            "nothing was saved — check the log with `visclab info`"
        )
    return SavedRecording(path, episode_id, got_frames, joint_rows, wrench_rows)


def _open_viewable(logs: list[Path]) -> list[EpisodeReader]:
    readers = [EpisodeReader(p) for p in logs]
    for reader in readers:
        if reader.frame_count == 0:
            raise LogError(
                f"{reader.path} has no camera frames; there is nothing to view — check it "
                "with `visclab info`"
            )
    return readers


def save_targets(logs: list[Path], episode_ids: list[str], save: Path) -> list[Path]:
    """Where each episode's .rrd goes (see the module docstring)."""
    if len(logs) == 1 and save.suffix == ".rrd" and not save.is_dir():
        return [save]
    if save.suffix == ".rrd" and not save.is_dir():
        raise LogError(
            f"{len(logs)} episodes but --save {save} names one file; give a folder "
            "(one <episode_id>.rrd per episode is written there)"
        )
    duplicates = [e for e, n in Counter(episode_ids).items() if n > 1]
    if duplicates:
        raise LogError(f"episode id(s) {duplicates} appear in more than one log; view them apart")
    names = [rrd_file_name(e) for e in episode_ids]
    clashes = [n for n, k in Counter(names).items() if k > 1]
    if clashes:
        raise LogError(f"episode ids map to the same file name(s) {clashes}; view them apart")
    return [save / name for name in names]


def rrd_file_name(episode_id: str) -> str:
    """``<episode_id>.rrd`` with anything but letters, digits, ``.``, ``_``, ``-`` replaced
    by ``_`` (episode ids look like ``<session>/<stem>``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", episode_id).lstrip(".") + ".rrd"


def save_recordings(
    logs: list[Path], save: Path, *, overwrite: bool = False
) -> list[SavedRecording]:
    """Write and verify one .rrd per episode log.

    Raises:
        LogError (and subclasses): a log is unreadable (truncated logs: run
            ``visclab recover``), a target exists without ``overwrite``, or a saved file
            fails verification (it is then removed).
    """
    readers = _open_viewable(logs)  # validate everything before writing anything
    targets = save_targets(logs, [r.metadata.episode_id for r in readers], save)
    for target in targets:
        if target.exists() and not overwrite:
            raise LogExistsError(
                f"{target} already exists; pass --overwrite or choose another path"
            )
    from visclab.atomic_file import FileWriteError, check_writable, make_dirs

    try:  # before any work: a read-only or full destination is one message
        for folder in sorted({t.parent for t in targets}):
            check_writable(folder)
    except FileWriteError as error:
        raise LogError(f"cannot save .rrd files: {error}") from None
    saved = []
    for reader, target in zip(readers, targets, strict=True):
        try:
            make_dirs(target.parent)
        except FileWriteError as error:
            raise LogError(f"cannot save {target}: {error}") from None
        partial = target.with_name(target.name + ".partial")
        partial.unlink(missing_ok=True)
        rec = _new_recording(reader.metadata.episode_id)
        try:
            rec.save(partial, default_blueprint=blueprint())
            log_episode(rec, reader)
            rec.flush()
            rec.disconnect()
            result = verify_rrd(
                partial,
                reader.metadata.episode_id,
                reader.frame_count,
                reader.message_count("/robot/joint_states"),
            )
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
        os.replace(partial, target)
        saved.append(replace(result, path=target))
    return saved


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rerun_binary() -> str:
    candidate = Path(sys.executable).parent / "rerun"
    if candidate.exists():
        return str(candidate)
    found = shutil.which("rerun")
    if found is None:
        raise LogError("the `rerun` viewer binary is not installed; run `make setup`")
    return found


def _has_display() -> bool:
    if sys.platform != "linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def spawn_viewer(timeout_s: float = 10.0) -> str:
    """Start a Rerun viewer listening on 127.0.0.1 only; return its gRPC proxy URL.

    Raises:
        LogError: no display, or the viewer did not start.
    """
    if not _has_display():
        raise LogError(
            "no display to open the Rerun viewer on (DISPLAY/WAYLAND_DISPLAY unset); "
            "use `visclab view LOG --save out.rrd` and open the file elsewhere"
        )
    port = _free_port()
    process = subprocess.Popen(
        [_rerun_binary(), "--bind", "127.0.0.1", "--port", str(port)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            message = process.stderr.read().decode(errors="replace") if process.stderr else ""
            last = message.strip().splitlines()[-1:] or ["no output"]
            raise LogError(
                f"the Rerun viewer could not start ({last[0]}); on a headless machine use "
                "`visclab view LOG --save out.rrd`"
            )
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return f"rerun+http://127.0.0.1:{port}/proxy"
        except OSError:
            time.sleep(0.1)
    process.terminate()
    raise LogError(
        f"the Rerun viewer did not open port {port} within {timeout_s:g} s; "
        "use `visclab view LOG --save out.rrd` instead"
    )


def show_recordings(logs: list[Path]) -> list[str]:
    """Stream each episode to a freshly started local viewer; return the episode ids."""
    readers = _open_viewable(logs)
    url = spawn_viewer()
    ids = []
    for reader in readers:
        rec = _new_recording(reader.metadata.episode_id)
        rec.connect_grpc(url, default_blueprint=blueprint())
        log_episode(rec, reader)
        rec.flush()
        rec.disconnect()
        ids.append(reader.metadata.episode_id)
    return ids
