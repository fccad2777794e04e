"""A Franka FR3 (or Panda) through franky: libfranka's own protocol, no ROS, no Control PC.

franky is imported only when this backend is chosen (``--robot franky:<host>``,
``pip install 'visclab[franky]'``). What it does, and why (``docs/franky.md``):

* **Connect.** The host's FCI port is tried first with a timeout, so a host that does
  not answer is one message, not a hang. ``RealtimeConfig.Enforce`` is the default (a real
  robot needs a PREEMPT_RT kernel); ``realtime="ignore"`` is for a simulator only. A robot
  in reflex or user stop is refused with what to do, and errors are recovered
  automatically only when the protocol says ``motion.auto_error_recovery``.
* **Motion.** Every move is a ``CartesianMotion`` to an *absolute* target in the base
  frame: a relative target is in the end-effector frame (with the hand down, +z of the
  hand is −z of the base). franky plans it with Ruckig, time-optimal within per-motion
  limits; the limits here are those of the jerk-limited profile closest to the protocol's
  minimum-jerk push (:data:`PROFILE_SPEED`), so the push keeps the protocol's distance,
  duration and peak speed and stays within a millimetre per 30 cm of its path. Targets and
  the present pose are checked against the protocol's workspace before anything moves.
* **Safety.** The push carries a franky reaction, evaluated in the 1 kHz control loop:
  when the contact force exceeds ``motion.max_contact_force_n`` the motion is replaced by
  a stop and the episode fails. A ``ControlException`` (a reflex, a lost connection)
  fails the episode; a move that ends away from its target does too.
* **State.** The robot's own time (``RobotState.time``) is the episode clock
  (:class:`RobotTimeClock`). The external wrench and joint torques follow the schema's
  sign (the load on the robot): ``−O_F_ext_hat_K`` and ``−tau_ext_hat_filtered``, as
  libfranka reports what the robot exerts. franky-sim fills ``tau_ext_hat_filtered`` with
  the total commanded torque (gravity included) and ``O_F_ext_hat_K`` with zeros.
* **Gripper.** ``Gripper.grasp`` with the protocol's force; ``is_grasped`` is read from
  the gripper, not inferred. Gripper commands run as franky futures, so nothing blocks.
* **Full-rate state** (``full_rate_state``, ``--state-rate full``): every motion carries a
  franky motion callback that offers each 1 kHz state to a bounded :class:`StateStream`
  (franky runs Python motion callbacks on its own executor thread, never in the control
  loop); the recorder takes them each tick. Between motions the 100 Hz polling goes on.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from visclab.collection.clock import Clock, WallClock
from visclab.collection.errors import CollectionError
from visclab.collection.robot import Robot, RobotError
from visclab.collection.state_stream import StateStream
from visclab.formats.log_schema import RobotStateSample
from visclab.robot_model.safety import DEFAULT_WORKSPACE_M, pose_violations

INSTALL_HINT = (
    "the franky backend needs franky: `pip install 'visclab[franky]'` (franky-control, built "
    "for the FR3's libfranka; a Panda needs franky's wheel for libfranka 0.9.x, see "
    "docs/franky.md in visclab's source repository) — or use --robot sim"
)
FCI_PORT = 1337
CONNECT_TIMEOUT_S = 3.0
REALTIME_CHOICES = ("enforce", "ignore")

PROFILE_SPEED = 1.8208
PROFILE_ACCELERATION = 5.4482
PROFILE_JERK = 46.149
"""Velocity, acceleration and jerk limits, in units of D/T, D/T² and D/T³ for a move of D
metres in T seconds, of the time-optimal jerk-limited (Ruckig) profile closest to the
minimum-jerk one (fitted numerically: duration T, peak speed 0.971 × and peak
acceleration 0.944 × the minimum-jerk peaks, at most 0.34 % of D from its path)."""
MOVE_TO_START_SPEED_M_S = 0.1
HOME_TOLERANCE_M = 0.001
HOME_FLOOR = 0.02
"""The smallest dynamics factor of the slow move home: Ruckig fails (error −101) when a
long move's jerk factor is ~1e-5, and home need not follow the minimum-jerk profile."""
MIN_SAMPLE_SPACING_MS = 5.0
"""A state less than this after the last one handed out is not new (half the 100 Hz
tick): a late tick then never logs two samples 1 ms apart, which differentiation (QA's
acceleration) would turn into noise."""
MIN_MOVE_M = 0.01
"""Limits are computed for at least this distance: Ruckig fails on near-zero limits."""
ARRIVAL_TOLERANCE_M = 0.005
"""A move that ends farther than this from its target failed (a wall, a reaction)."""
GRASP_EPSILON_INNER_M = 0.005
STREAM_SILENCE_MS = 20.0
"""With full-rate state, a polled state is logged only when it is this much newer than the
last streamed one: the stream has stopped (no motion runs), or stalled. Below it the
stream's own states, which trail ``robot.state`` by franky's callback latency, are the log."""


def profile_limits(distance_m: float, duration_s: float) -> tuple[float, float, float]:
    """(speed m/s, acceleration m/s², jerk m/s³) limits that make franky's Ruckig profile
    follow a minimum-jerk move of ``distance_m`` in ``duration_s``."""
    d, t = max(distance_m, MIN_MOVE_M), duration_s
    return PROFILE_SPEED * d / t, PROFILE_ACCELERATION * d / t**2, PROFILE_JERK * d / t**3


class RobotTimeClock(Clock):
    """The episode clock of a franky robot: the robot's own time (``RobotState.time``, ms)
    expressed as epoch ns, anchored to the wall clock at connect.

    States, events and the simulated camera's frames are then stamped on one clock, the
    robot's, so a push takes on the log exactly the time it took the robot, also when a
    simulator runs behind real time. When the robot stops answering, the clock goes on
    from its last reading at wall-clock speed, so a failing episode still closes.
    """

    description = "franky robot time (RobotState.time) expressed as epoch nanoseconds"

    def __init__(self, read_time_ms: Any) -> None:
        self._read_time_ms = read_time_ms
        self._wall = WallClock()
        robot_ms = read_time_ms()
        self._anchor_ns = self._wall.now_ns() - int(robot_ms * 1e6)
        self._last_ns = self._wall.now_ns()
        self._last_wall_ns = self._last_ns
        self.alive = True

    def robot_time_ns(self, robot_ms: float) -> int:
        """A robot time stamp on this clock."""
        return self._anchor_ns + int(robot_ms * 1e6)

    def now_ns(self) -> int:
        wall_ns = self._wall.now_ns()
        if self.alive:
            try:
                stamp = self.robot_time_ns(self._read_time_ms())
            except Exception:  # the connection is gone: wall time from the last reading
                self.alive = False
            else:
                self._last_ns, self._last_wall_ns = max(stamp, self._last_ns), wall_ns
                return self._last_ns
        return self._last_ns + (wall_ns - self._last_wall_ns)

    def detach(self) -> None:
        """Stop reading the robot (it is being disconnected): wall-clock speed from the last
        reading on, and no reference left to the connection, so it can close."""
        self.alive = False
        self._read_time_ms = None

    def sleep_until(self, time_ns: int) -> None:
        while True:
            remaining_s = (time_ns - self.now_ns()) * 1e-9
            if remaining_s <= 0:
                return
            time.sleep(min(remaining_s, 0.05))


def parse_robot_spec(spec: str) -> str:
    """The host of ``franky:<host>``; CollectionError when it is missing."""
    _, _, host = spec.partition(":")
    if not host.strip():
        raise CollectionError(
            "--robot franky needs the robot's address: --robot franky:<host> (the FCI address "
            "set in Desk, e.g. franky:172.16.0.2, or franky:127.0.0.1 for franky-sim)"
        )
    return host.strip()


def _host_answers(host: str, timeout_s: float) -> str | None:
    """None when the FCI port accepts a connection, else why not."""
    try:
        with socket.create_connection((host, FCI_PORT), timeout=timeout_s):
            return None
    except OSError as error:
        return f"{type(error).__name__}: {error}"


def check_host_answers(host: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """CollectionError with what to check when ``host`` does not answer on the FCI port."""
    problem = _host_answers(host, timeout_s)
    if problem is not None:
        raise CollectionError(
            f"the robot at {host} does not answer on the FCI port {FCI_PORT} ({problem}): "
            "check the address, the cable, and that FCI is activated in Desk (for franky-sim: "
            "start it first)"
        )


class FrankyRobot(Robot):
    """A Franka arm + Franka Hand driven through ``franky.Robot`` and ``franky.Gripper``.

    Args:
        clock: unused (the robot's own time is the episode clock: :attr:`episode_clock`).
        host: the robot's FCI address (or franky-sim's loopback address).
        realtime: ``"enforce"`` (a real robot on a real-time kernel) or ``"ignore"``
            (a simulator).
        workspace_m: the box every move target (and the present pose) must lie inside.
        start_position_m: where :meth:`home` brings the hand (the protocol's start).
        max_contact_force_n: the contact force that stops a move.
        auto_error_recovery: recover from a robot error at connect and before a move.
        full_rate_state: stream every 1 kHz state of each motion to the recorder
            (:meth:`take_streamed_states`), not only the 100 Hz polled ones.
    """

    name = "franky"

    def __init__(
        self,
        clock: Clock,
        host: str,
        *,
        realtime: str = "enforce",
        workspace_m: Sequence[Sequence[float]] = DEFAULT_WORKSPACE_M,
        start_position_m: Sequence[float] = (0.31, 0.0, 0.49),
        max_contact_force_n: float = 20.0,
        auto_error_recovery: bool = False,
        grasp_epsilon_outer_m: float = 0.08,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        full_rate_state: bool = False,
    ) -> None:
        if realtime not in REALTIME_CHOICES:
            raise CollectionError(f"--realtime {realtime!r}: use enforce (default) or ignore")
        self.min_sample_spacing_ms = MIN_SAMPLE_SPACING_MS
        """0 hands out every new 1 kHz state (``robot check`` measures the rate so)."""
        self.episode_clock: RobotTimeClock | None = None
        """The robot's time as a clock, set at connect."""
        self._host = host
        self._realtime = realtime
        self._workspace_m = workspace_m
        self._start_m = np.asarray(start_position_m, dtype=float)
        self._max_force_n = float(max_contact_force_n)
        self._auto_recovery = auto_error_recovery
        self._epsilon_outer_m = grasp_epsilon_outer_m
        self._connect_timeout_s = connect_timeout_s
        self._franky: Any = None
        self._robot: Any = None
        self._gripper: Any = None
        self._target_m: np.ndarray | None = None
        self._arm_busy = False
        self._force_tripped = False
        self._stopping = False
        self._gripper_future: Any = None
        self._gripper_kind = ""
        self._grasp_force_n = 0.0
        self._gripper_width_m = 0.0
        self._grasped = False
        self._last_time_ms: float | None = None
        self._last_sample: RobotStateSample | None = None
        self._state_due = False  # a stop takes the next new state whatever the spacing
        self.last_achieved_m: tuple[float, float, float] | None = None
        """Measured displacement of the last finished move (m, base frame)."""
        self._stream: StateStream[Any] | None = StateStream() if full_rate_state else None
        self._newest_streamed_ms = -math.inf

    # -- lifecycle --------------------------------------------------------------------------

    def connect(self) -> None:
        if self._robot is not None:
            return
        try:
            import franky
        except ImportError as error:
            raise CollectionError(f"{INSTALL_HINT} (import failed: {error})") from None
        self._franky = franky
        check_host_answers(self._host, self._connect_timeout_s)
        config = franky.RealtimeConfig.Enforce
        if self._realtime == "ignore":
            config = franky.RealtimeConfig.Ignore
        try:
            robot = franky.Robot(self._host, realtime_config=config)
        except franky.IncompatibleVersionException as error:
            raise CollectionError(
                f"the robot at {self._host} speaks another libfranka version ({error}): the "
                "franky-control wheel on PyPI is built for the FR3; a Panda needs franky's wheel "
                "for libfranka 0.9.x (docs/franky.md in visclab's source repository)"
            ) from None
        except franky.RealtimeException as error:
            raise CollectionError(
                f"no real-time priority for the control loop ({error}): run on a PREEMPT_RT "
                "kernel with rtprio for this user (docs/franky.md in visclab's source "
                "repository); --realtime ignore is for a simulator only"
            ) from None
        except Exception as error:  # NetworkException, ProtocolException...
            raise CollectionError(
                f"franky could not connect to {self._host}: {type(error).__name__}: {error}; "
                "check that FCI is activated in Desk, the brakes are open and the user stop is "
                "released"
            ) from None
        self._robot = robot
        try:
            self.episode_clock = RobotTimeClock(lambda: robot.state.time.to_msec())
            self._check_mode()
            self._gripper = franky.Gripper(self._host)
            self._read_gripper()
        except CollectionError:
            self._let_go()
            robot = None  # the exception's traceback keeps this frame alive
            raise
        except Exception as error:
            self._let_go()
            robot = None
            raise CollectionError(
                f"the Franka Hand at {self._host} does not answer: {type(error).__name__}: "
                f"{error}; check that the hand is attached and enabled in Desk"
            ) from None

    def _let_go(self) -> None:
        """Drop every reference to franky's robot after a refused connect (a reflex, a user
        stop): the clock's, or a caller holding the exception (its traceback holds
        ``connect``'s frame: it drops its own), would keep the connection open, and a robot
        serves one client."""
        self._robot = None
        self._gripper = None
        if self.episode_clock is not None:
            self.episode_clock.detach()
            self.episode_clock = None

    def _check_mode(self) -> None:
        mode = self._robot.state.robot_mode
        modes = self._franky.RobotMode
        if mode == modes.UserStopped:
            raise CollectionError(
                f"the robot at {self._host} is user-stopped: release the user stop button"
            )
        if mode == modes.Other:
            raise CollectionError(
                f"the robot at {self._host} is not ready (mode Other): open the brakes and "
                "activate FCI in Desk"
            )
        if mode == modes.Reflex or self._robot.has_errors:
            if not self._auto_recovery:
                raise CollectionError(
                    f"the robot at {self._host} is in a reflex or has errors: clear them in "
                    "Desk, or allow motion.auto_error_recovery in the protocol"
                )
            if not self._robot.recover_from_errors():
                raise CollectionError(f"the robot at {self._host} did not recover from errors")

    def disconnect(self) -> None:
        """Stop, then drop every reference to franky's robot: its motions hold this
        object's callbacks, so a reference back (the clock's) would keep the connection
        open and the robot refusing the next client."""
        if self._robot is not None:
            self.stop()
        self._robot = None
        self._gripper = None
        if self.episode_clock is not None:
            self.episode_clock.detach()

    @property
    def is_connected(self) -> bool:
        return self._robot is not None

    def _require(self) -> Any:
        if self._robot is None:
            raise RobotError("the franky robot is not connected (or lost); connect() first")
        return self._robot

    # -- arm --------------------------------------------------------------------------------

    def home(self) -> None:
        """Move the hand to the protocol's start position, slowly, orientation kept."""
        position = self._pose()[0]
        distance_m = float(np.linalg.norm(self._start_m - position))
        if distance_m < HOME_TOLERANCE_M:
            return
        duration_s = max(1.0, PROFILE_SPEED * distance_m / MOVE_TO_START_SPEED_M_S)
        self._move_to(self._start_m, duration_s, "home (motion.start_position_m)", HOME_FLOOR)

    def move_linear(
        self,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str = "minimum_jerk",
    ) -> None:
        if profile != "minimum_jerk":
            raise RobotError(f"franky moves only with minimum-jerk timing, not {profile!r}")
        start = self._pose()[0]
        self._move_to(start + np.asarray(displacement_m, dtype=float), duration_s, "move")

    def _pose(self) -> tuple[np.ndarray, np.ndarray]:
        robot = self._require()
        try:
            pose = robot.state.O_T_EE
        except Exception as error:
            raise RobotError(f"reading the robot state failed: {error}") from error
        return np.asarray(pose.translation, dtype=float), np.asarray(pose.quaternion, dtype=float)

    def _move_to(
        self, target_m: np.ndarray, duration_s: float, what: str, floor: float = 1e-6
    ) -> None:
        """One checked absolute Cartesian move (non-blocking)."""
        robot = self._require()
        franky = self._franky
        start, quaternion = self._pose()
        problems = pose_violations("current pose", start.tolist(), self._workspace_m, "workspace")
        problems += pose_violations(
            f"{what} target", target_m.tolist(), self._workspace_m, "protocol workspace"
        )
        limits = profile_limits(float(np.linalg.norm(target_m - start)), duration_s)
        maxima = (
            robot.translation_velocity_limit.get(),
            robot.translation_acceleration_limit.get(),
            robot.translation_jerk_limit.get(),
        )
        for name, value, limit in zip(
            ("speed", "acceleration", "jerk"), limits, maxima, strict=True
        ):
            if value > limit:
                problems.append(
                    f"{what}: peak {name} {value:.3g} exceeds the robot's {limit:.3g}; "
                    "lengthen the duration"
                )
        if problems:
            raise RobotError("; ".join(problems) + "; not moving")
        if self._auto_recovery and robot.has_errors:
            robot.recover_from_errors()
        factor = franky.RelativeDynamicsFactor(
            *(max(min(v / m, 1.0), floor) for v, m in zip(limits, maxima, strict=True))
        )
        motion = franky.CartesianMotion(
            franky.Affine(target_m.tolist(), quaternion.tolist()),
            franky.ReferenceType.Absolute,
            relative_dynamics_factor=factor,
        )
        force = franky.Measure
        squared = force.FORCE_X * force.FORCE_X + force.FORCE_Y * force.FORCE_Y
        squared = squared + force.FORCE_Z * force.FORCE_Z
        stop = self._streamed(franky.CartesianStopMotion())
        reaction = franky.Reaction(squared > self._max_force_n**2, stop)
        reaction.register_callback(self._on_force)
        motion.add_reaction(reaction)
        self._streamed(motion)
        self._force_tripped = False
        try:
            robot.move(motion, asynchronous=True)
        except Exception as error:
            raise RobotError(
                f"franky refused the {what}: {type(error).__name__}: {error}"
            ) from error
        self._target_m, self._arm_busy = target_m, True

    def _on_force(self, *_: Any) -> None:
        self._force_tripped = True

    def _streamed(self, motion: Any) -> Any:
        """``motion`` with the full-rate state callback, when that is on."""
        if self._stream is not None:
            motion.register_callback(self._on_step)
        return motion

    def _on_step(self, state: Any, *_: Any) -> None:
        """franky's motion callback (its executor thread, every control step): hand the
        state on, never wait."""
        self._stream.offer(state)  # type: ignore[union-attr]

    def is_motion_done(self) -> bool:
        robot = self._require()
        if self._arm_busy:
            try:  # True once the motion has finished (whatever its docstring says)
                finished = bool(robot.poll_motion())
            except Exception as error:  # ControlException: a reflex, a lost connection
                self._arm_busy, self._target_m = False, None
                raise RobotError(self._fault_text(error)) from error
            if not finished:
                return False
            self._arm_busy = False
            self._check_arrival()
        return self._gripper_done()

    def _fault_text(self, error: BaseException) -> str:
        text = f"franky {type(error).__name__}: {error}"
        try:
            errors = self._robot.state.last_motion_errors
            text += f" (robot errors: {errors})"
        except Exception:
            text += " (no robot state: the connection is gone)"
            self._robot = None
        return text

    def _check_arrival(self) -> None:
        target, self._target_m = self._target_m, None
        if self._force_tripped:
            raise RobotError(
                f"the contact force exceeded motion.max_contact_force_n = {self._max_force_n:g} "
                "N: the motion was stopped (an obstacle, or the bottle stuck)"
            )
        if target is None:
            return
        position = self._pose()[0]
        miss_m = float(np.linalg.norm(target - position))
        if miss_m > ARRIVAL_TOLERANCE_M:
            raise RobotError(
                f"the move ended {miss_m:.3f} m from its target (tolerance "
                f"{ARRIVAL_TOLERANCE_M} m): an obstacle or a reflex stopped it"
            )

    def stop(self) -> None:
        """Start stopping the arm and the gripper; returns at once. The arm brakes along a
        franky stop motion (within the robot's limits), so the recorder keeps logging state
        until :meth:`is_stop_done`; when that cannot start, franky's hard stop."""
        robot, gripper = self._robot, self._gripper
        self._arm_busy, self._target_m = False, None
        self._gripper_future = None
        self._state_due = True  # after a reflex the state at the fault may be the last one
        if robot is not None:
            try:
                stop = self._streamed(self._franky.CartesianStopMotion())
                robot.move(stop, asynchronous=True)
                self._stopping = True
            except Exception:  # nothing to pre-empt, or the connection is gone
                self._stopping = False
                with contextlib.suppress(Exception):  # stopping never raises
                    robot.stop()
        if gripper is not None:
            with contextlib.suppress(Exception):
                gripper.stop_async()

    def is_stop_done(self) -> bool:
        if not self._stopping or self._robot is None:
            return True
        try:
            done = bool(self._robot.poll_motion())
        except Exception:  # the stop motion ended in a fault: nothing moves any more
            done = True
        self._stopping = not done
        return done

    # -- gripper ----------------------------------------------------------------------------

    def grasp(self, width_m: float, force_n: float, speed_m_s: float) -> None:
        gripper = self._require_gripper()
        self._gripper_future = gripper.grasp_async(
            float(width_m),
            float(speed_m_s),
            float(force_n),
            epsilon_inner=GRASP_EPSILON_INNER_M,
            epsilon_outer=self._epsilon_outer_m,
        )
        self._gripper_kind, self._grasp_force_n = "grasp", float(force_n)

    def open_gripper(self, width_m: float, speed_m_s: float) -> None:
        gripper = self._require_gripper()
        self._gripper_future = gripper.move_async(float(width_m), float(speed_m_s))
        self._gripper_kind, self._grasp_force_n = "open", 0.0

    def homing_gripper(self) -> bool:
        """Home the fingers (blocking; ``visclab robot check``)."""
        return bool(self._require_gripper().homing())

    def _require_gripper(self) -> Any:
        self._require()
        if self._gripper is None:
            raise RobotError("the Franka Hand is not connected")
        return self._gripper

    def _gripper_done(self) -> bool:
        future = self._gripper_future
        if future is None:
            return True
        try:
            if not future.wait(0):
                return False
            ok = bool(future.get())
        except Exception as error:  # GripperException
            self._gripper_future = None
            raise RobotError(f"the gripper {self._gripper_kind} failed: {error}") from error
        self._gripper_future = None
        if not ok and self._gripper_kind == "open":
            raise RobotError("the gripper did not open (blocked, or the command failed)")
        return True

    def _read_gripper(self) -> None:
        state = self._gripper.state
        self._gripper_width_m = float(state.width)
        self._grasped = bool(state.is_grasped)

    # -- state ------------------------------------------------------------------------------

    def _stamp_ns(self, robot_ms: float) -> int:
        assert self.episode_clock is not None
        return self.episode_clock.robot_time_ns(robot_ms)

    def read_state(self) -> RobotStateSample:
        robot = self._require()
        try:
            state = robot.state
            if self._gripper is not None:
                self._read_gripper()
        except Exception as error:
            self._robot = None
            raise RobotError(
                f"reading the robot state failed: {type(error).__name__}: {error}"
            ) from error
        time_ms = float(state.time.to_msec())
        last_ms = self._last_time_ms
        spacing_ms = self.min_sample_spacing_ms
        if self._state_due and last_ms is not None and time_ms > last_ms:
            spacing_ms = 0.0
        if self._last_sample is not None and last_ms is not None and time_ms - last_ms < spacing_ms:
            return self._last_sample
        streamed_ms = self._newest_streamed_ms
        if self._last_sample is not None and time_ms < streamed_ms + STREAM_SILENCE_MS:
            return self._last_sample  # the stream runs: its states are the log
        self._last_time_ms, self._state_due = time_ms, False
        sample = state_sample(
            state,
            self._stamp_ns(time_ms),
            self._gripper_width_m,
            self._grasped and self._gripper_future is None,
            self._grasp_force_n,
        )
        self._last_sample = sample
        return sample

    def take_streamed_states(self) -> list[RobotStateSample]:
        """Every state franky's motion callbacks reported since the last call, oldest
        first, as log records (empty without ``full_rate_state``)."""
        if self._stream is None:
            return []
        width_m, force_n = self._gripper_width_m, self._grasp_force_n
        grasped = self._grasped and self._gripper_future is None
        samples = []
        for state in self._stream.take_all():
            time_ms = float(state.time.to_msec())
            if time_ms <= self._newest_streamed_ms:
                continue  # a motion's first step can repeat the state its predecessor ended on
            self._newest_streamed_ms = time_ms
            samples.append(state_sample(state, self._stamp_ns(time_ms), width_m, grasped, force_n))
        return samples

    @property
    def states_dropped(self) -> int:
        """Streamed states refused because the recorder had not taken the earlier ones."""
        return 0 if self._stream is None else self._stream.dropped


def state_sample(
    state: Any, time_ns: int, width_m: float, grasped: bool, grasp_force_n: float
) -> RobotStateSample:
    """A franky ``RobotState`` as the log's record (SI units, base frame, the schema's
    signs: libfranka's external wrench and torques are what the robot exerts, negated)."""
    pose = state.O_T_EE
    x, y, z, w = (float(v) for v in pose.quaternion)
    wrench = np.asarray(state.O_F_ext_hat_K, dtype=float)
    translation = pose.translation
    return RobotStateSample(
        time_ns=time_ns,
        joint_positions_rad=tuple(float(v) for v in state.q),
        joint_velocities_rad_s=tuple(float(v) for v in state.dq),
        joint_efforts_nm=tuple(-float(v) for v in state.tau_ext_hat_filtered),
        finger_positions_m=(width_m / 2.0, width_m / 2.0),
        ee_position_m=(float(translation[0]), float(translation[1]), float(translation[2])),
        ee_orientation_xyzw=(x, y, z, w),
        ee_force_n=(-float(wrench[0]), -float(wrench[1]), -float(wrench[2])),
        ee_torque_nm=(-float(wrench[3]), -float(wrench[4]), -float(wrench[5])),
        gripper_width_m=width_m,
        grasp_force_n=grasp_force_n if grasped else 0.0,
        grasped=grasped,
    )
