"""``record_session``: run a protocol's episodes into a session folder, resumably.

The entry of the collection subpackage. Its parts: :mod:`.resume` (what a ``--resume``
run records), :mod:`.session_files` (lock, attic, disk-space reserve and checks) and
:mod:`.episode_loop` (prompt, record, update ``session.json``). The folder layout and the
statuses are in :mod:`.manifest`.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from visclab import __version__
from visclab.atomic_file import FileWriteError
from visclab.collection.backends import CameraFactory, Station
from visclab.collection.errors import CollectionError
from visclab.collection.interrupts import InterruptGuard, SessionInterrupted
from visclab.collection.labels import SampleLabel, sample_label
from visclab.collection.plan import plan_episodes
from visclab.collection.resume import check_session_id, plan_resume
from visclab.collection.session_files import (
    check_session_writable,
    release_reserve,
    session_lock,
    write_reserve,
)
from visclab.collection.session_runner import RoundDeadline, SessionRunner
from visclab.formats.protocol import Protocol, load_protocol
from visclab.formats.session_record import (
    EpisodeStatus,
    PlannedEpisode,
    RunRecord,
    SessionManifest,
)

if TYPE_CHECKING:
    from visclab.collection.live import LiveEstimateSource


__all__ = ["SessionInterrupted", "SessionOptions", "SessionResult", "record_session"]


@dataclass
class SessionResult:
    """What a (possibly partial) session run left on disk."""

    session_dir: Path
    session_id: str
    episodes: list[Path] = field(default_factory=list)
    """Recorded episode logs of the whole session, in plan order."""
    statuses: dict[str, str] = field(default_factory=dict)
    """Episode stem -> status, for every planned episode."""
    stopped_by_deadline: bool = False
    """The run stopped between repetition rounds at its ``deadline``."""

    @property
    def complete(self) -> bool:
        return all(status == "recorded" for status in self.statuses.values())

    @property
    def failed(self) -> list[str]:
        return [stem for stem, status in self.statuses.items() if status == "failed"]


@dataclass(frozen=True)
class SessionOptions:
    """How a session records: its devices, where it goes, which episodes, the live view,
    and when it stops. Every field has the simulated lab's default.

    Attributes:
        robot: ``"sim"``, ``"frankapy"`` or ``"franky:<host>"``.
        camera: ``"sim"``, ``"opencv:<index|file|url>"``, ``"realsense[:serial]"`` or a
            camera factory: the primary camera's backend; None (the default): the
            protocol's first camera's ``backend``, else ``"sim"``. Further cameras of a
            ``cameras:`` protocol name their own.
        out: the folder the session's folder goes into.
        only: record only these samples; repetitions: this many per sample.
        resume: continue the session with this id (skips recorded, redoes the rest).
        fast: simulated lab as fast as possible instead of real time.
        yes: no operator prompts (the simulated lab never prompts).
        live: stream to a Rerun viewer (True) or to a folder of ``.rrd`` files (a Path).
        stop_on_error: stop the session at the first failed episode.
        resolution: (width, height) overriding the protocol's camera resolution.
        console: where progress is printed (default: a new one).
        session_id: the new session's id (default: UTC timestamp + protocol name).
        prompt: ask the operator before and after each episode; default: on real
            hardware unless ``yes``, never in the simulated lab.
        live_estimate: with ``live``, a model that estimates each episode live (its final
            estimate goes into ``session.json``; :func:`visclab.models.live_estimate.source`
            makes one from a run folder).
        deadline: stop between repetition rounds when the next round would pass it
            (:class:`~visclab.collection.session_runner.RoundDeadline`); the rest stays
            planned.
        realtime: ``enforce`` or ``ignore`` a real-time kernel's absence (franky).
        state_rate: ``tick`` (the recorder's 100 Hz) or ``full`` (every state the robot
            sends during a motion; franky).
    """

    robot: str = "sim"
    camera: str | CameraFactory | None = None
    out: Path = Path("sessions")
    only: list[str] | None = None
    repetitions: int | None = None
    resume: str | None = None
    fast: bool = False
    yes: bool = False
    live: bool | Path = False
    stop_on_error: bool = False
    resolution: tuple[int, int] | None = None
    console: Console | None = None
    session_id: str | None = None
    prompt: bool | None = None
    live_estimate: LiveEstimateSource | None = None
    deadline: RoundDeadline | None = None
    realtime: str = "enforce"
    state_rate: str = "tick"


DEFAULT_SESSION = SessionOptions()
"""The simulated lab in real time into ``sessions/``, every planned episode."""


def record_session(
    protocol: Path | str | Protocol, options: SessionOptions = DEFAULT_SESSION
) -> SessionResult:
    """Record a protocol's episodes (or a subset) into ``options.out/<session id>/``.

    ``protocol`` is a protocol file or a loaded :class:`Protocol`; ``options`` say how
    (:class:`SessionOptions`).

    Raises:
        CollectionError: bad arguments, a protocol that changed since the session began,
            a device that cannot be reached, a write error (disk full), or a failed
            episode with ``stop_on_error``.
        FormatError: a bad protocol, or a session folder that holds another session or
            none where one is resumed.
        SessionInterrupted: Ctrl-C, SIGTERM or SIGHUP (a KeyboardInterrupt) at any
            moment of the call; an aborted episode is closed and marked first, and a log
            being closed is closed (see :mod:`.interrupts`).
    """
    with InterruptGuard() as guard:
        return _record_session(protocol, guard, options)


def _record_session(
    protocol: Path | str | Protocol, guard: InterruptGuard, options: SessionOptions
) -> SessionResult:
    """:func:`record_session` under its signal ``guard``."""
    console = options.console or Console()
    if not isinstance(protocol, Protocol):
        protocol = load_protocol(protocol)
    # Labels first: a sample whose label cannot be computed leaves no folder behind.
    labels = {s.name: sample_label(s, protocol.seed) for s in protocol.samples}
    opened = (
        _resumed_session(protocol, labels, options, console)
        if options.resume is not None
        else _new_session(protocol, labels, options, guard)
    )
    manifest, todo, station = opened.manifest, opened.todo, opened.station
    session_dir, session_id = manifest.session_dir, opened.session_id
    out, fast = Path(options.out), options.fast
    prompt = options.prompt
    prompts = (not options.yes and station.hardware) if prompt is None else prompt
    result = SessionResult(session_dir=session_dir, session_id=session_id)
    runner = SessionRunner(
        protocol,
        manifest,
        station,
        labels,
        console,
        prompts,
        options.live,
        options.stop_on_error,
        options.live_estimate,
        deadline=options.deadline,
    )
    guard.check()
    with session_lock(session_dir):
        with guard.shielded():
            write_reserve(session_dir)
        try:
            with guard.shielded():
                manifest.add_run(
                    RunRecord(
                        started=datetime.now(UTC).isoformat(timespec="seconds"),
                        robot=station.robot_name,
                        camera=station.camera_name,
                        fast=fast,
                        episodes_to_record=len(todo),
                        software_version=__version__,
                    )
                )
        except FileWriteError as error:
            raise CollectionError(f"cannot record into session {session_id}: {error}") from None
        try:
            runner.run(todo, guard)
        except KeyboardInterrupt:
            with guard.shielded():
                console.print(
                    f"interrupted: robot stopped, episode closed as aborted; continue with "
                    f"--resume {session_id} --out {out}",
                    style="yellow",
                    markup=False,
                    highlight=False,
                )
            raise
        finally:
            with guard.shielded():
                _close_run(runner, manifest, result)
    guard.check()  # a signal while the run was closed: it stopped the session all the same
    return result


@dataclass(frozen=True)
class _OpenedSession:
    """A session ready to record: its record, the episodes to do, the station to do them."""

    manifest: SessionManifest
    todo: list[PlannedEpisode]
    station: Station
    session_id: str


def _station(
    protocol: Protocol, options: SessionOptions, resolution: tuple[int, int] | None
) -> Station:
    """The robot and camera backends, built and their camera opened and closed once, so a
    bad backend or camera fails before anything is written."""
    station = Station(
        protocol, robot=options.robot, camera=options.camera, resolution=resolution,
        fast=options.fast, realtime=options.realtime, state_rate=options.state_rate,
    )  # fmt: skip
    station.check_camera()
    return station


def _resumed_session(
    protocol: Protocol, labels: dict[str, SampleLabel], options: SessionOptions, console: Console
) -> _OpenedSession:
    """``--resume``: the session's record, the episodes it still lacks, and its station."""
    assert options.resume is not None
    plan = plan_resume(
        Path(options.out),
        options.resume,
        protocol,
        only=options.only,
        repetitions=options.repetitions,
        resolution=options.resolution,
    )
    manifest = plan.manifest
    check_session_writable(manifest.session_dir, options.resume)
    station = _station(protocol, options, plan.resolution)
    station.check_plan(plan.todo, labels)
    for stem in plan.kept:
        console.print(
            f"{stem}: its log is complete and closed; kept as recorded",
            markup=False,
            highlight=False,
        )
    for stem in plan.missing:
        console.print(
            f"{stem}: recorded, but its log {manifest.episode_path(stem)} is missing; "
            "recording it again",
            style="yellow",
            markup=False,
            highlight=False,
        )
    return _OpenedSession(manifest, plan.todo, station, options.resume)


def _new_session(
    protocol: Protocol,
    labels: dict[str, SampleLabel],
    options: SessionOptions,
    guard: InterruptGuard,
) -> _OpenedSession:
    """A new session folder and its record, written only once everything checked out."""
    session_id = options.session_id or f"{datetime.now(UTC):%Y%m%dT%H%M%SZ}-{protocol.name}"
    check_session_id(session_id, "--session-id")
    todo = plan_episodes(protocol, only=options.only, repetitions=options.repetitions)
    # Built and its camera opened before the folder: a bad backend writes nothing.
    station = _station(protocol, options, options.resolution)
    station.check_plan(todo, labels)
    out = Path(options.out)
    check_session_writable(out, session_id)
    with guard.shielded():
        manifest = SessionManifest.create(
            out / session_id,
            session_id,
            protocol,
            todo,
            robot=options.robot,
            camera=station.camera_name,
            resolution=station.resolution,
            software_version=__version__,
        )
    return _OpenedSession(manifest, todo, station, session_id)


def _close_run(runner: SessionRunner, manifest: SessionManifest, result: SessionResult) -> None:
    """The session table, the run's end in ``session.json``, the reserve freed."""
    runner.display.close()
    runner.display.summary(manifest.session_id, manifest.entries)
    run = manifest.record.runs[-1]
    run.finished = datetime.now(UTC).isoformat(timespec="seconds")
    run.statuses = {EpisodeStatus(k): v for k, v in manifest.counts().items()}
    with contextlib.suppress(FileWriteError):
        manifest.save()
    release_reserve(manifest.session_dir)
    result.statuses = {e.stem: e.status.value for e in manifest.entries}
    result.stopped_by_deadline = runner.stopped_by_deadline
    result.episodes = [
        manifest.episode_path(e.stem)
        for e in manifest.entries
        if e.status == EpisodeStatus.RECORDED
    ]
