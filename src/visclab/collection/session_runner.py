"""The episode loop of a session: prompt, record, update ``session.json``, go on or stop.

Rules:

* a log is never overwritten: before an episode is (re)done, the previous attempt's
  files go to the attic (:func:`~visclab.collection.session_files.move_to_attic`);
* Ctrl-C (or SIGTERM, or SIGHUP when the terminal closes) at any moment stops the
  session: an episode running is stopped at its next tick (robot stopped, log closed
  with an ``aborted`` event, episode marked aborted); a log being closed is closed first;
  no episode starts after it; :class:`SessionInterrupted` is raised (the CLI exits 128 +
  the signal). Which signal does what where: :mod:`.interrupts`;
* a robot or camera fault fails the episode (with its reason) and the session goes on,
  unless ``stop_on_error``; a write error (a full disk) fails the episode and stops the
  session with one message that says so.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console

from visclab import __version__
from visclab.atomic_file import FileWriteError, is_disk_full
from visclab.collection.backends import Station
from visclab.collection.display import SessionDisplay
from visclab.collection.episode import (
    EpisodeInterrupted,
    EpisodeOutcome,
    EpisodeRecorder,
    record_episode,
)
from visclab.collection.errors import CollectionError
from visclab.collection.interrupts import DEFERRED, InterruptGuard, SessionInterrupted
from visclab.collection.labels import SampleLabel
from visclab.collection.live import LiveView, protocol_ranges
from visclab.collection.operator import confirm_sample, review_episode
from visclab.collection.session_files import check_free_space, log_summary, move_to_attic
from visclab.collection.session_qa import stored_reports_of_sample
from visclab.collection.sink import EpisodeSink
from visclab.episode_log import EpisodeWriter, LogError
from visclab.formats.log_schema import EpisodeMetadata
from visclab.formats.protocol import Protocol
from visclab.formats.session_record import EpisodeStatus, PlannedEpisode, SessionManifest
from visclab.qa.run import qa_at_close

if TYPE_CHECKING:
    from visclab.collection.live import LiveEstimateSource


def describe(label: SampleLabel, planned: PlannedEpisode, protocol: Protocol) -> str:
    """One line for the operator: fluid, concentration, viscosity, repetition."""
    sample = protocol.sample(planned.sample)
    what = label.fluid_class.replace("_", " ")
    if sample.concentration_percent is not None:
        what += f" {sample.concentration_percent:g} {sample.basis} %"
    return f"{what}, {label.viscosity_cp:.4g} cP, rep {planned.repetition}"


def episode_metadata(
    protocol: Protocol,
    session_id: str,
    planned: PlannedEpisode,
    label: SampleLabel,
    station: Station,
    clock_description: str,
    sim_config: Any,
) -> Any:
    """The ``visclab.episode`` metadata record of one episode."""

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
    for camera in protocol.further_cameras:
        extra[f"camera.{camera.name}.backend"] = station.camera_backends.get(camera.name, "")
        extra[f"camera.{camera.name}.fps"] = f"{camera.fps:g}"
        width, height = station.camera_resolutions[camera.name]
        extra[f"camera.{camera.name}.resolution"] = f"{width}x{height}"
    for camera in protocol.cameras or ():
        if camera.depth is not None:
            depth = camera.depth
            extra[f"camera.{camera.name}.depth"] = f"{depth.width_px}x{depth.height_px}"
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
        cameras=",".join(c.name for c in protocol.cameras or [protocol.camera]),
        extra=extra,
    )


def expected_duration_s(protocol: Protocol) -> float:
    """Roughly how long an episode lasts (the live plots' time axes)."""
    m = protocol.motion
    duration = m.pre_roll_s + 2 * 0.5 + m.push_duration_s + m.settle_s
    if m.return_to_start:
        duration += m.return_duration_s
    return duration


def write_failure_message(stem: str, session_id: str, error: BaseException) -> str:
    """The one line that stops a session after ``stem`` could not be written."""
    resume = f"then continue with --resume {session_id} (episodes recorded before are intact)"
    if is_disk_full(error):
        return (
            f"stopped: disk full while writing {stem} ({error}); {stem} is marked failed and "
            f"its partial log kept; free disk space, {resume}"
        )
    return (
        f"stopped: {stem} could not be written ({error}); fix the disk or the folder's "
        f"permissions, {resume}"
    )


@dataclass(frozen=True)
class RoundDeadline:
    """When a session stops between repetition rounds: before a round that would end
    after ``at_s`` (a ``time.monotonic()`` value) at the pace of the episodes recorded so
    far, once ``min_repetitions`` rounds are behind it. The episodes left stay planned,
    so a resume records them."""

    at_s: float
    min_repetitions: int

    def stops_before(
        self, repetition: int, round_episodes: int, recorded: int, elapsed_s: float
    ) -> bool:
        """Whether a round ``repetition`` of ``round_episodes`` episodes should not start,
        ``recorded`` episodes having taken ``elapsed_s``."""
        if repetition < self.min_repetitions or recorded == 0:
            return False
        pace_s = elapsed_s / recorded
        return time.monotonic() + pace_s * round_episodes > self.at_s


def starts_a_round(todo: list[PlannedEpisode], queue: list[PlannedEpisode]) -> bool:
    """Whether the head of ``queue`` (what is left of ``todo``, in order) begins a
    repetition round: what is left is exactly ``todo``'s episodes of that repetition and
    later ones. An interleaved plan has a round boundary at every change of repetition; a
    blocked one (sample by sample) none after its start, so a deadline never leaves a
    sample with fewer repetitions than another."""
    if not queue:
        return False
    repetition = queue[0].repetition
    return {p.stem for p in queue} == {p.stem for p in todo if p.repetition >= repetition}


class SessionRunner:
    """The episode loop of one :func:`~visclab.collection.session.record_session` call."""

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
        live_estimate: LiveEstimateSource | None = None,
        deadline: RoundDeadline | None = None,
    ) -> None:
        self.protocol = protocol
        self.manifest = manifest
        self.station = station
        self.labels = labels
        self.console = console
        self.prompts = prompts
        self.live_target = live
        self.live_estimate = live_estimate
        self.stop_on_error = stop_on_error
        self.deadline = deadline
        self.stopped_by_deadline = False
        self.display = SessionDisplay(console, 0)

    def _warn(self, message: str) -> None:
        self.console.print(message, style="yellow", markup=False, highlight=False)

    def _info(self, message: str) -> None:
        self.console.print(message, markup=False, highlight=False, soft_wrap=True)

    def run(self, todo: list[PlannedEpisode], guard: InterruptGuard) -> None:
        """Record ``todo`` in order; ``guard`` (installed by the caller) stops the loop."""
        self.display.total = len(todo)
        live = None
        if self.live_target:
            live = LiveView(
                self.live_target, warn=self._warn, info=self._info, estimate=self.live_estimate
            )
            live.start()
        queue = list(todo)
        number = 0
        began = time.monotonic()
        recorded = 0
        try:
            with self.station:
                try:
                    while queue:
                        guard.check()
                        if self._past_deadline(todo, queue, recorded, time.monotonic() - began):
                            break
                        planned = queue.pop(0)
                        label = self.labels[planned.sample]
                        description = describe(label, planned, self.protocol)
                        self.station.prepare()
                        if self.prompts:
                            answer = _confirm(self.console, planned.stem, description)
                            if answer == "quit":
                                break
                            if answer == "skip":
                                continue
                        number += 1
                        outcome = self._record(planned, label, description, number, guard, live)
                        recorded += outcome != "discard"
                        if outcome == "discard":
                            queue.insert(0, planned)
                            self.display.total += 1
                        elif outcome == "quit":
                            break
                    guard.check()
                except KeyboardInterrupt:  # between episodes the arm may be moving
                    with guard.shielded():
                        self.station.stop_robot()
                    raise
        finally:
            if live is not None:
                with guard.shielded():
                    live.close()

    def _past_deadline(
        self,
        todo: list[PlannedEpisode],
        queue: list[PlannedEpisode],
        recorded: int,
        elapsed_s: float,
    ) -> bool:
        """Whether the round at the head of ``queue`` should not start (the deadline)."""
        if self.deadline is None or not starts_a_round(todo, queue):
            return False
        repetition = queue[0].repetition
        round_episodes = sum(1 for p in queue if p.repetition == repetition)
        if not self.deadline.stops_before(repetition, round_episodes, recorded, elapsed_s):
            return False
        self.stopped_by_deadline = True
        self._info(
            f"time budget reached: stopping before repetition {repetition + 1}; "
            f"{len(queue)} episodes stay planned (a resume records them)"
        )
        return True

    def _record(
        self,
        planned: PlannedEpisode,
        label: SampleLabel,
        description: str,
        number: int,
        guard: InterruptGuard,
        live: Any,
    ) -> str:
        stem, manifest = planned.stem, self.manifest
        with guard.shielded():  # each step below is short; a signal waits for its end
            check_free_space(manifest)
            move_to_attic(manifest, stem)
            manifest.set_status(stem, EpisodeStatus.PENDING, reason=None, summary=None)
            guard.check()  # a signal in the steps above: the episode stays pending
            outcome, interrupted = self._record_log(
                planned, label, description, number, guard, live
            )
        if interrupted:
            raise SessionInterrupted(guard.signum)
        guard.check()  # a signal while the log was closed: it is recorded, stop now
        if outcome.bug is not None:
            raise outcome.bug
        if outcome.fatal is not None:
            raise CollectionError(write_failure_message(stem, manifest.session_id, outcome.fatal))
        if outcome.status == "failed" and self.stop_on_error:
            raise CollectionError(
                f"stopped on error (--stop-on-error): {stem} failed: {outcome.reason}; "
                f"continue with --resume {manifest.session_id}"
            )
        if outcome.status == "recorded" and self.prompts:
            summary = manifest.entry(stem).summary
            answer = _review(self.console, stem, summary.qa if summary is not None else None)
            if answer == "discard":
                manifest.set_status(
                    stem,
                    EpisodeStatus.DISCARDED,
                    reason="discarded by the operator",
                    summary=manifest.entry(stem).summary,
                )
                return "discard"
            if answer == "quit":
                return "quit"
        return "next"

    def _record_log(
        self,
        planned: PlannedEpisode,
        label: SampleLabel,
        description: str,
        number: int,
        guard: InterruptGuard,
        live: Any,
    ) -> tuple[EpisodeOutcome, bool]:
        """Record one episode's log and mark it in ``session.json``: (its outcome,
        whether a signal interrupted it). Runs shielded but for the episode itself."""

        stem, manifest = planned.stem, self.manifest
        path = manifest.episode_path(stem)
        self.display.start_episode(number, stem, description)
        sample_loaded = (
            "operator confirmed"
            if self.prompts
            else ("automatic (simulated lab)" if not self.station.hardware else "operator (--yes)")
        )
        interrupted = False
        with self.station.episode(planned, label) as rig:
            metadata = episode_metadata(
                self.protocol,
                manifest.session_id,
                planned,
                label,
                self.station,
                rig.clock.description,
                rig.sim_config,
            )
            if live is not None:
                live.episode(
                    metadata,
                    description,
                    expected_duration_s(self.protocol),
                    protocol_ranges(self.protocol.motion),
                    camera=rig.camera,
                    further_cameras=rig.further_cameras,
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
                raise CollectionError(
                    write_failure_message(stem, manifest.session_id, error)
                ) from None
            sink = EpisodeSink(
                writer,
                jpeg_quality=self.protocol.camera.jpeg_quality,
                drop_when_full=not rig.is_virtual,
                tap=live.log_tap(path, metadata) if live is not None else None,
                camera_jpeg_quality={c.name: c.jpeg_quality for c in self.protocol.further_cameras},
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
                before_finish=session_qa_hook(manifest),
                further_cameras=rig.further_cameras,
            )
            try:
                with guard.section(DEFERRED):
                    outcome = record_episode(recorder, shield=guard.shielded)
            except EpisodeInterrupted as interrupt:
                outcome, interrupted = interrupt.outcome, True
        self._finish(stem, outcome, None if interrupted else live, metadata.episode_id)
        return outcome, interrupted

    def _finish(
        self, stem: str, outcome: EpisodeOutcome, live: Any = None, episode_id: str = ""
    ) -> None:
        self.display.end_episode(stem, outcome)
        entry = self.manifest.entry(stem)
        entry.live_estimate = None
        final = live.final_estimate(episode_id) if live is not None else None
        if final is not None:
            entry.live_estimate = final
            self.console.print(
                f"{stem}: live estimate {final.short()}", markup=False, highlight=False
            )
        summary = log_summary(outcome.path) if outcome.path is not None else None
        reason = outcome.reason
        if outcome.fatal is not None and is_disk_full(outcome.fatal):
            reason = f"disk full: {reason}"
        try:
            self.manifest.set_status(
                stem, EpisodeStatus(outcome.status), reason=reason, summary=summary
            )
        except FileWriteError as error:  # even the reserve was not enough: say so
            self._warn(f"warning: could not update session.json ({error})")


def session_qa_hook(manifest: SessionManifest) -> Any:
    """QA at close, the outliers judged against the session's earlier episodes."""

    return qa_at_close(lambda sample: stored_reports_of_sample(manifest, sample))


def _confirm(console: Console, stem: str, description: str) -> str:
    return confirm_sample(console, stem, description)


def _review(console: Console, stem: str, qa: str | None = None) -> str:
    return review_episode(console, stem, qa)
