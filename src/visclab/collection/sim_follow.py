"""The simulated camera filming any robot: the lab's hand follows the measured TCP path.

With ``--robot franky:<host> --camera sim`` (or any hardware robot), each episode gets a
:class:`~visclab.collection.sim_backend.SimRig` on the session's wall clock whose hand is
driven by the robot's measured state, not by the plan: every fresh state sample moves the
simulated hand to the measured position at the sample's time, and the gripper commands
are mirrored to the simulated fingers, so the simulated bottle is held, pushed and
released as the real hand does. The frames, the fluid surface and ``/tf`` then describe
one and the same motion.
"""

from __future__ import annotations

from visclab.collection.robot import Robot
from visclab.collection.sim_backend import SimRig
from visclab.formats.log_schema import RobotStateSample


class FollowingRobot(Robot):
    """``robot`` itself, with the rig's simulated hand and fingers following it."""

    def __init__(self, robot: Robot, rig: SimRig) -> None:
        self._robot = robot
        self._rig = rig
        self.name = robot.name
        self._last: RobotStateSample | None = None
        self._filming = False

    def connect(self) -> None:
        """The wrapped robot is the session's, already connected."""

    def disconnect(self) -> None:
        """The wrapped robot stays connected for the next episode."""

    @property
    def is_connected(self) -> bool:
        return self._robot.is_connected

    def home(self) -> None:
        self._robot.home()

    def grasp(self, width_m: float, force_n: float, speed_m_s: float) -> None:
        self._robot.grasp(width_m, force_n, speed_m_s)
        self._rig.lab.command_gripper(width_m, force_n, speed_m_s, grasp=True)

    def open_gripper(self, width_m: float, speed_m_s: float) -> None:
        self._robot.open_gripper(width_m, speed_m_s)
        self._rig.lab.command_gripper(width_m, 0.0, speed_m_s, grasp=False)

    def move_linear(
        self,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str = "minimum_jerk",
    ) -> None:
        self._robot.move_linear(displacement_m, duration_s, profile)

    def is_motion_done(self) -> bool:
        return self._robot.is_motion_done()

    def stop(self) -> None:
        self._robot.stop()

    def is_stop_done(self) -> bool:
        return self._robot.is_stop_done()

    def read_state(self) -> RobotStateSample:
        sample = self._robot.read_state()
        if sample is not self._last:
            self._last = sample
            self._follow(sample)
        return sample

    def take_streamed_states(self) -> list[RobotStateSample]:
        """The robot's streamed states; the hand follows the newest (one step per tick,
        as with polled states)."""
        samples = self._robot.take_streamed_states()
        if samples:
            self._follow(samples[-1])
        return samples

    @property
    def states_dropped(self) -> int:
        return self._robot.states_dropped

    def _follow(self, sample: RobotStateSample) -> None:
        if sample.time_ns <= self._rig.lab.time_ns:  # from before the lab, or followed
            return
        if not self._filming:  # the camera films from the first state after the lab's start
            self._filming = True
            self._rig.skip_to(sample.time_ns - 1)  # the hand is still where the lab began
        self._rig.lab.follow_hand(sample.time_ns, sample.ee_position_m)
        self._rig.advance_to(sample.time_ns)
