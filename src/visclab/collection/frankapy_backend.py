"""The real Franka Panda through frankapy (ROS 1), checked against frankapy 4ba2872 and
franka-interface c18b96e by running the real frankapy in the tests over a ROS transport
stand-in and a simulated Control PC (``tests/ros1/``, ``docs/frankapy.md``).

frankapy is not on PyPI and needs a sourced catkin workspace, so it is imported only
when this backend is chosen. What this backend does, and why:

* **Connect.** The ROS master (roscore) runs on the workstation, beside visclab; the
  Control PC's nodes register with it. visclab starts its own node, anonymous and without
  rospy's signal handlers, so two visclab processes never shut each other down, and
  waits with a timeout for every service and action server frankapy's constructor would
  wait for forever. Only then is ``FrankaArm(init_node=False)`` built; the SIGINT handler
  it installs (``sys.exit(0)``) is replaced by visclab's again, and a Ctrl-C during the
  construction is an interrupt (exit 130), not a clean exit.
* **Targets** are built from ``get_pose()`` (the ``franka_tool`` frame that ``goto_pose``
  accepts), never from the state's ``franka_tool_base`` pose.
* **Push.** ``goto_pose(use_impedance=True)`` runs the min-jerk plan under Cartesian
  impedance: the hand lags the plan, so arrival is judged after the skill ends and QA
  judges the executed path.
* **State** comes from the robot-state service's message itself, not frankapy's dict,
  which drops its stamps and the external torques: stamped with the robot's own
  ``robot_time`` mapped onto the episode clock; the wrench and joint efforts are the
  external load on the robot (libfranka's signs negated, ``logging.schema``). A state
  whose robot time stands still for longer than :data:`STALE_STATE_S` is a fault.
* **Gripper.** The width comes from the franka_gripper node's joint states (franka_interface
  does not read the gripper in the standard setup); a command is settled only once the
  fingers have moved toward its target and then stood still.
* **Stop** cancels the skill and, only while a gripper command runs, stops the gripper
  (a stop releases a held bottle). frankapy's ``stop_skill`` waits with no timeout, so it
  runs on a background thread; one that outlives :data:`STOP_TIMEOUT_S` is fatal.
"""

from __future__ import annotations

import signal
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from visclab.collection.clock import Clock
from visclab.collection.errors import CollectionError
from visclab.collection.robot import Robot, RobotError
from visclab.formats.log_schema import RobotStateSample
from visclab.robot_model.kinematics import matrix_to_quaternion
from visclab.robot_model.safety import (
    CARTESIAN_POSE_SKILL,
    IMPEDANCE_MIN_JERK,
    VIRTUAL_WALLS_M,
    SkillLimits,
    motion_violations,
    panda_frame_positions,
    pose_violations,
    runtime_wall_violations,
)

INSTALL_HINT = (
    "the frankapy backend needs frankapy and autolab-core: install frankapy from "
    "https://github.com/iamlab-cmu/frankapy (ROS 1 catkin workspace with "
    "franka-interface-msgs; it is not on PyPI), `pip install 'visclab[frankapy]'` for "
    "autolab-core, source the workspace's setup.bash, then retry — or use --robot sim"
)

GRIPPER_SETTLE_WINDOW_S = 0.35
"""The fingers settled: no change over this long. The gripper node reads the width at
10 Hz, so this spans three reads: one late read cannot look like a stop."""
GRIPPER_SETTLE_TOLERANCE_M = 0.0005
GRIPPER_MIN_TIME_S = 0.3
GRIPPER_TIMEOUT_S = 6.0
GRIPPER_MESSAGE_TIMEOUT_S = 1.0
GRIPPER_MOVED_M = 0.001
"""A gripper command counts as started once the fingers moved this far toward its target
(or were already there): the width is read at 10 Hz and lags the command."""
GRASP_MIN_GAP_M = 0.002
"""Fingers that settled at least this much wider than the commanded width hold something."""
OPEN_TOLERANCE_M = 0.005
ARRIVAL_TOLERANCE_M = 0.02
ARRIVAL_TOLERANCE_FRACTION = 0.1
"""A skill that ends farther than max(2 cm, 10 % of its length) from its target failed."""
STOP_TIMEOUT_S = 15.0
"""How long a stop may take: frankapy's ``stop_skill`` waits for the skill's result with
no timeout, ``stop_gripper`` for the action's result plus a 2 s sleep."""
STALE_STATE_S = 0.1
"""No new robot time for this long is a fault (the state server resends its last state
and marks it fresh even when franka_interface stopped writing)."""
CLOCK_CALIBRATION_READS = 20
MASTER_SOCKET_TIMEOUT_S = 2.0
RESTORED_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name)
)
MASTER_HINT = (
    "run roscore on this workstation, point ROS_MASTER_URI at it (http://<workstation>:11311) "
    "on both machines, set ROS_IP (or ROS_HOSTNAME) to each machine's own address, and "
    "source the catkin workspace"
)


def required_graph(robot_num: int) -> list[tuple[str, str, str]]:
    """(kind, name, what to fix) for every ROS name visclab needs from the Control PC."""
    interface = (
        f"start franka_interface and franka_ros_interface for robot {robot_num} on the "
        f"Control PC (frankapy's bash_scripts/start_control_pc.sh -r {robot_num}), or pass "
        "the robot number it runs with"
    )
    gripper = (
        f"start the franka_gripper node for robot {robot_num} (start_control_pc.sh with "
        "old_gripper=0, the Franka Hand attached): visclab reads the width from it"
    )
    n = robot_num
    names = [
        (
            "service",
            f"/get_current_robot_state_server_node_{n}/get_current_robot_state_server",
            interface,
        ),
        (
            "service",
            f"/get_current_franka_interface_status_server_node_{n}/"
            "get_current_franka_interface_status_server",
            interface,
        ),
        ("topic", f"/execute_skill_action_server_node_{n}/execute_skill/status", interface),
    ]
    names += [
        ("topic", f"/franka_gripper_{n}/{a}/status", gripper)
        for a in ("homing", "move", "grasp", "stop")
    ]
    names.append(("topic", f"/franka_gripper_{n}/joint_states", gripper))
    return names


def control_pc_problems(rosgraph: Any, robot_num: int, caller_id: str) -> list[str]:
    """What the ROS master lacks for visclab (empty when the Control PC is ready)."""
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(MASTER_SOCKET_TIMEOUT_S)
    try:
        publishers, _, services = rosgraph.Master(caller_id).getSystemState()
    except (OSError, Exception) as error:  # socket errors, XML-RPC faults
        return [f"no ROS master answers ({type(error).__name__}: {error}): {MASTER_HINT}"]
    finally:
        socket.setdefaulttimeout(previous)
    present = {("topic", name) for name, _ in publishers}
    present |= {("service", name) for name, _ in services}
    problems: dict[str, list[str]] = {}
    for kind, name, fix in required_graph(robot_num):
        if (kind, name) not in present:
            problems.setdefault(fix, []).append(f"{kind} {name}")
    return [f"missing {', '.join(names)}: {fix}" for fix, names in problems.items()]


class FrankapyRobot(Robot):
    """A Franka Panda + Franka Hand driven through ``frankapy.FrankaArm``.

    Args:
        clock: the episode clock that robot times are mapped onto.
        workspace_m: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)) every move target must
            lie strictly inside (the protocol's workspace).
        motions: (field, displacement_m, duration_s) of the protocol's moves, checked at
            connect against the chosen skill's limits so nothing moves when one is refused.
        connect_timeout_s: how long to wait for the Control PC's ROS names and servers.
        rosnode_name: the base of this process's node name (made unique per process).
        use_impedance: True (frankapy's default) runs the min-jerk path under Cartesian
            impedance; False runs the CartesianPoseSkill and its 0.1 × datasheet clamp.
        robot_num: the robot number the Control PC runs with (``start_control_pc.sh -r``).
    """

    name = "frankapy"

    def __init__(
        self,
        clock: Clock,
        *,
        workspace_m: Sequence[Sequence[float]] = VIRTUAL_WALLS_M,
        motions: Sequence[tuple[str, Sequence[float], float]] = (),
        connect_timeout_s: float = 30.0,
        rosnode_name: str = "visclab_recorder",
        use_impedance: bool = True,
        robot_num: int = 1,
    ) -> None:
        self._clock = clock
        self._workspace_m = workspace_m
        self._motions = list(motions)
        self._connect_timeout_s = connect_timeout_s
        self._rosnode_name = rosnode_name
        self._use_impedance = use_impedance
        self._robot_num = robot_num
        self._arm: Any = None
        self._rigid_transform: Any = None
        self._state_service: Any = None
        self._subscriber: Any = None
        self._lock = threading.Lock()
        self._gripper_widths: deque[tuple[float, float]] = deque(maxlen=256)
        self._arm_busy = False
        self._skill_error: str | None = None
        self._plan: dict[str, Any] | None = None
        self._gripper_cmd: dict[str, Any] | None = None
        self._grasped = False
        self._commanded_force_n = 0.0
        self._last_robot_time_s: float | None = None
        self._last_new_state_s = 0.0
        self._clock_offset_ns: int | None = None
        self._last_sample: RobotStateSample | None = None
        self._last_gripper_key: tuple[float, bool, float] | None = None
        self._gripper_changed_ns = 0
        self._stop_thread: threading.Thread | None = None
        self.last_achieved_m: tuple[float, float, float] | None = None
        """Measured displacement of the last finished move (m, base frame)."""

    @property
    def skill_limits(self) -> SkillLimits:
        return IMPEDANCE_MIN_JERK if self._use_impedance else CARTESIAN_POSE_SKILL

    # -- lifecycle --------------------------------------------------------------------------

    def connect(self) -> None:
        if self._arm is not None:
            return
        problems = [
            p
            for field, d, t in self._motions
            for p in motion_violations(field, d, t, self.skill_limits)
        ]
        if problems:
            raise CollectionError(
                "the protocol's moves do not fit the frankapy skill visclab would run: "
                + "; ".join(problems)
            )
        try:
            import actionlib
            import frankapy
            import rosgraph
            import rospy
            from autolab_core import RigidTransform
            from franka_gripper.msg import GraspAction, HomingAction, MoveAction, StopAction
            from franka_interface_msgs.msg import ExecuteSkillAction
            from franka_interface_msgs.srv import GetCurrentRobotStateCmd
            from sensor_msgs.msg import JointState
        except ImportError as error:
            raise CollectionError(f"{INSTALL_HINT} (import failed: {error})") from None
        if threading.current_thread() is not threading.main_thread():
            raise CollectionError(
                "the frankapy robot must be connected from the main thread (frankapy sets a "
                "SIGINT handler while it connects)"
            )
        self._rigid_transform = RigidTransform
        deadline = time.monotonic() + self._connect_timeout_s
        self._wait_for_control_pc(rosgraph, deadline)
        try:
            rospy.init_node(self._rosnode_name, anonymous=True, disable_signals=True)
        except rospy.ROSException as error:
            raise CollectionError(f"could not start visclab's ROS node: {error}") from None
        n = self._robot_num
        actions = [
            (f"/execute_skill_action_server_node_{n}/execute_skill", ExecuteSkillAction),
            (f"/franka_gripper_{n}/homing", HomingAction),
            (f"/franka_gripper_{n}/move", MoveAction),
            (f"/franka_gripper_{n}/grasp", GraspAction),
            (f"/franka_gripper_{n}/stop", StopAction),
        ]
        for ns, spec in actions:
            left_s = max(deadline - time.monotonic(), 0.01)
            if not actionlib.SimpleActionClient(ns, spec).wait_for_server(
                rospy.Duration.from_sec(left_s)
            ):
                raise CollectionError(
                    f"the action server {ns} did not answer within {self._connect_timeout_s:g} s: "
                    "check the Control PC (start_control_pc.sh) and that ROS_IP/ROS_HOSTNAME "
                    "let the two machines reach each other"
                )
        arm = self._build_arm(frankapy)
        state_name = f"/get_current_robot_state_server_node_{n}/get_current_robot_state_server"
        self._state_service = rospy.ServiceProxy(state_name, GetCurrentRobotStateCmd)
        topic = f"/franka_gripper_{n}/joint_states"
        self._subscriber = rospy.Subscriber(
            topic, JointState, self._on_gripper_state, queue_size=10
        )
        deadline = time.monotonic() + GRIPPER_MESSAGE_TIMEOUT_S
        while self._latest_width() is None:
            if time.monotonic() > deadline:
                self._subscriber.unregister()
                raise CollectionError(
                    f"no message on {topic} within {GRIPPER_MESSAGE_TIMEOUT_S:g} s: check the "
                    "franka_gripper node on the Control PC and that the Franka Hand is on"
                )
            time.sleep(0.01)
        self._last_new_state_s = time.monotonic()
        self._clock_offset_ns = None
        try:
            self._calibrate_clock()
        except Exception as error:  # the service answered frankapy's wait, then failed
            self._subscriber.unregister()
            raise CollectionError(
                f"the robot-state service failed while visclab read the robot's clock: "
                f"{type(error).__name__}: {error}; check franka_ros_interface on the Control PC"
            ) from None
        self._arm = arm

    def _build_arm(self, frankapy: Any) -> Any:
        """``FrankaArm`` on visclab's node, with visclab's signal handlers put back."""
        saved = {sig: signal.getsignal(sig) for sig in RESTORED_SIGNALS}
        try:
            return frankapy.FrankaArm(robot_num=self._robot_num, init_node=False)
        except SystemExit:  # frankapy's SIGINT handler: the user pressed Ctrl-C
            raise KeyboardInterrupt from None
        except Exception as error:
            raise CollectionError(
                f"frankapy could not connect: {type(error).__name__}: {error}; check the Control "
                "PC, the robot's user stop (released, robot unlocked in Desk) and the ROS master"
            ) from None
        finally:
            for sig, handler in saved.items():
                if handler is not None:
                    signal.signal(sig, handler)

    def _wait_for_control_pc(self, rosgraph: Any, deadline: float) -> None:
        while True:
            problems = control_pc_problems(rosgraph, self._robot_num, f"/{self._rosnode_name}")
            if not problems:
                return
            if time.monotonic() >= deadline:
                raise CollectionError(
                    f"the Control PC is not ready after {self._connect_timeout_s:g} s: "
                    + "; ".join(problems)
                )
            time.sleep(0.2)

    def _on_gripper_state(self, message: Any) -> None:
        """rospy's thread: the franka_gripper node's finger positions (each half the width)."""
        width_m = float(message.position[0]) + float(message.position[1])
        with self._lock:
            self._gripper_widths.append((time.monotonic(), width_m))

    def _latest_width(self) -> float | None:
        with self._lock:
            return self._gripper_widths[-1][1] if self._gripper_widths else None

    def disconnect(self) -> None:
        if self._arm is not None:
            self.stop()
            self.wait_until_stopped(STOP_TIMEOUT_S)
        if self._subscriber is not None:
            self._subscriber.unregister()
            self._subscriber = None
        self._arm = None

    @property
    def is_connected(self) -> bool:
        return self._arm is not None

    def _require(self) -> Any:
        if self._arm is None:
            raise RobotError("the frankapy robot is not connected; call connect() first")
        if self._stop_thread is not None and not self.wait_until_stopped(STOP_TIMEOUT_S):
            raise self._stuck_stop()
        return self._arm

    def _stuck_stop(self) -> CollectionError:
        return CollectionError(
            f"the robot is still stopping after {STOP_TIMEOUT_S:g} s (frankapy's stop_skill "
            "waits for the skill's result with no timeout): check the arm, press the user stop "
            "if it moves, and restart franka_interface on the Control PC before recording again"
        )

    # -- commands ---------------------------------------------------------------------------

    def _call(self, what: str, function: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Call frankapy; its exceptions (ValueError, AssertionError, FrankaArm*) become
        RobotError with the reason."""
        try:
            return function(*args, **kwargs)
        except Exception as error:
            raise RobotError(f"frankapy {what} failed: {type(error).__name__}: {error}") from error

    def home(self) -> None:
        arm = self._require()
        self._call("reset_joints", arm.reset_joints, block=False)
        self._start_arm(None)

    def _start_arm(self, plan: dict[str, Any] | None) -> None:
        self._arm_busy = True
        self._skill_error = None
        self._plan = plan

    def grasp(self, width_m: float, force_n: float, speed_m_s: float) -> None:
        arm = self._require()
        self._call(
            "goto_gripper (grasp)",
            arm.goto_gripper,
            float(width_m),
            grasp=True,
            speed=float(speed_m_s),
            force=float(force_n),
            block=False,
        )
        self._commanded_force_n = float(force_n)
        self._start_gripper("grasp", width_m)

    def open_gripper(self, width_m: float, speed_m_s: float) -> None:
        arm = self._require()
        self._call(
            "goto_gripper (open)",
            arm.goto_gripper,
            float(width_m),
            speed=float(speed_m_s),
            block=False,
        )
        self._commanded_force_n = 0.0
        self._start_gripper("open", width_m)

    def _start_gripper(self, kind: str, width_m: float) -> None:
        self._grasped = False
        start = self._latest_width()
        self._gripper_cmd = {
            "kind": kind,
            "width_m": float(width_m),
            "t0": time.monotonic(),
            "start_m": start,
            "moved": start is not None and abs(start - width_m) <= GRIPPER_MOVED_M,
        }

    def move_linear(
        self,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str = "minimum_jerk",
    ) -> None:
        if profile != "minimum_jerk":
            raise RobotError(f"frankapy moves only with minimum-jerk timing, not {profile!r}")
        problems = motion_violations("move", displacement_m, duration_s, self.skill_limits)
        arm = self._require()
        pose = self._call("get_pose", arm.get_pose)  # franka_tool → world: what goto_pose takes
        joints = self._call("get_joints", arm.get_joints)
        start = np.asarray(pose.translation, dtype=float)
        target = start + np.asarray(displacement_m, dtype=float)
        problems += pose_violations(
            "move target", target.tolist(), self._workspace_m, "protocol workspace"
        )
        problems += pose_violations("move target", target.tolist())
        frames = panda_frame_positions(joints)
        problems += runtime_wall_violations("current pose", frames)
        shifted = {name: frames[name] + (target - start) for name in ("joint6", "joint7", "flange")}
        problems += runtime_wall_violations("move target", shifted)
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
            duration=float(duration_s),
            use_impedance=self._use_impedance,
            block=False,
            ignore_errors=False,
        )
        self._start_arm({"start": start, "target": target})

    def _poll_skill(self) -> None:
        """One status poll; a seen error is kept (it clears ~100 ms after a reflex)."""
        try:
            done = bool(self._arm.is_skill_done(ignore_errors=False))
        except Exception as error:
            if self._skill_error is None:
                self._skill_error = f"{type(error).__name__}: {error}"
            return
        if done:
            self._arm_busy = False

    def is_motion_done(self) -> bool:
        self._require()
        if self._arm_busy:
            self._poll_skill()
        if self._skill_error is not None:
            error, self._skill_error = self._skill_error, None
            self._arm_busy, self._plan = False, None
            raise RobotError(f"the skill reported an error: {error}")
        if self._arm_busy:
            return False
        if self._plan is not None:
            self._check_arrival(self._plan)
            self._plan = None
        return self._gripper_done()

    def _check_arrival(self, plan: dict[str, Any]) -> None:
        pose = self._call("get_pose", self._arm.get_pose)
        position = np.asarray(pose.translation, dtype=float)
        achieved = position - plan["start"]
        self.last_achieved_m = (float(achieved[0]), float(achieved[1]), float(achieved[2]))
        planned = plan["target"] - plan["start"]
        miss_m = float(np.linalg.norm(plan["target"] - position))
        tolerance_m = max(ARRIVAL_TOLERANCE_M, ARRIVAL_TOLERANCE_FRACTION * np.linalg.norm(planned))
        if miss_m > tolerance_m:
            raise RobotError(
                f"the move ended {miss_m:.3f} m from its target (moved "
                f"{np.linalg.norm(achieved):.3f} m of {np.linalg.norm(planned):.3f} m; tolerance "
                f"{tolerance_m:.3f} m): a reflex franka-interface recovered from, a runtime wall "
                "or an obstacle stopped it"
            )

    def _gripper_done(self) -> bool:
        command = self._gripper_cmd
        if command is None:
            return True
        now_s = time.monotonic()
        elapsed_s = now_s - command["t0"]
        with self._lock:
            window = [w for t, w in self._gripper_widths if t >= now_s - GRIPPER_SETTLE_WINDOW_S]
            covered = bool(self._gripper_widths) and self._gripper_widths[0][0] <= (
                now_s - GRIPPER_SETTLE_WINDOW_S
            )
            latest = self._gripper_widths[-1][1] if self._gripper_widths else None
        start, target = command["start_m"], command["width_m"]
        if not command["moved"] and latest is not None:
            toward = abs(start - target) - abs(latest - target) if start is not None else 0.0
            command["moved"] = toward >= GRIPPER_MOVED_M or abs(latest - target) <= GRIPPER_MOVED_M
        settled = (
            command["moved"]
            and elapsed_s >= GRIPPER_MIN_TIME_S
            and covered
            and len(window) >= 2
            and max(window) - min(window) < GRIPPER_SETTLE_TOLERANCE_M
        )
        if not settled:
            if elapsed_s >= GRIPPER_TIMEOUT_S:
                self._gripper_cmd = None
                what = "settle" if command["moved"] else "move"
                raise RobotError(
                    f"the gripper did not {what} within {GRIPPER_TIMEOUT_S:g} s of the "
                    f"{command['kind']} command (width {self._latest_width()} m)"
                )
            return False
        self._gripper_cmd = None
        width_m = window[-1]
        if command["kind"] == "grasp":
            self._grasped = width_m > command["width_m"] + GRASP_MIN_GAP_M
        elif abs(width_m - command["width_m"]) > OPEN_TOLERANCE_M:
            raise RobotError(
                f"the gripper stopped at {width_m * 1000:.1f} mm instead of opening to "
                f"{command['width_m'] * 1000:.1f} mm (blocked, or the gripper action failed)"
            )
        return True

    def stop(self) -> None:
        """Start stopping on a background thread and return at once: the skill is
        cancelled; the gripper is stopped only while a gripper command runs, since a stop
        releases whatever the fingers hold."""
        arm = self._arm
        if arm is None or (self._stop_thread is not None and self._stop_thread.is_alive()):
            return
        names = ["stop_skill"]
        if self._gripper_cmd is not None:
            names.append("stop_gripper")
            self._grasped = False
        self._arm_busy = False
        self._plan = None
        self._gripper_cmd = None

        def run() -> None:
            for name in names:
                try:
                    getattr(arm, name)()
                except Exception:  # stopping must never raise; the caller handles a fault
                    continue

        self._stop_thread = threading.Thread(target=run, name="frankapy-stop", daemon=True)
        self._stop_thread.start()

    def is_stop_done(self) -> bool:
        thread = self._stop_thread
        if thread is None or not thread.is_alive():
            self._stop_thread = None
            return True
        return False

    def wait_until_stopped(self, timeout_s: float) -> bool:
        thread = self._stop_thread
        if thread is not None:
            thread.join(timeout_s)
        return self.is_stop_done()

    def read_state(self) -> RobotStateSample:
        if self._arm is None:
            raise RobotError("the frankapy robot is not connected; call connect() first")
        try:
            message = self._state_service().robot_state
        except Exception as error:
            raise RobotError(
                f"the robot-state service failed: {type(error).__name__}: {error}"
            ) from error
        if self._arm_busy:
            self._poll_skill()
        now_s = time.monotonic()
        width_m = self._latest_width()
        width_m = 0.0 if width_m is None else width_m
        grasped = self._grasped and self._gripper_cmd is None
        gripper_key = (width_m, grasped, self._commanded_force_n)
        robot_time_s = float(message.robot_time)
        if robot_time_s == self._last_robot_time_s:
            if now_s - self._last_new_state_s > STALE_STATE_S:
                raise RobotError(
                    f"no new robot state for {now_s - self._last_new_state_s:.2f} s (robot time "
                    f"stuck at {robot_time_s:.3f} s): franka_interface stopped writing states"
                )
            if gripper_key == self._last_gripper_key and self._last_sample is not None:
                return self._last_sample
        else:
            self._last_robot_time_s = robot_time_s
            self._last_new_state_s = now_s
        previous = self._last_gripper_key
        gripper_changed = previous is not None and gripper_key[1:] != previous[1:]
        if gripper_changed:
            self._gripper_changed_ns = self._clock.now_ns()
        self._last_gripper_key = gripper_key
        sample = self._sample(message, robot_time_s, width_m, grasped, gripper_changed)
        self._last_sample = sample
        return sample

    def _calibrate_clock(self) -> None:
        """Map robot time onto the episode clock: the offset is the smallest seen between
        the clock's reading and the robot time over :data:`CLOCK_CALIBRATION_READS` reads
        (the fastest delivery), so the service round trip and its jitter stay out of the
        stamps. It is kept for the connection: the two clocks drift by parts per million."""
        offsets = []
        for _ in range(CLOCK_CALIBRATION_READS):
            message = self._state_service().robot_state
            offsets.append(self._clock.now_ns() - round(float(message.robot_time) * 1e9))
            time.sleep(0.002)
        self._clock_offset_ns = min(offsets)

    def _episode_time_ns(self, robot_time_s: float, gripper_changed: bool) -> int:
        """The robot time on the episode clock. A sample whose gripper fields changed
        (they are visclab's knowledge at the reading, not the robot's at its time) is
        stamped no earlier than the change, so it never lands before the event that
        announced it; stamps always increase."""
        if self._clock_offset_ns is None:
            self._calibrate_clock()
        stamp = round(robot_time_s * 1e9) + int(self._clock_offset_ns or 0)
        if gripper_changed:
            stamp = max(stamp, self._gripper_changed_ns)
        last = self._last_sample.time_ns if self._last_sample is not None else None
        return stamp if last is None or stamp > last else last + 1

    def _sample(
        self, message: Any, robot_time_s: float, width_m: float, grasped: bool, changed: bool
    ) -> RobotStateSample:
        pose = np.asarray(message.O_T_EE, dtype=float).reshape(4, 4).T  # column-major
        translation = pose[:3, 3]
        x, y, z, w = matrix_to_quaternion(pose[:3, :3])
        # libfranka: what the robot exerts on its environment; the log: the load on the robot
        wrench = -np.asarray(message.O_F_ext_hat_K, dtype=float)
        external_nm = -np.asarray(message.tau_ext_hat_filtered, dtype=float)
        return RobotStateSample(
            time_ns=self._episode_time_ns(robot_time_s, changed),
            joint_positions_rad=tuple(float(v) for v in message.q),
            joint_velocities_rad_s=tuple(float(v) for v in message.dq),
            joint_efforts_nm=tuple(float(v) for v in external_nm),
            finger_positions_m=(width_m / 2.0, width_m / 2.0),
            ee_position_m=(float(translation[0]), float(translation[1]), float(translation[2])),
            ee_orientation_xyzw=(x, y, z, w),
            ee_force_n=(float(wrench[0]), float(wrench[1]), float(wrench[2])),
            ee_torque_nm=(float(wrench[3]), float(wrench[4]), float(wrench[5])),
            gripper_width_m=width_m,
            grasp_force_n=self._commanded_force_n if grasped else 0.0,
            grasped=grasped,
        )
