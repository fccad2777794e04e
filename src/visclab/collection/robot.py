"""The Robot interface: what the orchestrator needs from an arm with a gripper.

Every motion command returns at once (``block=False``) so the orchestrator keeps logging
state at 100 Hz while the arm moves; it polls :meth:`Robot.is_motion_done`, which also
surfaces errors the driver reports. Backends: ``sim`` (the simulated lab) and
``frankapy`` (a real Franka Panda through frankapy / ROS).
"""

from __future__ import annotations

import abc

from visclab.collection.device import Device
from visclab.formats.log_schema import RobotStateSample


class RobotError(Exception):
    """The robot or its driver reported a fault during an episode (reflex, comm loss...).

    Not a user error by itself: the orchestrator catches it, stops the robot, marks the
    episode failed with the reason and goes on (or stops with ``--stop-on-error``).
    """


class Robot(Device):
    """An arm + gripper. Use as a context manager (connect / disconnect)."""

    name: str = "robot"

    @abc.abstractmethod
    def connect(self) -> None:
        """Reach the robot; raise ``CollectionError`` with what to check when it fails."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the robot (idempotent)."""

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    @abc.abstractmethod
    def home(self) -> None:
        """Start moving to the home pose (non-blocking; poll :meth:`is_motion_done`)."""

    @abc.abstractmethod
    def grasp(self, width_m: float, force_n: float, speed_m_s: float) -> None:
        """Start closing the gripper on an object with ``force_n`` (non-blocking)."""

    @abc.abstractmethod
    def open_gripper(self, width_m: float, speed_m_s: float) -> None:
        """Start opening the gripper to ``width_m`` (non-blocking)."""

    @abc.abstractmethod
    def move_linear(
        self,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str = "minimum_jerk",
    ) -> None:
        """Start a straight-line move of the hand by ``displacement_m`` (base frame).

        Raises:
            RobotError: the target is outside the workspace or the driver refuses it.
        """

    @abc.abstractmethod
    def is_motion_done(self) -> bool:
        """True once the last arm and gripper commands have finished.

        Raises:
            RobotError: the driver reports a fault of the running command.
        """

    @abc.abstractmethod
    def stop(self) -> None:
        """Start halting any motion now and return at once (safe to call at any time, also
        when nothing moves). A driver whose stop blocks runs it in the background: poll
        :meth:`is_stop_done` while recording goes on."""

    def is_stop_done(self) -> bool:
        """True once the last :meth:`stop` has finished (at once for most backends)."""
        return True

    @abc.abstractmethod
    def read_state(self) -> RobotStateSample:
        """The measured state, stamped with the time the robot measured it where the driver
        says, else with the episode clock's time of the reading.

        When the robot has produced no new state since the last call, the previous sample
        object itself is returned, and the recorder does not log it again.
        """

    def take_streamed_states(self) -> list[RobotStateSample]:
        """States the driver's control loop reported by itself since the last call, oldest
        first (franky with full-rate state: every 1 kHz state of a motion); the recorder
        logs them all. While they flow, :meth:`read_state` returns its previous sample.
        Empty for a driver that is only polled."""
        return []

    @property
    def states_dropped(self) -> int:
        """Streamed states lost because the recorder fell behind (never reset)."""
        return 0
