"""The real Franka Panda through frankapy (ROS 1): see ``shared/docs/frankapy.md``.

frankapy is not on PyPI and needs a sourced catkin workspace, so it is imported only
when this backend is chosen. Rules this backend follows:

* a grasp is ``goto_gripper(width, grasp=True, force=force_n, block=False)`` (grasp
  defaults to False in frankapy), and its success is judged from the measured width and
  ``gripper_is_grasped``, not from the call (a blocking gripper call is a 2 s sleep);
* a linear push is ``get_pose()`` + displacement → ``goto_pose(..., block=False)``, with
  the target checked against the workspace first, then polled with
  ``is_skill_done(ignore_errors=False)`` so driver errors surface;
* ``get_robot_state()`` is called once per orchestrator tick (≤ 100 Hz);
* ``stop_skill()`` on any fault; the blocking constructor runs under a timeout.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from visclab.collection.clock import Clock
from visclab.collection.errors import CollectionError
from visclab.collection.robot import Robot, RobotError
from visclab.collection.safety import VIRTUAL_WALLS_M, pose_violations
from visclab.logging.schema import RobotStateSample

INSTALL_HINT = (
    "the frankapy backend needs frankapy and autolab-core: install frankapy from "
    "https://github.com/iamlab-cmu/frankapy (ROS 1 catkin workspace with "
    "franka-interface-msgs; it is not on PyPI), `pip install 'visclab[frankapy]'` for "
    "autolab-core, source the workspace's setup.bash, then retry — or use --robot sim"
)

GRIPPER_SETTLE_WINDOW_S = 0.2
GRIPPER_SETTLE_TOLERANCE_M = 0.0005
GRIPPER_MIN_TIME_S = 0.3
GRIPPER_TIMEOUT_S = 3.0
SKILL_POLL_INTERVAL_S = 0.04


class FrankapyRobot(Robot):
    """A Franka Panda + Franka Hand driven through ``frankapy.FrankaArm``.

    Args:
        clock: the episode clock stamping each state reading.
        workspace_m: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)) every move target must
            lie in (the protocol's workspace, itself inside frankapy's virtual walls).
        connect_timeout_s: how long to wait for the ROS services before giving up.
        use_impedance: frankapy's impedance controller lags under load (600 N/m), so
            the robot's own controller is used by default.
    """

    name = "frankapy"

    def __init__(
        self,
        clock: Clock,
        *,
        workspace_m: Sequence[Sequence[float]] = VIRTUAL_WALLS_M,
        connect_timeout_s: float = 30.0,
        rosnode_name: str = "visclab_recorder",
        use_impedance: bool = False,
    ) -> None:
        self._clock = clock
        self._workspace_m = workspace_m
        self._connect_timeout_s = connect_timeout_s
        self._rosnode_name = rosnode_name
        self._use_impedance = use_impedance
        self._arm: Any = None
        self._rigid_transform: Any = None
        self._arm_busy = False
        self._last_skill_poll_s = 0.0
        self._gripper_started_s: float | None = None
        self._widths: deque[tuple[float, float]] = deque(maxlen=64)
        self._commanded_force_n = 0.0

    # -- lifecycle --------------------------------------------------------------------------

    def connect(self) -> None:
        if self._arm is not None:
            return
        try:
            import frankapy
            from autolab_core import RigidTransform
        except ImportError as error:
            raise CollectionError(f"{INSTALL_HINT} (import failed: {error})") from None
        self._rigid_transform = RigidTransform
        result: dict[str, Any] = {}

        def construct() -> None:
            try:
                result["arm"] = frankapy.FrankaArm(rosnode_name=self._rosnode_name)
            except BaseException as error:  # reported to the caller below
                result["error"] = error

        thread = threading.Thread(target=construct, name="frankapy-connect", daemon=True)
        thread.start()
        thread.join(self._connect_timeout_s)
        if thread.is_alive():
            raise CollectionError(
                f"frankapy did not connect within {self._connect_timeout_s:g} s: check that "
                "the Control PC runs franka_interface (bash_scripts/start_control_pc.sh), "
                "that ROS_MASTER_URI points at it and the robot is unlocked"
            )
        if "error" in result:
            raise CollectionError(
                f"frankapy could not connect: {result['error']}; check the Control PC, the "
                "robot's user stop and the ROS master"
            )
        self._arm = result["arm"]

    def disconnect(self) -> None:
        if self._arm is not None:
            self.stop()
        self._arm = None

    @property
    def is_connected(self) -> bool:
        return self._arm is not None

    def _require(self) -> Any:
        if self._arm is None:
            raise RobotError("the frankapy robot is not connected; call connect() first")
        return self._arm

    # -- commands ---------------------------------------------------------------------------

    def _call(self, what: str, function: Any, *args: Any, **kwargs: Any) -> Any:
        """Call frankapy; its exceptions (ValueError, AssertionError, FrankaArm*) become
        RobotError with the reason."""
        try:
            return function(*args, **kwargs)
        except Exception as error:
            raise RobotError(f"frankapy {what} failed: {type(error).__name__}: {error}") from error

    def home(self) -> None:
        arm = self._require()
        self._call("reset_joints", arm.reset_joints, block=False)
        self._arm_busy = True

    def grasp(self, width_m: float, force_n: float, speed_m_s: float) -> None:
        arm = self._require()
        self._call(
            "goto_gripper (grasp)",
            arm.goto_gripper,
            width_m,
            grasp=True,
            speed=speed_m_s,
            force=force_n,
            block=False,
        )
        self._commanded_force_n = float(force_n)
        self._start_gripper_wait()

    def open_gripper(self, width_m: float, speed_m_s: float) -> None:
        arm = self._require()
        self._call("goto_gripper (open)", arm.goto_gripper, width_m, speed=speed_m_s, block=False)
        self._commanded_force_n = 0.0
        self._start_gripper_wait()

    def _start_gripper_wait(self) -> None:
        self._gripper_started_s = time.monotonic()
        self._widths.clear()

    def move_linear(
        self,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str = "minimum_jerk",
    ) -> None:
        if profile != "minimum_jerk":
            raise RobotError(f"frankapy moves only with minimum-jerk timing, not {profile!r}")
        arm = self._require()
        pose = self._call("get_pose", arm.get_pose)
        target = np.asarray(pose.translation, dtype=float) + np.asarray(displacement_m, float)
        problems = pose_violations("move target", target.tolist(), self._workspace_m)
        if problems:
            raise RobotError("; ".join(problems) + "; not moving")
        target_pose = self._rigid_transform(
            rotation=pose.rotation,
            translation=target,
            from_frame=pose.from_frame,
            to_frame=pose.to_frame,
        )
        self._call(
            "goto_pose",
            arm.goto_pose,
            target_pose,
            duration=duration_s,
            use_impedance=self._use_impedance,
            block=False,
            ignore_errors=False,
        )
        self._arm_busy = True

    def is_motion_done(self) -> bool:
        arm = self._require()
        if self._arm_busy:
            now_s = time.monotonic()
            if now_s - self._last_skill_poll_s < SKILL_POLL_INTERVAL_S:
                return False  # each poll is a ROS service call: at most ~25 Hz
            self._last_skill_poll_s = now_s
            done = self._call("skill", arm.is_skill_done, ignore_errors=False)
            if not done:
                return False
            self._arm_busy = False
        return self._gripper_done()

    def _gripper_done(self) -> bool:
        if self._gripper_started_s is None:
            return True
        elapsed_s = time.monotonic() - self._gripper_started_s
        if elapsed_s >= GRIPPER_TIMEOUT_S:
            self._gripper_started_s = None
            return True
        if not self._widths or time.monotonic() - self._widths[-1][0] > 0.05:
            # Polled outside an episode (no state ticks): take a reading ourselves.
            state = self._call("get_robot_state", self._require().get_robot_state)
            self._widths.append((time.monotonic(), float(state["gripper_width"])))
        if elapsed_s < GRIPPER_MIN_TIME_S:
            return False
        now_s = self._widths[-1][0]
        window = [w for t, w in self._widths if t >= now_s - GRIPPER_SETTLE_WINDOW_S]
        covered = self._widths[0][0] <= now_s - GRIPPER_SETTLE_WINDOW_S
        if covered and max(window) - min(window) < GRIPPER_SETTLE_TOLERANCE_M:
            self._gripper_started_s = None
            return True
        return False

    def stop(self) -> None:
        arm = self._arm
        if arm is None:
            return
        self._arm_busy = False
        self._gripper_started_s = None
        for name in ("stop_skill", "stop_gripper"):
            function = getattr(arm, name, None)
            if function is None:
                continue
            try:
                function()
            except Exception:  # stopping must never raise; the caller is handling a fault
                continue

    def read_state(self) -> RobotStateSample:
        arm = self._require()
        state = self._call("get_robot_state", arm.get_robot_state)
        time_ns = self._clock.now_ns()
        pose = state["pose"]
        w, x, y, z = (float(v) for v in pose.quaternion)
        wrench = [float(v) for v in state["ee_force_torque"]]
        width_m = float(state["gripper_width"])
        self._widths.append((time.monotonic(), width_m))
        grasped = bool(state["gripper_is_grasped"])
        translation = [float(v) for v in pose.translation]
        return RobotStateSample(
            time_ns=time_ns,
            joint_positions_rad=tuple(float(v) for v in state["joints"]),
            joint_velocities_rad_s=tuple(float(v) for v in state["joint_velocities"]),
            joint_efforts_nm=tuple(float(v) for v in state["joint_torques"]),
            finger_positions_m=(width_m / 2.0, width_m / 2.0),
            ee_position_m=(translation[0], translation[1], translation[2]),
            ee_orientation_xyzw=(x, y, z, w),
            ee_force_n=(wrench[0], wrench[1], wrench[2]),
            ee_torque_nm=(wrench[3], wrench[4], wrench[5]),
            gripper_width_m=width_m,
            grasp_force_n=self._commanded_force_n if grasped else 0.0,
            grasped=grasped,
        )
