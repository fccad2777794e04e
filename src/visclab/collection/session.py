"""``record_session``: run a protocol's episodes into a session folder, resumably.

See :mod:`visclab.collection.manifest` for the folder layout and the statuses. Rules:

* session.json is rewritten (atomically) after every status change;
* a log is never overwritten: before an episode is redone, the previous attempt's file
  (a failed, aborted or discarded log, or a ``.partial`` left by a killed process) is
  moved to ``episodes/attic/``;
* Ctrl-C (or SIGTERM, or SIGHUP when the terminal closes) stops the robot, closes the
  log with an ``aborted`` event, marks the episode aborted and raises
  :class:`SessionInterrupted` (the CLI exits 128 + the signal: 130 for Ctrl-C, 143 for
  SIGTERM); ``--resume`` redoes it;
* a robot or camera fault fails the episode (with its reason) and the session goes on,
  unless ``stop_on_error``; a write error (full disk) stops the session at once.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from types import FrameType
from typing import Any

from rich.console import Console

from visclab.collection.backends import CameraFactory, Station
from visclab.collection.episode import CTRL_C
from visclab.collection.errors import CollectionError
from visclab.collection.labels import SampleLabel, sample_label
from visclab.collection.manifest import ATTIC_DIR, EPISODES_DIR, TO_RECORD, SessionManifest
from visclab.collection.plan import PlannedEpisode, plan_episodes
from visclab.collection.protocol import Protocol, load_protocol

SESSION_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
LOCK_NAME = ".lock"


@dataclass
class SessionResult:
    """What a (possibly partial) session run left on disk."""

    session_dir: Path
    session_id: str
    episodes: list[Path] = field(default_factory=list)
    """Recorded episode logs of the whole session, in plan order."""
    statuses: dict[str, str] = field(default_factory=dict)
    """Episode stem -> status, for every planned episode."""

    @property
    def complete(self) -> bool:
        return all(status == "recorded" for status in self.statuses.values())

    @property
    def failed(self) -> list[str]:
        return [stem for stem, status in self.statuses.items() if status == "failed"]


# -- helpers ---------------------------------------------------------------------------------


class SessionInterrupted(KeyboardInterrupt):
    """The session was stopped by a signal; ``exit_code`` is the shell's 128 + signal."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(signal.Signals(signum).name)
        self.exit_code = 128 + int(signum)


_STOP_SIGNALS: dict[int, str] = {
    signal.SIGINT: CTRL_C,
    signal.SIGTERM: "stopped by SIGTERM (the process was asked to terminate)",
}
if hasattr(signal, "SIGHUP"):
    _STOP_SIGNALS[signal.SIGHUP] = "stopped by SIGHUP (the terminal was closed)"


class _InterruptGuard:
    """First Ctrl-C (or SIGTERM, or SIGHUP) during an episode asks it to stop at the next
    tick (clean close); one anywhere else — or a second one — stops the session at once."""

    def __init__(self) -> None:
        self.in_episode = False
        self.requested: str | None = None
        self.signum = int(signal.SIGINT)
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.signum = signum
        if self.in_episode and self.requested is None:
            self.requested = _STOP_SIGNALS[signum]
            return
        raise SessionInterrupted(signum)

    def __enter__(self) -> _InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            for signum in _STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)

    @contextlib.contextmanager
    def episode(self) -> Iterator[None]:
        self.in_episode, self.requested = True, None
        try:
            yield
        finally:
            self.in_episode = False


@contextlib.contextmanager
def _session_lock(session_dir: Path) -> Iterator[None]:
    """Refuse two recorders on one session; a lock left by a killed process is taken over."""
    lock = session_dir / LOCK_NAME
    if lock.exists():
        try:
            pid = int(lock.read_text().strip() or "0")
        except (OSError, ValueError):
            pid = 0
        alive = False
        if pid > 0 and pid != os.getpid():
            try:
                os.kill(pid, 0)
                alive = True
            except ProcessLookupError:
                alive = False
            except PermissionError:
                alive = True
        if alive:
            raise CollectionError(
                f"session {session_dir.name} is being recorded by process {pid}; wait for it "
                f"or stop it (if it is gone, delete {lock})"
            )
    lock.write_text(str(os.getpid()))
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()


def _describe(label: SampleLabel, planned: PlannedEpisode, protocol: Protocol) -> str:
    sample = protocol.sample(planned.sample)
    what = label.fluid_class.replace("_", " ")
    if sample.concentration_percent is not None:
        what += f" {sample.concentration_percent:g} {sample.basis} %"
    return f"{what}, {label.viscosity_cp:.4g} cP, rep {planned.repetition}"


def _move_to_attic(manifest: SessionManifest, stem: str) -> None:
    """Move the files of an earlier attempt out of the way (never overwrite, never delete)."""
    from visclab.logging import partial_path

    final = manifest.episode_path(stem)
    entry = manifest.entry(stem)
    leftovers = [p for p in (final, partial_path(final)) if p.exists()]
    if not leftovers and entry["status"] == "pending":
        return
    attic = manifest.session_dir / EPISODES_DIR / ATTIC_DIR
    attic.mkdir(parents=True, exist_ok=True)
    attempt = len(entry["attempts"]) + 1
    status = entry["status"] if entry["status"] != "pending" else "interrupted"
    moved: Path | None = None
    for path in leftovers:
        target = attic / f"{stem}.attempt{attempt}-{status}{path.name[len(stem):]}"
        n = 1
        while target.exists():
            target = attic / f"{stem}.attempt{attempt}-{status}.{n}{path.name[len(stem):]}"
            n += 1
        shutil.move(str(path), str(target))
        moved = moved or target
    if entry["status"] == "pending" and leftovers:
        entry["reason"] = "the recording process was killed before the log was closed"
    manifest.archive_attempt(stem, moved)


MIN_FREE_BYTES = 10 * 1024 * 1024


def _check_free_space(manifest: SessionManifest) -> None:
    """Refuse to start an episode that will not fit (1.5 × the largest one so far + 10 MiB):
    better a clear stop between episodes than a failed one."""
    largest = max(
        (int((e.get("summary") or {}).get("file_bytes") or 0) for e in manifest.entries),
        default=0,
    )
    needed = int(1.5 * largest) + MIN_FREE_BYTES
    free = shutil.disk_usage(manifest.session_dir).free
    if free < needed:
        raise CollectionError(
            f"only {free / 1e6:.0f} MB free on the disk of {manifest.session_dir}; an episode "
            f"needs about {needed / 1e6:.0f} MB: free space, then continue with --resume "
            f"{manifest.session_id}"
        )


def _compact_summary(path: Path) -> dict[str, Any] | None:
    from visclab.logging import inspect_log

    try:
        summary = inspect_log(path)
    except Exception as error:  # the summary is informative; the log itself is on disk
        return {"error": str(error)}
    events = {e.name: round(summary.event_time_s(e), 4) for e in summary.events}
    return {
        "frames": summary.frames,
        "fps": round(summary.fps, 3),
        "dropped_frames": summary.dropped_frames,
        "dropped_frame_events": summary.dropped_frame_events,
        "duration_s": round(summary.duration_s, 3),
        "state_samples": summary.state_samples,
        "state_rate_hz": round(summary.state_rate_hz, 2),
        "file_bytes": summary.file_bytes,
        "truncated": summary.truncated,
        "log_status": summary.status,
        "event_times_s": events,
        "warnings": summary.warnings,
    }


def _metadata(
    protocol: Protocol,
    session_id: str,
    planned: PlannedEpisode,
    label: SampleLabel,
    station: Station,
    clock_description: str,
    sim_config: Any,
) -> Any:
    from visclab import __version__
    from visclab.logging.schema import EpisodeMetadata

    sample = protocol.sample(planned.sample)
    extra = {
        "camera_fps": f"{protocol.camera.fps:g}",
        "resolution": f"{station.resolution[0]}x{station.resolution[1]}",
        "jpeg_quality": str(protocol.camera.jpeg_quality),
        "grasp_force_n": f"{protocol.motion.grasp_force_n:g}",
        "push_displacement_m": ",".join(f"{v:g}" for v in protocol.motion.push_displacement_m),
        "push_duration_s": f"{protocol.motion.push_duration_s:g}",
        "fill_ml": f"{sample.fill_ml:g}",
    }
    if sim_config is not None:
        extra["sim_seed"] = str(sim_config.seed)
    if sample.notes:
        extra["notes"] = sample.notes
    return EpisodeMetadata(
        episode_id=f"{session_id}/{planned.stem}",
        session_id=session_id,
        sample=planned.sample,
        repetition=planned.repetition,
        fluid_class=label.fluid_class,
        viscosity_cp=label.viscosity_cp,
        viscosity_provenance=label.provenance,
        density_kg_m3=label.density_kg_m3,
        concentration_percent=sample.concentration_percent,
        concentration_basis=sample.basis,
        temperature_c=sample.temperature_c,
        protocol_name=protocol.name,
        protocol_sha256=protocol.sha256,
        robot_backend=station.robot_name,
        camera_backend=station.camera_name,
        software_version=__version__,
        clock=clock_description,
        camera_fps=float(protocol.camera.fps),
        extra=extra,
    )


# -- the entry -------------------------------------------------------------------------------


def record_session(
    protocol: Path | str | Protocol,
    *,
    robot: str = "sim",
    camera: str | CameraFactory = "sim",
    out: Path = Path("sessions"),
    only: list[str] | None = None,
    repetitions: int | None = None,
    resume: str | None = None,
    fast: bool = False,
    yes: bool = False,
    live: bool | Path = False,
    stop_on_error: bool = False,
    resolution: tuple[int, int] | None = None,
    console: Console | None = None,
    session_id: str | None = None,
    prompt: bool | None = None,
) -> SessionResult:
    """Record a protocol's episodes (or a subset) into ``out/<session id>/``.

    Args:
        protocol: a protocol file or a loaded :class:`Protocol`.
        robot: ``"sim"`` or ``"frankapy"``.
        camera: ``"sim"``, ``"opencv:<index|file|url>"`` or a camera factory.
        only: record only these samples; repetitions: this many per sample.
        resume: continue the session with this id (skips recorded, redoes the rest).
        fast: simulated lab as fast as possible instead of real time.
        yes: no operator prompts (the simulated lab never prompts).
        live: stream to a Rerun viewer (True) or to an ``.rrd`` file (a Path).
        stop_on_error: stop the session at the first failed episode.
        resolution: (width, height) overriding the protocol's camera resolution.
        session_id: the new session's id (default: UTC timestamp + protocol name).
        prompt: ask the operator before and after each episode; default: on real
            hardware unless ``yes``, never in the simulated lab.

    Raises:
        CollectionError: bad arguments, a protocol that changed since the session began,
            a device that cannot be reached, a write error (disk full), or a failed
            episode with ``stop_on_error``.
        SessionInterrupted: Ctrl-C, SIGTERM or SIGHUP (a KeyboardInterrupt); the aborted
            episode is closed and marked first.
    """
    from visclab import __version__

    console = console or Console()
    if not isinstance(protocol, Protocol):
        protocol = load_protocol(protocol)
    out = Path(out)
    if resume is not None:
        session_dir = out / resume
        manifest = SessionManifest.load(session_dir)
        stored = manifest.stored_protocol()
        if stored.sha256 != protocol.sha256:
            raise CollectionError(
                f"the protocol given differs from the one session {resume} was started with "
                f"(sha256 {protocol.sha256[:12]}… vs {stored.sha256[:12]}…); resume with "
                f"{session_dir / manifest.data['protocol']['file']} or start a new session"
            )
        if repetitions is not None:
            asked = {p.stem for p in plan_episodes(protocol, only=only, repetitions=repetitions)}
            planned_stems = {e["stem"] for e in manifest.entries}
            if not asked <= planned_stems or (
                not only and asked != planned_stems
            ):
                raise CollectionError(
                    f"--repetitions {repetitions} does not match the plan of session {resume} "
                    f"({len(planned_stems)} episodes); a resumed session keeps its plan: "
                    "resume without --repetitions, or start a new session"
                )
        stored_resolution = tuple(manifest.data["resolution"])
        if resolution is not None and tuple(resolution) != stored_resolution:
            raise CollectionError(
                f"session {resume} records at {stored_resolution[0]}x{stored_resolution[1]}; "
                f"resume without --resolution or with --resolution "
                f"{stored_resolution[0]}x{stored_resolution[1]}"
            )
        resolution = (int(stored_resolution[0]), int(stored_resolution[1]))
        if only:
            plan_episodes(protocol, only=only)  # validates the sample names
        todo = [
            p
            for p, e in zip(manifest.planned(), manifest.entries, strict=True)
            if e["status"] in TO_RECORD and (not only or p.sample in only)
        ]
        session_id = resume
    else:
        session_id = session_id or (
            f"{datetime.now(UTC):%Y%m%dT%H%M%SZ}-{protocol.name}"
        )
        if not SESSION_ID_PATTERN.match(session_id):
            raise CollectionError(
                f"session id {session_id!r} must be letters, digits, '_', '-' or '.'"
            )
        plan = plan_episodes(protocol, only=only, repetitions=repetitions)
        # Built before the folder: a bad backend combination writes nothing.
        station = Station(protocol, robot=robot, camera=camera, resolution=resolution, fast=fast)
        session_dir = out / session_id
        manifest = SessionManifest.create(
            session_dir,
            session_id,
            protocol,
            plan,
            robot=robot,
            camera=station.camera_name,
            resolution=station.resolution,
            software_version=__version__,
        )
        todo = plan

    if resume is not None:
        station = Station(protocol, robot=robot, camera=camera, resolution=resolution, fast=fast)
    labels = {s.name: sample_label(s, protocol.seed) for s in protocol.samples}
    prompts = (not yes and station.hardware) if prompt is None else prompt
    result = SessionResult(session_dir=session_dir, session_id=session_id)
    runner = _SessionRunner(
        protocol, manifest, station, labels, console, prompts, live, stop_on_error
    )
    with _session_lock(session_dir):
        manifest.add_run(
            {
                "started": datetime.now(UTC).isoformat(timespec="seconds"),
                "robot": station.robot_name,
                "camera": station.camera_name,
                "fast": fast,
                "episodes_to_record": len(todo),
                "software_version": __version__,
            }
        )
        try:
            runner.run(todo)
        except KeyboardInterrupt:
            console.print(
                f"interrupted: robot stopped, episode closed as aborted; continue with "
                f"--resume {session_id} --out {out}",
                style="yellow", markup=False, highlight=False,
            )
            raise
        finally:
            runner.display.close()
            runner.display.summary(session_id, manifest.entries)
            manifest.data["runs"][-1].update(
                finished=datetime.now(UTC).isoformat(timespec="seconds"),
                statuses=manifest.counts(),
            )
            with contextlib.suppress(OSError):
                manifest.save()
            result.statuses = {e["stem"]: e["status"] for e in manifest.entries}
            result.episodes = [
                manifest.episode_path(e["stem"])
                for e in manifest.entries
                if e["status"] == "recorded"
            ]
    return result


class _SessionRunner:
    """The episode loop of one :func:`record_session` call."""

    def __init__(
        self,
        protocol: Protocol,
        manifest: SessionManifest,
        station: Station,
        labels: dict[str, SampleLabel],
        console: Console,
        prompts: bool,
        live: bool | Path,
        stop_on_error: bool,
    ) -> None:
        from visclab.collection.display import SessionDisplay

        self.protocol = protocol
        self.manifest = manifest
        self.station = station
        self.labels = labels
        self.console = console
        self.prompts = prompts
        self.live_target = live
        self.stop_on_error = stop_on_error
        self.display = SessionDisplay(console, 0)

    def _warn(self, message: str) -> None:
        self.console.print(message, style="yellow", markup=False, highlight=False)

    def run(self, todo: list[PlannedEpisode]) -> None:
        from visclab.collection.live import LiveView

        self.display.total = len(todo)
        live = None
        if self.live_target:
            live = LiveView(self.live_target, warn=self._warn)
            live.start()
        queue = list(todo)
        number = 0
        try:
            with _InterruptGuard() as guard, self.station:
                while queue:
                    planned = queue.pop(0)
                    label = self.labels[planned.sample]
                    description = _describe(label, planned, self.protocol)
                    self.station.prepare()
                    if self.prompts:
                        answer = _confirm(self.console, planned.stem, description)
                        if answer == "quit":
                            break
                        if answer == "skip":
                            continue
                    number += 1
                    if live is not None:
                        live.episode(planned.stem)
                    outcome = self._record(planned, label, description, number, guard, live)
                    if outcome == "discard":
                        queue.insert(0, planned)
                        self.display.total += 1
                    elif outcome == "quit":
                        break
        finally:
            if live is not None:
                live.close()

    def _record(
        self,
        planned: PlannedEpisode,
        label: SampleLabel,
        description: str,
        number: int,
        guard: _InterruptGuard,
        live: Any,
    ) -> str:
        from visclab.collection.episode import (
            EpisodeRecorder,
            _Interrupted,
            record_episode,
        )
        from visclab.collection.sink import EpisodeSink
        from visclab.logging import EpisodeWriter, LogError

        stem, manifest = planned.stem, self.manifest
        _check_free_space(manifest)
        _move_to_attic(manifest, stem)
        manifest.set_status(stem, "pending", reason=None, summary=None)
        path = manifest.episode_path(stem)
        self.display.start_episode(number, stem, description)
        sample_loaded = "operator confirmed" if self.prompts else (
            "automatic (simulated lab)" if not self.station.hardware else "operator (--yes)"
        )
        with self.station.episode(planned, label) as rig:
            metadata = _metadata(
                self.protocol, manifest.session_id, planned, label, self.station,
                rig.clock.description, rig.sim_config,
            )
            try:
                writer = EpisodeWriter(
                    path,
                    metadata,
                    protocol_yaml=self.protocol.yaml_text,
                    clock=None if rig.is_virtual else rig.clock.now_ns,
                )
            except LogError as error:
                self.display.close()
                raise CollectionError(f"cannot start {stem}: {error}") from None
            sink = EpisodeSink(
                writer,
                jpeg_quality=self.protocol.camera.jpeg_quality,
                drop_when_full=not rig.is_virtual,
            )
            recorder = EpisodeRecorder(
                self.protocol,
                rig.robot,
                rig.camera,
                rig.clock,
                sink,
                observer=self.display,
                abort_requested=lambda: guard.requested,
                live=live,
                sample_loaded_detail=sample_loaded,
            )
            try:
                with guard.episode():
                    outcome = record_episode(recorder)
            except _Interrupted as interrupted:
                outcome = interrupted.outcome
                self._finish(stem, outcome)
                raise SessionInterrupted(guard.signum) from None
        self._finish(stem, outcome)
        if outcome.bug is not None:
            raise outcome.bug
        if outcome.fatal is not None:
            what = (
                "free disk space or fix the folder's permissions"
                if isinstance(outcome.fatal, OSError)
                else "this looks like a bug in visclab: please report it"
            )
            raise CollectionError(
                f"stopped: {stem} could not be written ({outcome.fatal}); {what}, then "
                f"continue with --resume {manifest.session_id} (episodes recorded before "
                "are intact)"
            )
        if outcome.status == "failed" and self.stop_on_error:
            raise CollectionError(
                f"stopped on error (--stop-on-error): {stem} failed: {outcome.reason}; "
                f"continue with --resume {manifest.session_id}"
            )
        if outcome.status == "recorded" and self.prompts:
            answer = _review(self.console, stem)
            if answer == "discard":
                manifest.set_status(stem, "discarded", reason="discarded by the operator",
                                    summary=manifest.entry(stem)["summary"])
                return "discard"
            if answer == "quit":
                return "quit"
        return "next"

    def _finish(self, stem: str, outcome: Any) -> None:
        self.display.end_episode(stem, outcome)
        summary = _compact_summary(outcome.path) if outcome.path is not None else None
        try:
            self.manifest.set_status(stem, outcome.status, reason=outcome.reason,
                                     summary=summary)
        except OSError as error:  # e.g. the disk is full: say so, keep the log files
            self._warn(f"warning: could not update session.json ({error})")


def _confirm(console: Console, stem: str, description: str) -> str:
    from visclab.collection.operator import confirm_sample

    return confirm_sample(console, stem, description)


def _review(console: Console, stem: str) -> str:
    from visclab.collection.operator import review_episode

    return review_episode(console, stem)
