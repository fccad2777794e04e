"""``visclab view``: episode logs -> Rerun recordings (one per episode, id = episode id).

Everything is logged with the Rerun SDK through :mod:`visclab.view.blueprint`,
the view ``record --live`` uses too (same entities, timelines, colours and blueprint):
the camera images as logged (JPEG, ``/camera/color``), the arm's joint positions, the
hand position, wrench, gripper width and grasp force, the phase as a staircase, for
simulated logs the true free-surface height at the walls and middle, the event log and
the labels, and a 3D scene (the arm from its joints, the camera frustum, the simulated
bottle and fluid surface: :mod:`visclab.view.scene`). Time is ``episode``
(seconds since ``record_start``, the default) and ``wall_clock``. (Rerun's own MCAP
loader also reads the raw logs: ``rerun LOG.mcap``.)

Several episodes (a session folder, say) share one blueprint (y ranges covering every
episode: :func:`visclab.view.session.shared_blueprint`) and get one more recording, the
session overview (:mod:`visclab.view.session`).

Saving: ``--save out.rrd`` writes exactly that file: one episode's recording, or for
several every episode's recording and the overview (each written on its own, merged with
``rerun rrd merge``, which keeps recordings apart). ``--save`` naming a folder gives
``<episode_id>.rrd`` per episode (``/`` in ids becomes ``_``) and, for several, the
overview's ``<session>_overview.rrd`` (one recording per file, so each can be shared or
deleted on its own). Each file is written as ``.partial``, re-opened with
``rerun.chunk.RrdReader`` and ``rerun rrd verify`` and checked to hold every camera frame
and the joint and wrench series (and the overview's table) before it is renamed;
otherwise the command fails.

Viewing starts a viewer (:mod:`visclab.view.viewer`) bound to 127.0.0.1: a
native window, or with ``web=True`` Rerun's web viewer (URL and ssh forwarding printed);
either is ended when ``visclab view`` ends.
"""

from __future__ import annotations

import contextlib
import errno as errnos
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from visclab.atomic_file import (
    FileWriteError,
    as_write_error,
    check_writable,
    make_dirs,
    overwrite_refusal,
)
from visclab.episode_log.errors import LogError, LogExistsError
from visclab.episode_log.reader import EpisodeReader
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import EVENT_RECORD_START, QA_METADATA_NAME
from visclab.formats.qa_record import QaReport
from visclab.hangup import signals_to_take
from visclab.view import blueprint as vd
from visclab.view import scene as scene_view
from visclab.view.viewer import ViewerProcess, rerun_binary, ssh_hint, start_viewer

APPLICATION_ID = vd.APPLICATION_ID
ENTITY_WRENCH_FORCE = vd.WRENCH_FORCE
ENTITY_JOINT_POSITION = vd.JOINT_POSITIONS
CAMERA = vd.CAMERA


@dataclass(frozen=True)
class SavedRecording:
    """One verified .rrd file."""

    path: Path
    episode_id: str
    frames: int
    joint_rows: int
    wrench_rows: int
    recordings: int = 1
    """More than 1: a session in one file (every episode and the overview)."""


def record_start_ns(log: EpisodeReader) -> int:
    """The episode's ``record_start`` (its first event, frame or state otherwise)."""
    events = log.events()
    for event in events:
        if event.name == EVENT_RECORD_START:
            return event.time_ns
    candidates = [e.time_ns for e in events[:1]]
    times = log.frame_times_ns()
    if times.size:
        candidates.append(int(times[0]))
    state = log.robot_state()
    if len(state):
        candidates.append(int(state.time_ns[0]))
    return min(candidates) if candidates else 0


def episode_blueprint(log: EpisodeReader) -> Any:
    """The view definition's blueprint, with y ranges from this episode's data."""
    ranges, duration_s = episode_view_ranges(log)
    return vd.blueprint(
        ranges, duration_s=duration_s, cameras=further_cameras(log), depths=depth_cameras(log)
    )


def depth_cameras(log: EpisodeReader) -> list[str | None]:
    """The cameras with depth images (None: the primary), each its own depth view."""
    names: list[str | None] = []
    if log.depth_count:
        names.append(None)
    for name in further_cameras(log):
        if EpisodeReader(log.path, camera=name).depth_count:
            names.append(name)
    return names


def further_cameras(log: EpisodeReader) -> list[str]:
    """The episode's further cameras that have frames (each gets its own image view)."""
    names = []
    for name in log.cameras[1:]:
        try:
            topic = log.camera_topics(name).color
        except LogError:  # named in the record, but no topic of its own
            continue
        if log.message_count(topic) > 0:
            names.append(name)
    return names


def further_frame_counts(log: EpisodeReader) -> dict[str, int]:
    """Frames of each further camera by its image entity (what a saved .rrd must hold)."""
    return {
        vd.camera_entity(name): log.message_count(log.camera_topics(name).color)
        for name in further_cameras(log)
    }


def episode_view_ranges(log: EpisodeReader) -> tuple[dict[str, tuple[float, float]], float | None]:
    """The plots' y ranges for this episode's data, and its duration (s)."""
    state = vd.StateColumns.from_arrays(log.robot_state())
    surface = log.fluid_surface()
    start_ns = record_start_ns(log)
    ends = [int(e.time_ns) for e in log.events()[-1:]]
    if len(state):
        ends.append(int(state.time_ns[-1]))
    times = log.frame_times_ns()
    if times.size:
        ends.append(int(times[-1]))
    duration_s = (max(ends) - start_ns) * 1e-9 if ends else None
    surface_m = None if surface is None else _surface_columns(surface)
    return vd.plot_ranges(state, surface_m=surface_m), duration_s


def _surface_columns(surface: Any) -> np.ndarray:
    h = surface.height_m
    return np.stack([h[:, 0], h[:, h.shape[1] // 2], h[:, -1]], axis=1)


def log_episode(rec: Any, log: EpisodeReader, *, blueprint: Any | None = None) -> None:
    """Send one episode to ``rec`` through the view definition, blueprint included."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    meta = log.metadata
    start_ns = record_start_ns(log)
    vd.start_recording(rec, meta.episode_id, start_ns)
    surface = log.fluid_surface()
    has_surface = surface is not None and surface.height_m.shape[1] >= 2
    vd.log_styles(rec, surface=has_surface)
    vd.log_labels(rec, meta)
    vd.log_qa(rec, qa_markdown(log))
    _log_camera_frames(rec, log, start_ns, vd.CAMERA)
    for name in further_cameras(log):
        _log_camera_frames(
            rec, EpisodeReader(log.path, camera=name), start_ns, vd.camera_entity(name)
        )
    for name in depth_cameras(log):
        camera_log = log if name is None else EpisodeReader(log.path, camera=name)
        vd.log_depth_frames(rec, camera_log.depth_frames(), start_ns, vd.depth_entity(name))
    state = vd.StateColumns.from_arrays(log.robot_state())
    vd.log_state(rec, state, start_ns)
    if has_surface:
        rec.send_columns(
            vd.SURFACE,
            indexes=vd.time_columns(surface.time_ns, start_ns),
            columns=rr.Scalars.columns(scalars=_surface_columns(surface)),
        )
    for event in log.events():
        vd.log_event(rec, event, start_ns)
    log_scene(rec, log, start_ns)
    rec.send_blueprint(blueprint if blueprint is not None else episode_blueprint(log))


def _log_camera_frames(rec: Any, log: EpisodeReader, start_ns: int, entity: str) -> None:
    """The frames of ``log``'s camera, as logged (JPEG), to ``entity``."""
    times, jpegs = [], []
    for frame in log.jpeg_frames():
        times.append(frame.capture_time_ns)
        jpegs.append(frame.jpeg)
        if len(jpegs) == 64:  # bounded memory for long episodes
            vd.log_jpeg_frames(rec, times, jpegs, start_ns, entity)
            times, jpegs = [], []
    vd.log_jpeg_frames(rec, times, jpegs, start_ns, entity)


def qa_markdown(log: EpisodeReader) -> str:
    """The stored ``visclab.episode.qa`` record as the QA panel's text."""
    record = log.metadata_record(QA_METADATA_NAME)
    if record is None:
        return "No QA in this log: run `visclab qa` on it."
    try:
        return QaReport.from_metadata(record, str(log.path)).markdown()
    except FormatError as error:
        return str(error)


def log_scene(rec: Any, log: EpisodeReader, start_ns: int) -> None:
    """The 3D scene: the arm from the logged joints, the camera, the sim's bottle."""
    scene_view.log_robot_model(rec)
    state = log.robot_state()
    scene_view.log_arm(
        rec, state.time_ns, state.joint_positions_rad, state.finger_positions_m, start_ns
    )
    views = [(None, log)]
    views += [(n, EpisodeReader(log.path, camera=n)) for n in further_cameras(log)]
    for name, camera_log in views:
        camera = camera_log.camera_pose()
        if camera is None:
            continue
        calibration = camera_log.calibration()
        scene_view.log_camera(
            rec,
            camera.translation_m,
            camera.rotation_xyzw,
            None if calibration is None else calibration.k,
            None if calibration is None else (calibration.width, calibration.height),
            scene_view.camera_3d_entity(name),
        )
    for time_ns, points, colors in log.scene_points():
        scene_view.log_scene_points(rec, time_ns, points, colors, start_ns)


def rrd_row_counts(path: Path, recording_id: str | None = None) -> Counter[tuple[str, str]]:
    """Rows per (entity, component) in a recording of an .rrd (the first one, or the one
    with this id), read with Rerun's own reader."""
    # Lazy: rerun loads only where something is drawn (not to record).
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = None
    if recording_id is not None:
        store = next((r for r in reader.recordings() if r.recording_id == recording_id), None)
        if store is None:
            raise LogError(f"{path} holds no recording {recording_id!r}")
    counts: Counter[tuple[str, str]] = Counter()
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                counts[(chunk.entity_path, name)] += chunk.num_rows
    return counts


def verify_rrd(
    path: Path,
    episode_id: str,
    frames: int,
    state_samples: int,
    further_frames: dict[str, int] | None = None,
) -> SavedRecording:
    """Re-open a saved .rrd with Rerun's reader and ``rerun rrd verify``, and check it
    holds what the log held.

    Raises:
        LogError: the file is unreadable, belongs to another recording, or lacks frames
            or series.
    """
    # Lazy: rerun loads only where something is drawn (not to record).
    from rerun.chunk import RrdReader

    try:
        recordings = RrdReader(path).recordings()
    except Exception as error:
        raise LogError(f"the saved {path} cannot be read back by Rerun ({error})") from error
    _rrd_verify(path)
    ids = [r.recording_id for r in recordings]
    if ids != [episode_id]:
        raise LogError(f"{path} holds recordings {ids}, expected exactly [{episode_id!r}]")
    return _check_counts(path, episode_id, frames, state_samples, further_frames)


def _rrd_verify(path: Path) -> None:
    check = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        env={**os.environ, "RERUN_TELEMETRY_ENABLED": "false"},
        timeout=300,
    )
    if check.returncode != 0:
        detail = (check.stderr.strip().splitlines() or ["no output"])[-1]
        raise LogError(f"`rerun rrd verify` rejects the saved {path}: {detail}")


def _check_counts(
    path: Path,
    episode_id: str,
    frames: int,
    state_samples: int,
    further_frames: dict[str, int] | None = None,
) -> SavedRecording:
    try:
        counts = rrd_row_counts(path, episode_id)
    except LogError:
        raise
    except Exception as error:
        raise LogError(f"the saved {path} cannot be read back by Rerun ({error})") from error
    got_frames = counts[(CAMERA, "EncodedImage:blob")]
    joint_rows = counts[(ENTITY_JOINT_POSITION, "Scalars:scalars")]
    wrench_rows = counts[(ENTITY_WRENCH_FORCE, "Scalars:scalars")]
    problems = []
    if got_frames != frames:
        problems.append(f"{got_frames} of {frames} camera frames")
    if joint_rows != state_samples:
        problems.append(f"{joint_rows} of {state_samples} joint-state rows")
    if wrench_rows != state_samples:
        problems.append(f"{wrench_rows} of {state_samples} wrench rows")
    for entity, expected in (further_frames or {}).items():
        got = counts[(entity, "EncodedImage:blob")]
        if got != expected:
            problems.append(f"{got} of {expected} frames of {entity}")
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


_OS_ERROR = re.compile(r"os error (\d+)")
LOW_SPACE_BYTES = 1 << 20
"""Free space below which a Rerun write failure without an errno reads as a full disk
(its file-writer thread only says it "shut down prematurely")."""


def rrd_write_error(target: Path, partial: Path, error: RuntimeError) -> LogError:
    """One message for a failed Rerun file write: the disk full, read-only or not
    permitted (its errno, or else the free space left beside ``partial``), or Rerun's own
    words."""

    found = _OS_ERROR.search(str(error))
    code = int(found.group(1)) if found else None
    if code is None:
        with contextlib.suppress(OSError):
            if shutil.disk_usage(partial.parent).free < LOW_SPACE_BYTES:
                code = errnos.ENOSPC
    if code is None:
        return LogError(f"cannot save {target}: Rerun could not write it ({error})")
    reason = OSError(code, os.strerror(code))
    return LogError(f"cannot save .rrd files: {as_write_error(target, reason)}")


def write_rrd(
    reader: EpisodeReader, target: Path, partial: Path, blueprint: Any | None = None
) -> None:
    """Write one episode's recording to ``partial`` through Rerun's file sink.

    While the file is written, what Rerun's own logger prints (on file descriptor 2, from
    its writer threads too) is held back. It is passed on when the write succeeds; when it
    fails, the one :class:`LogError` says what happened, and Rerun's lines about the same
    failure ("Failed to write log stream", "Dropping data in MemorySink", …) are dropped.

    Raises:
        LogError: the write failed (disk full, read-only, not permitted, or Rerun's words).
    """

    def make() -> tuple[Any, Any]:
        bp = blueprint if blueprint is not None else episode_blueprint(reader)
        return vd.new_recording(reader.metadata.episode_id), bp

    _write_recording(make, lambda rec, bp: log_episode(rec, reader, blueprint=bp), target, partial)


def write_overview_rrd(overview: Any, target: Path, partial: Path) -> None:
    """Write the session overview recording (:mod:`visclab.view.session`) like
    :func:`write_rrd`."""
    # Lazy: view.session imports this module.
    from visclab.view import session as session_view

    def make() -> tuple[Any, Any]:
        return (
            session_view.new_overview_recording(overview),
            session_view.overview_blueprint(overview),
        )

    def send(rec: Any, bp: Any) -> None:
        session_view.log_overview(rec, overview)
        rec.send_blueprint(bp)

    _write_recording(make, send, target, partial)


def _write_recording(
    make: Callable[[], tuple[Any, Any]],
    send: Callable[[Any, Any], None],
    target: Path,
    partial: Path,
) -> None:
    with _stderr_held() as held:
        rec, bp = make()
        try:
            rec.save(partial, default_blueprint=bp)
            send(rec, bp)
            rec.flush()
            rec.disconnect()
        except RuntimeError as error:  # how Rerun's file sink reports an I/O failure
            with contextlib.suppress(RuntimeError):
                rec.disconnect()
            del rec, bp  # their streams' last words come at the drop, while stderr is held
            traceback.clear_frames(error.__traceback__)  # and the streams Rerun's frames hold
            held.drop()
            raise rrd_write_error(target, partial, error) from error
        del rec, bp


class _HeldOutput:
    def __init__(self) -> None:
        self.dropped = False

    def drop(self) -> None:
        self.dropped = True


@contextlib.contextmanager
def _stderr_held() -> Iterator[_HeldOutput]:
    """Send file descriptor 2 to a temporary file for the block; afterwards copy it back
    to the real stderr unless the block called ``drop()``."""

    held = _HeldOutput()
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.flush()
    with contextlib.ExitStack() as stack:
        try:
            buffer = stack.enter_context(tempfile.TemporaryFile())
            saved_fd = os.dup(2)
        except OSError:  # no temporary space or no spare descriptor: print as it comes
            buffer = None
        if buffer is None:
            yield held
            return
        stack.callback(os.close, saved_fd)
        os.dup2(buffer.fileno(), 2)
        try:
            yield held
        finally:
            with contextlib.suppress(OSError, ValueError):
                sys.stderr.flush()
            os.dup2(saved_fd, 2)
            if not held.dropped:
                buffer.seek(0)
                with contextlib.suppress(OSError):
                    text = memoryview(buffer.read())
                    while text:
                        text = text[os.write(2, text) :]


def save_recordings(
    logs: list[Path], save: Path, *, overwrite: bool = False
) -> list[SavedRecording]:
    """Write and verify the .rrd files of these episode logs (see the module docstring):
    one file for one episode; for several, one file holding every episode's recording and
    the session overview (``--save X.rrd``), or a folder of one file each.

    Raises:
        LogError (and subclasses): a log is unreadable (truncated logs: run
            ``visclab recover``), a target exists without ``overwrite``, or a saved file
            fails verification (it is then removed).
    """
    # Lazy: view.session imports this module.
    from visclab.view import session as session_view

    readers = _open_viewable(logs)  # validate everything before writing anything
    ids = [r.metadata.episode_id for r in readers]
    one_file = len(readers) > 1 and save.suffix == ".rrd" and not save.is_dir()
    if one_file:
        duplicates = [e for e, n in Counter(ids).items() if n > 1]
        if duplicates:
            raise LogError(
                f"episode id(s) {duplicates} appear in more than one log; view them apart"
            )
        targets = [save]
    else:
        targets = save_targets(logs, ids, save)
    overview = session_view.build_overview(readers) if len(readers) > 1 else None
    overview_target = None
    if overview is not None and not one_file:
        overview_target = save / rrd_file_name(overview.recording_id)
        if overview_target in targets:
            raise LogError(f"an episode id maps to {overview_target.name}; view them apart")

    all_targets = targets + ([overview_target] if overview_target is not None else [])
    for target in all_targets:
        refusal = overwrite_refusal(target, overwrite, "--overwrite")
        if refusal is not None:
            raise LogExistsError(refusal)

    try:  # before any work: a read-only or full destination is one message
        for folder in sorted({t.parent for t in all_targets}):
            check_writable(folder)
    except FileWriteError as error:
        raise LogError(f"cannot save .rrd files: {error}") from None
    blueprint = session_view.shared_blueprint(readers) if len(readers) > 1 else None
    if one_file:
        assert overview is not None
        try:
            make_dirs(save.parent)
        except FileWriteError as error:
            raise LogError(f"cannot save {save}: {error}") from None
        return [save_session_rrd(readers, overview, blueprint, save)]
    saved = []
    for reader, target in zip(readers, targets, strict=True):
        try:
            make_dirs(target.parent)
        except FileWriteError as error:
            raise LogError(f"cannot save {target}: {error}") from None
        partial = target.with_name(target.name + ".partial")
        partial.unlink(missing_ok=True)
        try:
            write_rrd(reader, target, partial, blueprint)
            result = verify_rrd(
                partial,
                reader.metadata.episode_id,
                reader.frame_count,
                reader.message_count("/robot/joint_states"),
                further_frame_counts(reader),
            )
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
        os.replace(partial, target)
        saved.append(replace(result, path=target))
    if overview is not None and overview_target is not None:
        partial = overview_target.with_name(overview_target.name + ".partial")
        partial.unlink(missing_ok=True)
        try:
            write_overview_rrd(overview, overview_target, partial)
            verify_overview(partial, overview.recording_id)
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
        os.replace(partial, overview_target)
        saved.append(SavedRecording(overview_target, overview.recording_id, 0, 0, 0))
    return saved


def save_session_rrd(
    readers: list[EpisodeReader], overview: Any, blueprint: Any, target: Path
) -> SavedRecording:
    """Every episode's recording and the overview in one .rrd: each is written on its own
    into a scratch folder beside ``target``, merged with ``rerun rrd merge`` (which keeps
    the recordings apart), re-read and checked, then renamed to ``target``."""

    partial = target.with_name(target.name + ".partial")
    partial.unlink(missing_ok=True)
    try:
        parts = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as error:
        raise LogError(f"cannot save {target}: {error.strerror or error}") from None
    try:
        files = [parts / f"0-{rrd_file_name(overview.recording_id)}"]
        write_overview_rrd(overview, target, files[0])
        for k, reader in enumerate(readers, start=1):
            files.append(parts / f"{k}-{rrd_file_name(reader.metadata.episode_id)}")
            write_rrd(reader, target, files[-1], blueprint)
        merge_rrds(files, partial, target)
        result = verify_session_rrd(partial, readers, overview.recording_id)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    finally:
        shutil.rmtree(parts, ignore_errors=True)
    os.replace(partial, target)
    return replace(result, path=target)


def merge_rrds(files: list[Path], out: Path, target: Path) -> None:
    """``rerun rrd merge FILES -o OUT``: one .rrd, the recordings kept apart.

    Raises:
        LogError: the merge failed (a full disk says so).
    """
    result = subprocess.run(
        [rerun_binary(), "rrd", "merge", *map(str, files), "-o", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "RERUN_TELEMETRY_ENABLED": "false"},
        timeout=600,
    )
    if result.returncode != 0 or not out.is_file():
        detail = (result.stderr.strip().splitlines() or ["no output"])[-1]
        raise rrd_write_error(target, out, RuntimeError(f"`rerun rrd merge` failed: {detail}"))


def verify_overview(path: Path, recording_id: str) -> None:
    """The overview recording is in ``path`` with its table.

    Raises:
        LogError: it is not, or ``path`` is unreadable.
    """
    # Lazy: view.session imports this module.
    from visclab.view import session as session_view

    try:
        counts = rrd_row_counts(path, recording_id)
    except LogError:
        raise
    except Exception as error:
        raise LogError(f"the saved {path} cannot be read back by Rerun ({error})") from error
    if counts[(session_view.TABLE, "TextDocument:text")] != 1:
        raise LogError(f"the session overview in {path} has no table of episodes; nothing saved")


def verify_session_rrd(
    path: Path, readers: list[EpisodeReader], overview_id: str
) -> SavedRecording:
    """Re-open the one-file session with Rerun's reader and ``rerun rrd verify``: every
    episode's recording with all its frames and series, and the overview.

    Raises:
        LogError: a recording is missing, incomplete or the file is unreadable.
    """
    # Lazy: rerun loads only where something is drawn (not to record).
    from rerun.chunk import RrdReader

    try:
        found = sorted(r.recording_id for r in RrdReader(path).recordings())
    except Exception as error:
        raise LogError(f"the saved {path} cannot be read back by Rerun ({error})") from error
    expected = sorted([overview_id, *(r.metadata.episode_id for r in readers)])
    if found != expected:
        raise LogError(f"{path} holds recordings {found}, expected {expected}; nothing saved")
    _rrd_verify(path)
    verify_overview(path, overview_id)
    frames = joints = wrenches = 0
    for reader in readers:
        result = _check_counts(
            path,
            reader.metadata.episode_id,
            reader.frame_count,
            reader.message_count("/robot/joint_states"),
            further_frame_counts(reader),
        )
        frames, joints = frames + result.frames, joints + result.joint_rows
        wrenches += result.wrench_rows
    return SavedRecording(path, overview_id, frames, joints, wrenches, recordings=len(readers) + 1)


def show_recordings(
    logs: list[Path],
    *,
    web: bool = False,
    port: int | None = None,
    web_port: int | None = None,
    announce: Callable[[str], None] = print,
    wait: bool = True,
) -> tuple[list[str], ViewerProcess]:
    """Start a viewer (native, or web with ``web``), stream each episode to it, then
    (``wait``) keep it until its window closes or Ctrl-C / SIGTERM; the viewer is ended
    with this call either way. Returns the episode ids and the (stopped) viewer.

    Raises:
        LogError: an unreadable log, no display without ``web``, or no viewer.
    """
    # Lazy: view.session imports this module.
    from visclab.view import session as session_view

    readers = _open_viewable(logs)
    shared = session_view.shared_blueprint(readers) if len(readers) > 1 else None
    overview = session_view.build_overview(readers) if len(readers) > 1 else None
    viewer = start_viewer(web=web, port=port, web_port=web_port)
    try:
        ids = []
        for reader in readers:
            rec = vd.new_recording(reader.metadata.episode_id)
            bp = shared if shared is not None else episode_blueprint(reader)
            rec.connect_grpc(viewer.grpc_url, default_blueprint=bp)
            log_episode(rec, reader, blueprint=bp)
            rec.flush()
            rec.disconnect()
            ids.append(reader.metadata.episode_id)
        if overview is not None:  # last: the viewer shows it first
            rec = session_view.new_overview_recording(overview)
            bp = session_view.overview_blueprint(overview)
            rec.connect_grpc(viewer.grpc_url, default_blueprint=bp)
            session_view.log_overview(rec, overview)
            rec.send_blueprint(bp)
            rec.flush()
            rec.disconnect()
            ids.append(overview.recording_id)
        with _stop_signals() as stop:  # before the announcement: a SIGTERM right after it
            if web:
                announce(f"Rerun web viewer: {viewer.web_url}")
                announce(ssh_hint(viewer.web_port or 0, viewer.port))
            announce(
                f"sent {len(readers)} episode(s)"
                + (" and the session overview" if overview is not None else "")
                + " to the Rerun viewer on 127.0.0.1; "
                + ("Ctrl-C ends it" if web else "close its window or press Ctrl-C to end")
            )
            if wait:
                _wait_for(viewer, stop)
        if viewer.failed():
            raise LogError(f"the Rerun viewer failed ({viewer.stderr.last()})")
    finally:
        viewer.stop()
    return ids, viewer


@contextlib.contextmanager
def _stop_signals() -> Iterator[threading.Event]:
    """An event that SIGTERM / SIGHUP set while the block runs (main thread only; the
    previous handlers come back after it). A SIGHUP ignored under ``nohup`` stays so."""
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for signum in signals_to_take((signal.SIGTERM, signal.SIGHUP)):
            previous[signum] = signal.signal(signum, lambda *_: stop.set())
    try:
        yield stop
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _wait_for(viewer: ViewerProcess, stop: threading.Event) -> None:
    """Block until the viewer exits, ``stop`` is set or a Ctrl-C arrives."""
    try:
        while viewer.running() and not stop.is_set():
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
