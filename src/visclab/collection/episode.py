"""Record one episode: a tick-driven loop at the state rate that runs the phases.

Every tick (100 Hz on the episode clock) reads the robot state, hands it and every new
camera frame to the sink (the writer thread), checks the camera and the writer, and then
waits for the next tick on the clock — which, in the simulated lab, is what advances the
simulation. The phases run as plain sequential code on top of that tick:

    record_start → pre-roll → sample_loaded → grasp → grasp_closed → push_start →
    (the measured hand leaves its rest) push_onset →
    (push end detected from measured hand speed) push_end → settle → settle_end →
    open gripper → released → return → record_end

Every boundary is an event in the log. A fault becomes a ``fault`` event and the episode
fails with its reason; Ctrl-C becomes an ``aborted`` event. In every case the robot is
stopped and the log is closed readable: nothing recorded before the fault is lost.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from typing import Protocol as TypingProtocol

from visclab.collection.camera import Camera, CapturedFrame, camera_pose_of
from visclab.collection.clock import Clock
from visclab.collection.interrupts import CTRL_C
from visclab.collection.push_end import PushEndDetector, PushOnsetDetector
from visclab.collection.robot import Robot, RobotError
from visclab.collection.sink import EpisodeSink, camera_detail
from visclab.formats.log_schema import (
    EVENT_ABORTED,
    EVENT_FAULT,
    EVENT_GRASP_CLOSED,
    EVENT_PUSH_END,
    EVENT_PUSH_ONSET,
    EVENT_PUSH_START,
    EVENT_RECORD_END,
    EVENT_RECORD_START,
    EVENT_RELEASED,
    EVENT_SAMPLE_LOADED,
    EVENT_SETTLE_END,
    EVENT_STATE_DROPPED,
    EpisodeEvent,
    RobotStateSample,
)
from visclab.formats.protocol import MIN_SETTLE_FRAMES
from visclab.formats.protocol import Protocol as ExperimentProtocol

STATE_RATE_HZ = 100.0
SKILL_POLL_EVERY_TICKS = 5
"""On hardware, ``is_motion_done`` is a service call: poll it at 20 Hz, state at 100 Hz."""
RELEASE_TIMEOUT_S = 4.0
RETURN_MARGIN_S = 3.0
STOP_RECORD_TIMEOUT_S = 3.0
"""How long the recorder keeps logging while a stop runs in the background."""


class EpisodeFailure(Exception):
    """The episode cannot be completed (camera silent, grasp missed, no push end...)."""


class AbortRequested(Exception):
    """The operator pressed Ctrl-C or the process was told to stop (raised at a tick, so
    cleanup runs in order); its argument says why."""


class WriterFailure(Exception):
    """The log could not be written (full disk...): the session must stop."""


class Observer(TypingProtocol):
    """What the recorder reports to (the live display, the Rerun live view)."""

    def phase(self, name: str, detail: str = "") -> None: ...
    def tick(self, stats: EpisodeStats) -> None: ...


class _NullObserver:
    def phase(self, name: str, detail: str = "") -> None:
        pass

    def tick(self, stats: EpisodeStats) -> None:
        pass


@dataclass
class EpisodeStats:
    """Live and final figures of one episode."""

    phase: str = "starting"
    start_ns: int = 0
    now_ns: int = 0
    frames: int = 0
    frames_dropped: int = 0
    states: int = 0
    states_dropped: int = 0
    """Streamed robot states lost because the recorder fell behind (full-rate state)."""
    push_end_ns: int | None = None
    frames_after_push_end: int = 0
    peak_speed_m_s: float = 0.0
    push_travel_m: float = 0.0
    push_achieved_m: tuple[float, float, float] | None = None
    """Measured hand displacement from push start to the detected push end (base frame);
    also in the ``push_end`` event's detail as ``achieved (dx, dy, dz) m``."""
    events: list[str] = field(default_factory=list)
    _rate_window: list[tuple[float, int, int]] = field(default_factory=list)
    fps: float = 0.0
    state_rate_hz: float = 0.0

    @property
    def duration_s(self) -> float:
        return (self.now_ns - self.start_ns) * 1e-9

    def update_rates(self, wall_s: float) -> None:
        """Measured frame and state rates over the last second of wall time."""
        self._rate_window.append((wall_s, self.frames, self.states))
        while len(self._rate_window) > 2 and self._rate_window[0][0] < wall_s - 1.0:
            self._rate_window.pop(0)
        (w0, f0, s0), (w1, f1, s1) = self._rate_window[0], self._rate_window[-1]
        if w1 > w0:
            self.fps = (f1 - f0) / (w1 - w0)
            self.state_rate_hz = (s1 - s0) / (w1 - w0)


@dataclass
class EpisodeOutcome:
    status: str  # "recorded" | "failed" | "aborted"
    reason: str | None
    path: Path | None
    stats: EpisodeStats
    fatal: BaseException | None = None  # set when the session must stop (writer error)
    bug: Exception | None = None  # an unexpected exception, re-raised once the log is closed


class _FurtherCamera:
    """One further camera of the episode (the protocol's ``cameras:`` after the first):
    its frames, drops, silence and frames after the push end, as the primary's."""

    def __init__(self, name: str, camera: Camera, max_frame_gap_s: float) -> None:
        self.name = name
        self.camera = camera
        self.max_frame_gap_s = max_frame_gap_s
        self.frames = 0
        self.frames_after_push_end = 0
        self.last_frame_ns = 0
        self.initial_drops = self.drops_seen = camera.dropped_frames
        self.carry: list[CapturedFrame] = []

    def tagged(self, frames: list[CapturedFrame]) -> list[CapturedFrame]:
        return [
            f if f.camera == self.name else dataclasses.replace(f, camera=self.name) for f in frames
        ]


class EpisodeRecorder:
    """Record one episode through ``sink`` with ``robot`` and ``camera`` on ``clock``.

    Args:
        further_cameras: the episode's further cameras by name, with the protocol's
            entries for them (each checked like ``camera``: drops, silence, the frames
            after the push end); the live view shows ``camera``, the primary one.
        abort_requested: polled every tick; a reason (e.g. "interrupted by the operator
            (Ctrl-C)") turns into an ``aborted`` episode, None carries on.
        live: optional callable fed each frame and state sample (the Rerun live view);
            it must never block.
    """

    def __init__(
        self,
        protocol: ExperimentProtocol,
        robot: Robot,
        camera: Camera,
        clock: Clock,
        sink: EpisodeSink,
        *,
        observer: Observer | None = None,
        abort_requested: Callable[[], str | None] = lambda: None,
        live: Any = None,
        sample_loaded_detail: str = "",
        before_finish: Callable[[Path], tuple[str, dict[str, str]] | None] | None = None,
        further_cameras: dict[str, Camera] | None = None,
    ) -> None:
        self.protocol = protocol
        gaps = {c.name: c.max_frame_gap_s for c in protocol.further_cameras}
        self.further = [
            _FurtherCamera(name, camera, gaps.get(name, protocol.camera.max_frame_gap_s))
            for name, camera in (further_cameras or {}).items()
        ]
        self.before_finish = before_finish  # the QA at close (see EpisodeSink.close)
        self.robot = robot
        self.camera = camera
        self.clock = clock
        self.sink = sink
        self.observer = observer or _NullObserver()
        self._abort_requested = abort_requested
        self._live = live
        self._sample_loaded_detail = sample_loaded_detail
        self.stats = EpisodeStats()
        self._period_ns = round(1e9 / STATE_RATE_HZ)
        self._next_tick_ns = 0
        self._last_frame_ns = 0
        self._last_state: RobotStateSample | None = None
        self._polled_state: RobotStateSample | None = None
        self._initial_state_drops = robot.states_dropped
        self._initial_camera_drops = self._camera_drops_seen = camera.dropped_frames
        self._detector: PushEndDetector | None = None
        self._ticks = 0
        self._poll_motion = False
        self._carry: list[CapturedFrame] = []

    # -- the tick ---------------------------------------------------------------------------

    def _event(self, name: str, detail: str = "", time_ns: int | None = None) -> None:
        stamp = self.clock.now_ns() if time_ns is None else time_ns
        self.sink.event(EpisodeEvent(stamp, name, detail))
        self.stats.events.append(name)
        if name not in (EVENT_FAULT, EVENT_ABORTED):
            self.stats.phase = name
        self.observer.phase(name, detail)
        if self._live is not None:
            self._live.event(stamp, name, detail)

    def _tick(self) -> None:
        abort_reason = self._abort_requested()
        if abort_reason:
            raise AbortRequested(abort_reason)
        now_ns = self.clock.now_ns()
        self.stats.now_ns = now_ns
        fresh = self._log_new_states()
        state = self._last_state
        assert state is not None
        if fresh and self._detector is not None:
            self._detector.update(state.time_ns, state.ee_position_m)
            self.stats.peak_speed_m_s = self._detector.peak_speed_m_s
            self.stats.push_travel_m = self._detector.travel_m
        frames = self.camera.drain()
        if self._carry:
            frames, self._carry = self._carry + frames, []
        for frame in frames:
            if self.sink.frame(frame):
                self.stats.frames += 1
                if (
                    self.stats.push_end_ns is not None
                    and frame.capture_time_ns >= self.stats.push_end_ns
                ):
                    self.stats.frames_after_push_end += 1
            self._last_frame_ns = max(self._last_frame_ns, frame.capture_time_ns)
            if self._live is not None:
                self._live.frame(frame)
        camera_drops = self.camera.dropped_frames - self._camera_drops_seen
        if camera_drops > 0:
            self._camera_drops_seen += camera_drops
            self._event("frame_dropped", f"{camera_drops} frame(s) dropped by the camera buffer")
        self.stats.frames_dropped = self.sink.frames_dropped + (
            self._camera_drops_seen - self._initial_camera_drops
        )
        for further in self.further:
            self._log_further(further, now_ns)
        if self._live is not None:
            self._live.state(state)
        gap_s = (now_ns - self._last_frame_ns) * 1e-9
        if gap_s > self.protocol.camera.max_frame_gap_s:
            raise EpisodeFailure(
                f"camera {self.camera.name} delivered no frame for {gap_s:.2f} s (limit "
                f"{self.protocol.camera.max_frame_gap_s} s); check the camera and its cable"
            )
        if self.sink.error is not None:
            raise WriterFailure(self.sink.error)
        if self._poll_motion and self._ticks % SKILL_POLL_EVERY_TICKS == 0:
            self.robot.is_motion_done()  # surfaces driver errors as RobotError
        self.stats.update_rates(time.monotonic())
        self.observer.tick(self.stats)
        self._ticks += 1
        self._next_tick_ns += self._period_ns
        if self._next_tick_ns < now_ns:  # fell behind (hardware): no burst of catch-up ticks
            self._next_tick_ns = now_ns
        self.clock.sleep_until(self._next_tick_ns)

    def _log_further(self, further: _FurtherCamera, now_ns: int) -> None:
        """A further camera's new frames to the sink; its drops as events; a silent one
        fails the episode as the primary does."""
        frames = further.tagged(further.camera.drain())
        if further.carry:
            frames, further.carry = further.carry + frames, []
        for frame in frames:
            if self.sink.frame(frame):
                if self._live is not None:
                    self._live.frame(frame)
                further.frames += 1
                if (
                    self.stats.push_end_ns is not None
                    and frame.capture_time_ns >= self.stats.push_end_ns
                ):
                    further.frames_after_push_end += 1
            further.last_frame_ns = max(further.last_frame_ns, frame.capture_time_ns)
        drops = further.camera.dropped_frames - further.drops_seen
        if drops > 0:
            further.drops_seen += drops
            self._event(
                "frame_dropped",
                camera_detail(further.name, f"{drops} frame(s) dropped by the camera buffer"),
            )
        gap_s = (now_ns - further.last_frame_ns) * 1e-9
        if gap_s > further.max_frame_gap_s:
            raise EpisodeFailure(
                f"camera {further.name} ({further.camera.name}) delivered no frame for "
                f"{gap_s:.2f} s (limit {further.max_frame_gap_s} s); check the camera and "
                "its cable"
            )

    def _log_new_states(self) -> bool:
        """Log every state the robot reported since the last tick (streamed ones first,
        then the polled one when it is new); the newest becomes :attr:`_last_state`. True
        when there was a new state. Streamed states lost to a full stream become a
        ``state_dropped`` event."""
        streamed = self.robot.take_streamed_states()
        polled = self.robot.read_state()
        fresh = polled is not self._polled_state  # a resent state is the same object
        self._polled_state = polled
        newest = self._last_state
        for sample in streamed:
            if newest is None or sample.time_ns > newest.time_ns:
                newest = sample
        if newest is None or (fresh and not streamed) or polled.time_ns > newest.time_ns:
            newest = polled  # a polled-only robot: its latest state, as it comes
        self._last_state = newest
        new = [*streamed, polled] if fresh else streamed
        for sample in new:
            self.sink.state(sample)
        self.stats.states += len(new)
        dropped = self.robot.states_dropped - self._initial_state_drops
        if dropped > self.stats.states_dropped:
            self._event(
                EVENT_STATE_DROPPED,
                f"{dropped - self.stats.states_dropped} robot state(s) dropped: the recorder "
                f"fell behind the robot's stream ({dropped} in this episode)",
            )
            self.stats.states_dropped = dropped
        return bool(new)

    def _run_for(self, duration_s: float) -> None:
        end_ns = self.clock.now_ns() + int(duration_s * 1e9)
        while self.clock.now_ns() < end_ns:
            self._tick()

    def _run_until_time(self, end_ns: int) -> None:
        while self.clock.now_ns() < end_ns:
            self._tick()

    def _run_until_done(self, what: str, timeout_s: float) -> None:
        """Tick until the robot's last command is done; EpisodeFailure after ``timeout_s``."""
        deadline_ns = self.clock.now_ns() + int(timeout_s * 1e9)
        while not self.robot.is_motion_done():
            if self.clock.now_ns() >= deadline_ns:
                raise EpisodeFailure(f"{what} did not finish within {timeout_s:g} s")
            self._tick()
        self._tick()  # one more sample after the command finished

    # -- the phases -------------------------------------------------------------------------

    def run(self) -> None:
        """Run all phases. Raises EpisodeFailure, RobotError, AbortRequested,
        KeyboardInterrupt or WriterFailure; :func:`record_episode` turns them into an
        outcome."""
        self._start()
        grasped = self._grasp()
        push_end_ns = self._push(grasped)
        self._settle(push_end_ns)
        self._release()

    def _start(self) -> None:
        """record_start: the cameras' calibration and pose, then the pre-roll."""
        m = self.protocol.motion
        start_ns = self.clock.now_ns()
        # Frames from before this episode are not part of it (a camera kept open between
        # episodes); a frame captured at the start instant is.
        self._carry = [f for f in self.camera.drain() if f.capture_time_ns >= start_ns]
        self.robot.take_streamed_states()  # states of moves between episodes are not logged
        self._initial_state_drops = self.robot.states_dropped
        self._initial_camera_drops = self.camera.dropped_frames
        self._camera_drops_seen = self._initial_camera_drops
        for further in self.further:
            frames = further.tagged(further.camera.drain())
            further.carry = [f for f in frames if f.capture_time_ns >= start_ns]
            further.initial_drops = further.drops_seen = further.camera.dropped_frames
            further.last_frame_ns = start_ns
        self.stats.start_ns = self.stats.now_ns = start_ns
        self._next_tick_ns = start_ns
        self._last_frame_ns = start_ns
        cameras = "".join(f", camera {f.name}: {f.camera.name}" for f in self.further)
        self._event(
            EVENT_RECORD_START, f"{self.robot.name} robot, {self.camera.name} camera{cameras}"
        )
        for name, camera in [(None, self.camera), *((f.name, f.camera) for f in self.further)]:
            k = camera.intrinsics()
            if k is not None:
                width, height = camera.resolution
                self.sink.calibration(start_ns, width, height, k, camera=name)
            pose = camera_pose_of(camera)
            if pose is not None:
                self.sink.camera_pose(start_ns, *pose, camera=name)
        self._tick()
        self._run_for(m.pre_roll_s)
        self._event(EVENT_SAMPLE_LOADED, self._sample_loaded_detail)

    def _grasp(self) -> RobotStateSample:
        """Close the fingers on the bottle; the state once they are closed."""
        m = self.protocol.motion
        self.robot.grasp(m.grasp_width_m, m.grasp_force_n, m.grasp_speed_m_s)
        self._run_until_done("the grasp", m.grasp_timeout_s)
        state = self._last_state
        assert state is not None
        if not state.grasped or state.gripper_width_m < m.min_grasped_width_m:
            raise EpisodeFailure(
                f"grasp failed: fingers at {state.gripper_width_m * 1000:.1f} mm, grasped="
                f"{state.grasped}; place the bottle between the fingers and redo the episode"
            )
        self._event(
            EVENT_GRASP_CLOSED,
            f"width {state.gripper_width_m:.4f} m, force {m.grasp_force_n:g} N",
        )
        return state

    def _push(self, state: RobotStateSample) -> int:
        """Push from ``state`` until the hand has stopped; the push end's time."""
        m = self.protocol.motion
        distance_m = math.sqrt(sum(v * v for v in m.push_displacement_m))
        self._detector = PushEndDetector(m.push_end_speed_m_s, m.push_end_hold_s, distance_m)
        self._detector.update(state.time_ns, state.ee_position_m)
        self.robot.move_linear(m.push_displacement_m, m.push_duration_s, m.profile)
        push_start_ns = self.clock.now_ns()
        self._event(
            EVENT_PUSH_START,
            f"{distance_m:.3f} m in {m.push_duration_s:g} s, {m.profile}",
        )
        self._poll_motion = True
        onset = PushOnsetDetector(state.time_ns, state.ee_position_m)
        deadline_ns = push_start_ns + int((m.push_duration_s + m.push_end_timeout_s) * 1e9)
        while self._detector.push_end_ns is None:
            if self.clock.now_ns() >= deadline_ns:
                raise EpisodeFailure(
                    f"no push end detected within {m.push_duration_s + m.push_end_timeout_s:g} "
                    f"s of push_start: hand speed {self._detector.speed_m_s:.3f} m/s never "
                    f"stayed below {m.push_end_speed_m_s} m/s for {m.push_end_hold_s} s"
                )
            self._tick()
            if onset.onset_ns is None and self._last_state is not None:
                self._stamp_onset(onset, push_start_ns)
        push_end_ns = self._detector.push_end_ns
        end_position = self._last_state.ee_position_m if self._last_state else state.ee_position_m
        achieved = tuple(e - s for e, s in zip(end_position, state.ee_position_m, strict=True))
        self.stats.push_achieved_m = (achieved[0], achieved[1], achieved[2])
        if self._detector.travel_m < 0.5 * distance_m:
            raise EpisodeFailure(
                f"the hand stopped after {self._detector.travel_m:.3f} m of the planned "
                f"{distance_m:.3f} m push (bottle stuck or slipped?)"
            )
        self.stats.push_end_ns = push_end_ns
        self._event(
            EVENT_PUSH_END,
            f"speed < {m.push_end_speed_m_s} m/s for {m.push_end_hold_s} s; travel "
            f"{self._detector.travel_m:.3f} m, peak {self._detector.peak_speed_m_s:.3f} m/s; "
            f"achieved ({achieved[0]:.4f}, {achieved[1]:.4f}, {achieved[2]:.4f}) m",
            time_ns=push_end_ns,
        )
        return push_end_ns

    def _settle(self, push_end_ns: int) -> None:
        """Film the fluid settling; fail where a camera has too few frames for it."""
        m = self.protocol.motion
        self._detector = None
        self._run_until_time(push_end_ns + int(m.settle_s * 1e9))
        self._run_until_done("the push", RETURN_MARGIN_S)  # the skill's buffer time
        self._poll_motion = False
        if self.stats.frames_after_push_end < MIN_SETTLE_FRAMES:
            raise EpisodeFailure(
                f"only {self.stats.frames_after_push_end} frames after the push end "
                f"(processing needs {MIN_SETTLE_FRAMES}; {self.stats.frames_dropped} dropped): "
                "redo the episode"
            )
        for further in self.further:
            if further.frames_after_push_end < MIN_SETTLE_FRAMES:
                raise EpisodeFailure(
                    f"only {further.frames_after_push_end} frames of camera {further.name} "
                    f"after the push end (processing needs {MIN_SETTLE_FRAMES}): check the "
                    "camera and redo the episode"
                )
        self._event(EVENT_SETTLE_END, f"{self.stats.frames_after_push_end} frames after push end")

    def _release(self) -> None:
        """Open the fingers and, if the protocol says so, bring the hand back."""
        m = self.protocol.motion
        self.robot.open_gripper(m.open_width_m, m.grasp_speed_m_s)
        self._run_until_done("opening the gripper", RELEASE_TIMEOUT_S)
        self._event(EVENT_RELEASED)
        if m.return_to_start:
            back = (-m.push_displacement_m[0], -m.push_displacement_m[1], -m.push_displacement_m[2])
            self.robot.move_linear(back, m.return_duration_s, m.profile)
            self._run_until_done("the return move", m.return_duration_s + RETURN_MARGIN_S)
        self._event(EVENT_RECORD_END, f"{self.stats.frames} frames, {self.stats.states} states")

    def _stamp_onset(self, onset: PushOnsetDetector, push_start_ns: int) -> None:
        """The ``push_onset`` event once the measured hand has left its rest (a driver may
        start the motion well after its command returned)."""
        state = self._last_state
        assert state is not None
        if onset.update(state.time_ns, state.ee_position_m) and onset.onset_ns is not None:
            onset_ns = max(onset.onset_ns, push_start_ns)
            self._event(
                EVENT_PUSH_ONSET,
                f"the hand left its rest {(onset_ns - push_start_ns) * 1e-9:.3f} s after "
                "push_start",
                time_ns=onset_ns,
            )

    def record_while_stopping(
        self, timeout_s: float = STOP_RECORD_TIMEOUT_S
    ) -> BaseException | None:
        """After :meth:`Robot.stop`: keep logging state and frames until the robot says it
        has stopped, at most ``timeout_s`` (a driver whose stop blocks stops in the
        background). Never raises, the episode being already over: returns a second
        Ctrl-C (or a ``SystemExit``) that cut it short, for the caller to raise once the
        log is closed, and None otherwise."""
        deadline_ns = self.clock.now_ns() + int(timeout_s * 1e9)
        try:
            while not self.robot.is_stop_done() and self.clock.now_ns() < deadline_ns:
                self._log_new_states()
                for frame in self.camera.drain():
                    if self.sink.frame(frame):
                        self.stats.frames += 1
                for further in self.further:
                    for frame in further.tagged(further.camera.drain()):
                        if self.sink.frame(frame):
                            further.frames += 1
                self.clock.sleep_until(self.clock.now_ns() + self._period_ns)
            self._log_new_states()  # what the stream still held when the stop ended
        except Exception:  # the log is closed next whatever happened here
            return None
        except BaseException as interrupt:  # a second signal: the log is still closed first
            return interrupt
        return None


Shield = Callable[[], contextlib.AbstractContextManager[None]]
"""A section in which signals wait (the session's
:meth:`~visclab.collection.interrupts.InterruptGuard.shielded`)."""


def record_episode(
    recorder: EpisodeRecorder, shield: Shield = contextlib.nullcontext
) -> EpisodeOutcome:
    """Run ``recorder`` and close its log whatever happens.

    Returns the outcome; after an interrupt (the guard's abort, a KeyboardInterrupt, or
    a second one while stopping) raises :class:`EpisodeInterrupted`, the log closed with
    an ``aborted`` event, so the session can stop. The robot is stopped on every fault.
    ``shield`` wraps the robot's stop and the log's close, so that no signal cuts them.
    """
    status, reason = "recorded", None
    fatal: BaseException | None = None
    interrupt: BaseException | None = None
    bug: Exception | None = None
    event: str | None = None
    try:
        recorder.run()
    except (AbortRequested, KeyboardInterrupt) as error:
        status, event, interrupt = "aborted", EVENT_ABORTED, error
        reason = str(error) if isinstance(error, AbortRequested) and error.args else CTRL_C
    except RobotError as error:
        status, reason, event = "failed", f"robot error: {error}", EVENT_FAULT
    except EpisodeFailure as error:
        status, reason, event = "failed", str(error), EVENT_FAULT
    except WriterFailure as error:
        cause = error.args[0] if error.args else error
        status, reason, fatal = "failed", f"writing the log failed: {cause}", cause
    except Exception as error:  # a bug: close the log and mark the episode, then re-raise
        status, event, bug = "failed", EVENT_FAULT, error
        reason = f"internal error {type(error).__name__}: {error}"
    if status != "recorded":
        try:
            with shield():
                recorder.robot.stop()
        except Exception as error:  # the log must still be closed; say the stop failed
            reason = f"{reason}; stopping the robot failed: {error}"
        if event is not None:
            with shield():
                _safe_event(recorder, event, reason or "")
        if event is not None and bug is None:
            interrupt = recorder.record_while_stopping() or interrupt
    path: Path | None = None
    try:
        with shield():
            path = recorder.sink.close(
                status="complete" if status == "recorded" else "aborted",
                before_finish=recorder.before_finish,
            )
    except BaseException as error:  # the partial file stays on disk for `visclab recover`
        if status == "recorded" or fatal is None:
            status, reason = "failed", f"closing the log failed: {error}"
        fatal = fatal or error
    outcome = EpisodeOutcome(status, reason, path, recorder.stats, fatal, bug)
    if interrupt is not None:
        raise EpisodeInterrupted(outcome) from interrupt
    return outcome


class EpisodeInterrupted(KeyboardInterrupt):
    """KeyboardInterrupt carrying the aborted episode's outcome to the session."""

    def __init__(self, outcome: EpisodeOutcome) -> None:
        super().__init__("interrupted")
        self.outcome = outcome


def _safe_event(recorder: EpisodeRecorder, name: str, detail: str) -> None:
    try:
        recorder._event(name, detail)
    except Exception:  # the event is a courtesy; closing the log matters more
        return
