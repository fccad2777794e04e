"""A simulated Control PC: franka-interface, franka_ros_interface and franka_gripper as
frankapy meets them, over the ROS 1 stand-in.

It decodes each skill goal with frankapy's own protobuf modules and runs the trajectory
frankapy sent. Every rule cites ``franka-interface@c18b96e`` (``FI`` below: paths under
``franka-interface/src/``, ``FRI``: under ``catkin_ws/src/franka_ros_interface/src/``) or
``franka_ros@c11f000`` (``franka_gripper``). What it does not model: joint impedance,
contact termination, dynamic skills, the robot's own reflexes (collision thresholds) and
joint dynamics; the hand's translation is integrated on one mass (:data:`HAND_MASS_KG`,
an assumed apparent mass of a Panda's hand, not a cited figure) under the Cartesian
impedance law, with the joint-torque clamps mapped through the Jacobian.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import actionlib
import numpy as np
import rospy
from franka_gripper.msg import (
    GraspAction,
    GraspResult,
    HomingAction,
    HomingResult,
    MoveAction,
    MoveResult,
    StopAction,
    StopResult,
)
from franka_interface_msgs.msg import (
    ExecuteSkillAction,
    ExecuteSkillResult,
    FrankaInterfaceStatus,
    RobotState,
)
from franka_interface_msgs.srv import GetCurrentFrankaInterfaceStatusCmd, GetCurrentRobotStateCmd
from frankapy.franka_interface_common_definitions import (
    SkillType,
    TerminationHandlerType,
    TrajectoryGeneratorType,
)
from frankapy.proto import (
    CartesianImpedanceFeedbackControllerMessage,
    JointTrajectoryGeneratorMessage,
    PoseThresholdMessage,
    PoseTrajectoryGeneratorMessage,
)
from sensor_msgs.msg import JointState

from visclab.robot_model.kinematics import jacobian, link_poses
from visclab.robot_model.panda import TCP_LINK
from visclab.robot_model.safety import (
    RUNTIME_WALL_FRAMES,
    RUNTIME_WALL_PLANES,
    panda_frame_positions,
)

GRAVITY_M_S2 = 9.81
HAND_MASS_KG = 3.0
LOADED_STALE_STATE_S = 1.5
"""The backend's stale-state threshold beside this Control PC. It is Python threads
sharing two cores with the test suite's other worker: its robot time was seen to stall
0.9 s, far longer than franka_interface's 0.1 s (the staleness test sets that back)."""
CONTROL_PERIOD_S = 0.001  # libfranka's 1 kHz control loop
MAX_JOINT_TORQUES_NM = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
MAX_JOINT_ROTATUMS_NM_S = np.full(7, 1000.0)
TORQUE_SAFETY_FACTOR = 0.1  # FI include/franka-interface/skills/impedance_control_skill.h:26,33-34
DEFAULT_TRANSLATIONAL_STIFFNESS_N_M = 600.0  # FI .../cartesian_impedance_feedback_controller.h:27
FRANKAPY_HOME_JOINTS = np.array(
    [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]
)
GRIPPER_MAX_WIDTH_M = 0.08


def min_jerk(fraction: float) -> float:
    """FI trajectory_generator/min_jerk_pose_trajectory_generator.cpp: 10t³ − 15t⁴ + 6t⁵."""
    t = min(max(fraction, 0.0), 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


@dataclass
class Scene:
    """What the simulated world puts in the hand and around it."""

    object_width_m: float | None = 0.06
    """The width of what lies between the fingers (None: nothing)."""
    object_mass_kg: float = 0.5
    gripper_speed_limit_m_s: float = 0.1
    gripper_start_delay_s: float = 0.0
    """Tests: how long a gripper action waits before the fingers move."""
    answers_preempt: bool = True
    """Tests: False makes the skill server ignore a cancel (a stop that never ends)."""
    gripper_servers_reachable: bool = True
    """Tests: False registers the gripper's action topics but never answers on them (a
    ROS_IP/ROS_HOSTNAME misconfiguration: the names show, the connections fail)."""


@dataclass
class Skill:
    """One decoded goal, as franka-interface runs it."""

    skill_type: int
    description: str
    generator: int
    termination: int
    run_time_s: float
    buffer_time_s: float
    goal_position_m: np.ndarray | None = None
    goal_joints_rad: np.ndarray | None = None
    stiffness_n_m: np.ndarray = field(
        default_factory=lambda: np.full(3, DEFAULT_TRANSLATIONAL_STIFFNESS_N_M)
    )
    position_thresholds_m: np.ndarray = field(default_factory=lambda: np.full(3, 1e-4))
    preempted: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    received_s: float = 0.0
    started_s: float | None = None
    ended_s: float | None = None
    path: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)
    """(robot time s, executed TCP m, planned TCP m) at every control step it ran."""


def decode(goal: Any) -> Skill:
    """The skill a goal describes, decoded with frankapy's protobuf messages."""
    generator = goal.trajectory_generator_type
    data = bytes(goal.trajectory_generator_param_data)
    skill = Skill(
        goal.skill_type,
        goal.skill_description,
        generator,
        goal.termination_handler_type,
        run_time_s=0.0,
        buffer_time_s=0.0,
    )
    if generator == TrajectoryGeneratorType.MinJerkPoseTrajectoryGenerator:
        message = PoseTrajectoryGeneratorMessage()
        message.ParseFromString(data)
        skill.run_time_s = message.run_time
        skill.goal_position_m = np.array(message.position, dtype=float)
    elif generator == TrajectoryGeneratorType.MinJerkJointTrajectoryGenerator:
        message = JointTrajectoryGeneratorMessage()
        message.ParseFromString(data)
        skill.run_time_s = message.run_time
        skill.goal_joints_rad = np.array(message.joints, dtype=float)
    else:
        raise NotImplementedError(f"trajectory generator {generator} is not simulated")
    if goal.termination_handler_type == TerminationHandlerType.FinalPoseTerminationHandler:
        thresholds = PoseThresholdMessage()
        thresholds.ParseFromString(bytes(goal.termination_handler_param_data))
        skill.buffer_time_s = thresholds.buffer_time
        if len(thresholds.position_thresholds) == 3:
            skill.position_thresholds_m = np.array(thresholds.position_thresholds)
    elif goal.termination_handler_param_data:
        # Final-joint and time handlers: the buffer time is the first field of each message
        from frankapy.proto import JointThresholdMessage

        thresholds = JointThresholdMessage()
        thresholds.ParseFromString(bytes(goal.termination_handler_param_data))
        skill.buffer_time_s = thresholds.buffer_time
    if goal.skill_type == SkillType.ImpedanceControlSkill and goal.feedback_controller_param_data:
        impedance = CartesianImpedanceFeedbackControllerMessage()
        impedance.ParseFromString(bytes(goal.feedback_controller_param_data))
        if len(impedance.translational_stiffnesses) == 3:
            skill.stiffness_n_m = np.array(impedance.translational_stiffnesses, dtype=float)
    return skill


class ControlPC:
    """The Control PC of robot ``robot_num``; :meth:`start` brings its nodes up."""

    def __init__(self, robot_num: int = 1, scene: Scene | None = None) -> None:
        self.robot_num = robot_num
        self.scene = scene or Scene()
        self.lock = threading.RLock()
        self.q = FRANKAPY_HOME_JOINTS.copy()
        pose = link_poses(self.q)[TCP_LINK]
        self.rotation = pose[:3, :3].copy()
        self.x = pose[:3, 3].copy()
        self.v = np.zeros(3)
        self.force_on_hand_n = np.zeros(3)
        self.torques = np.zeros(7)
        self._started_s = time.monotonic()
        self._step_time_s: float | None = None
        self._jacobian = jacobian(self.q)
        self._pinv = np.linalg.pinv(self._jacobian)
        self._force_map = np.linalg.pinv(self._jacobian[:3].T)
        """The robot time of the last control step while a skill runs: a state and its
        time belong together, as libfranka's do."""
        self.skills: list[Skill] = []
        self._queued: Skill | None = None
        self._running: Skill | None = None
        self.error_description = ""
        self.is_ready = True
        self.errors: list[str] = []
        # gripper
        self.width_m = GRIPPER_MAX_WIDTH_M
        self.read_width_m = self.width_m
        self.grasped = False
        self.gripper_target_m: float | None = None
        self.gripper_speed_m_s = 0.0
        self.gripper_stop = threading.Event()
        self.gripper_commands: list[tuple[str, float]] = []
        self._threads: list[threading.Thread] = []
        self._halt = threading.Event()
        self.state_message: Any = None
        self.frozen = threading.Event()
        """Tests: set to stop franka_interface writing new states (a stalled Control PC)."""

    # -- bring-up ---------------------------------------------------------------------------

    def start(self) -> ControlPC:
        n = self.robot_num
        master = rospy.MASTER
        self.nodes = [
            f"/execute_skill_action_server_node_{n}",
            f"/get_current_robot_state_server_node_{n}",
            f"/get_current_franka_interface_status_server_node_{n}",
            f"/robot_state_publisher_node_{n}",
            f"/franka_gripper_{n}",
        ]
        for node in self.nodes:
            master.register_node(node, lambda reason, node=node: master.drop_node(node))
        self._publish_state()
        master.register_service(
            f"/get_current_robot_state_server_node_{n}/get_current_robot_state_server",
            self.nodes[1],
            self._robot_state_service,
        )
        master.register_service(
            f"/get_current_franka_interface_status_server_node_{n}/"
            "get_current_franka_interface_status_server",
            self.nodes[2],
            self._status_service,
        )
        self.skill_server = actionlib.SimpleActionServer(
            f"/execute_skill_action_server_node_{n}/execute_skill",
            ExecuteSkillAction,
            self._execute_skill,
            node=self.nodes[0],
        )
        g = f"/franka_gripper_{n}"
        actions = ("homing", "move", "grasp", "stop")
        if not self.scene.gripper_servers_reachable:
            for name in actions:
                master.advertise(f"{g}/{name}/status", self.nodes[4])
        self.gripper_servers = (
            {}
            if not self.scene.gripper_servers_reachable
            else {
                name: actionlib.SimpleActionServer(
                    f"{g}/{name}",
                    spec,
                    lambda goal, name=name: self._gripper_action(name, goal),
                    node=self.nodes[4],
                )
                for name, spec in (
                    ("homing", HomingAction),
                    ("move", MoveAction),
                    ("grasp", GraspAction),
                    ("stop", StopAction),
                )
            }
        )
        master.advertise(f"{g}/joint_states", self.nodes[4])
        for target, name in (
            (self._run_loop, "run_loop"),
            (self._state_publisher, "robot_state_publisher"),
            (self._gripper_read, "gripper_read"),
            (self._gripper_publish, "gripper_publish"),
        ):
            thread = threading.Thread(target=target, daemon=True, name=f"control_pc.{name}")
            thread.start()
            self._threads.append(thread)
        return self

    def shutdown(self) -> None:
        """Everything on the Control PC stops (its nodes leave the master)."""
        self._halt.set()
        self.skill_server.stop()
        for server in self.gripper_servers.values():
            server.stop()
        for node in self.nodes:
            rospy.MASTER.drop_node(node)
        for thread in self._threads:
            thread.join(1.0)

    def robot_time_s(self) -> float:
        """The robot's own clock, whole milliseconds since it started: it runs whether or
        not a skill does (FI run_loop.cpp:356-370 reads the state between skills too)."""
        return round(time.monotonic() - self._started_s, 3)

    # -- franka_ros_interface ---------------------------------------------------------------

    def _robot_state_service(self, request: Any) -> Any:
        """FRI get_current_robot_state_server.cpp: the last message of the 100 Hz topic."""
        return GetCurrentRobotStateCmd._response_class(robot_state=self.state_message)

    def _status_service(self, request: Any) -> Any:
        with self.lock:
            status = FrankaInterfaceStatus(
                is_ready=self.is_ready, error_description=self.error_description, is_fresh=True
            )
        return GetCurrentFrankaInterfaceStatusCmd._response_class(franka_interface_status=status)

    def _state_publisher(self) -> None:
        """FRI robot_state_publisher.cpp:8-13: the robot state at 100 Hz."""
        rate = 0.01
        next_s = time.monotonic()
        while not self._halt.is_set():
            next_s += rate
            if not self.frozen.is_set():
                self._publish_state()
            self._halt.wait(max(next_s - time.monotonic(), 0.0))

    def _publish_state(self) -> None:
        with self.lock:
            pose = np.eye(4)
            pose[:3, :3] = self.rotation
            pose[:3, 3] = self.x
            jac = jacobian(self.q)
            dq = np.linalg.pinv(jac[:3]) @ self.v
            # libfranka's sign: the wrench the robot exerts on its environment
            wrench_robot = np.concatenate([-self.force_on_hand_n, np.zeros(3)])
            message = RobotState(
                O_T_EE=pose.T.reshape(-1).tolist(),  # column-major, as libfranka
                O_T_EE_d=pose.T.reshape(-1).tolist(),
                q=self.q.tolist(),
                q_d=self.q.tolist(),
                dq=dq.tolist(),
                tau_J=(self.torques + self._gravity_torques()).tolist(),
                tau_ext_hat_filtered=(jac[:3].T @ -self.force_on_hand_n).tolist(),
                O_F_ext_hat_K=wrench_robot.tolist(),
                robot_mode=RobotState.ROBOT_MODE_MOVE
                if self._running
                else (RobotState.ROBOT_MODE_IDLE),
                robot_time=self.robot_time_s() if self._step_time_s is None else self._step_time_s,
                is_fresh=True,
            )
            message.header.stamp = rospy.Time.now()
            self.state_message = message

    def _gravity_torques(self) -> np.ndarray:
        """A stand-in for the model's gravity torques: tau_J includes gravity (libfranka)."""
        return np.array([0.0, -20.0, 0.0, 15.0, 0.0, 2.0, 0.0])

    def _execute_skill(self, goal: Any) -> None:
        """FRI execute_skill_action_server.cpp:16-101, polling at 10 Hz (``:9``, ``:18``)."""
        server = self.skill_server
        period_s = 0.1
        with self.lock:
            if not self.is_ready:  # :20-24
                server.set_aborted(ExecuteSkillResult())
                return
            skill = decode(goal)
            skill.received_s = time.monotonic()
            self.skills.append(skill)
            self._queued = skill
        while not skill.done.is_set():
            self._halt.wait(period_s)
            with self.lock:
                ready = self.is_ready
            if not ready:  # :37-41
                server.set_aborted(ExecuteSkillResult())
                return
            if server.is_preempt_requested() and self.scene.answers_preempt:  # :42-47
                skill.preempted.set()
                server.set_preempted(ExecuteSkillResult())
                return
        server.set_succeeded(ExecuteSkillResult())

    # -- franka-interface's run loop --------------------------------------------------------

    def _run_loop(self) -> None:
        """FI run_loop.cpp:477-526: a new skill is picked up on the next pass of a loop that
        sleeps 100 ms a pass (``:521-526``), then runs at 1 kHz until its termination
        handler says done; a virtual-wall hit throws (``:140-142``) and runs error
        recovery (``:528-591``), and the error clears on the next pass (``:481``)."""
        while not self._halt.is_set():
            with self.lock:
                skill, self._queued = self._queued, None
            if skill is not None:
                self._halt.wait(0.1)  # the pass that starts it ends with the 100 ms sleep
                self._run_skill(skill)
            self._halt.wait(0.1)

    def _run_skill(self, skill: Skill) -> None:
        with self.lock:
            self._running = skill
            skill.started_s = time.monotonic()
            start_x = self.x.copy()
            start_q = self.q.copy()
        t = 0.0
        wall_start = time.monotonic()
        robot_start_s = self.robot_time_s()
        error = ""
        while not self._halt.is_set():
            target_wall = wall_start + t
            delay = target_wall - time.monotonic()
            if delay > 0:
                self._halt.wait(delay)
            with self.lock:
                self._jacobian = jacobian(self.q)  # once per 5 ms: the arm moves < 3 mm
                self._pinv = np.linalg.pinv(self._jacobian)
                self._force_map = np.linalg.pinv(self._jacobian[:3].T)
                for _ in range(5):
                    t += CONTROL_PERIOD_S
                    planned = self._step(skill, t, start_x, start_q)
                    self._step_time_s = round(robot_start_s + t, 3)
                    skill.path.append((self._step_time_s, self.x.copy(), planned))
                    if self._terminated(skill, t):
                        break
                else:
                    if not self._wall_hit():  # every 5 ms here (< 3 mm of travel), 1 ms there
                        continue
                    error = "Robot is in collision with virtual walls!"
                break
        with self.lock:
            self._running = None
            self._step_time_s = None
            skill.ended_s = time.monotonic()
            self.v[:] = 0.0  # idle: libfranka holds the arm still between motions
            skill.done.set()
            if error:
                self.errors.append(error)
                self.is_ready, self.error_description = False, error  # run_loop.cpp:534
        if error:
            self._halt.wait(0.1)  # recovery, then "some time to react" (run_loop.cpp:582)
            with self.lock:
                self.is_ready, self.error_description = True, ""  # run_loop.cpp:481

    def _step(self, skill: Skill, t: float, start_x: np.ndarray, start_q: np.ndarray) -> Any:
        """One 1 ms control step; returns the planned TCP position."""
        fraction = min_jerk(t / skill.run_time_s) if skill.run_time_s > 0 else 1.0
        if skill.goal_joints_rad is not None:  # joint skills follow their plan exactly
            self.q = start_q + (skill.goal_joints_rad - start_q) * fraction
            pose = link_poses(self.q)[TCP_LINK]
            previous = self.x.copy()
            self.x = pose[:3, 3].copy()
            self.rotation = pose[:3, :3].copy()
            self.v = (self.x - previous) / CONTROL_PERIOD_S
            self.force_on_hand_n = self._load_on_hand()
            return self.x.copy()
        planned = start_x + (skill.goal_position_m - start_x) * fraction
        # FI feedback_controller/cartesian_impedance_feedback_controller.cpp:41-49, 105-109:
        # tau = Jᵀ(−K e − D J dq), D = 2√K, on the hand's velocity (not its error)
        stiffness = skill.stiffness_n_m
        damping = 2.0 * np.sqrt(stiffness)
        force_cmd = -stiffness * (self.x - planned) - damping * self.v
        jac = self._jacobian[:3]
        torques = jac.T @ force_cmd
        # FI skills/impedance_control_skill.cpp:17-39: clamp |tau| and its rate at 0.1 ×
        limit = MAX_JOINT_TORQUES_NM * TORQUE_SAFETY_FACTOR
        torques = np.clip(torques, -limit, limit)
        rate_limit = MAX_JOINT_ROTATUMS_NM_S * TORQUE_SAFETY_FACTOR * CONTROL_PERIOD_S
        torques = self.torques + np.clip(torques - self.torques, -rate_limit, rate_limit)
        self.torques = torques
        force_applied = self._force_map @ torques  # the force those torques make at the hand
        load = self._load_on_hand()
        mass = HAND_MASS_KG + (self.scene.object_mass_kg if self.grasped else 0.0)
        accel = (force_applied + load) / mass
        self.v = self.v + accel * CONTROL_PERIOD_S
        self.x = self.x + self.v * CONTROL_PERIOD_S
        self.force_on_hand_n = load - (
            self.scene.object_mass_kg * accel if self.grasped else np.zeros(3)
        )
        twist = np.concatenate([self.v, np.zeros(3)])  # the hand keeps its orientation
        self.q = self.q + self._pinv @ twist * CONTROL_PERIOD_S
        return planned

    def _load_on_hand(self) -> np.ndarray:
        """A held object's weight (no load model is set: run_loop.cpp:407-410)."""
        if not self.grasped:
            return np.zeros(3)
        return np.array([0.0, 0.0, -self.scene.object_mass_kg * GRAVITY_M_S2])

    def _wall_hit(self) -> bool:
        """FI termination_handler/termination_handler.cpp:27-45 (absolute plane distance)."""
        frames = panda_frame_positions(self.q)
        for name, margin in RUNTIME_WALL_FRAMES:
            for _, axis, coordinate in RUNTIME_WALL_PLANES:
                if abs(frames[name][axis] - coordinate) < margin:
                    return True
        return False

    def _terminated(self, skill: Skill, t: float) -> bool:
        """Pre-emption, time (termination_handler.cpp:21-25) and the final pose
        (final_pose_termination_handler.cpp:46-90)."""
        if skill.preempted.is_set():
            return True
        if t > skill.run_time_s + skill.buffer_time_s:
            return True
        if skill.goal_position_m is not None:
            error = np.abs(skill.goal_position_m - self.x)
            return bool(np.all(error < skill.position_thresholds_m))
        return False

    # -- franka_gripper ---------------------------------------------------------------------

    def _gripper_action(self, name: str, goal: Any) -> None:
        """franka_gripper's actions (franka_gripper.cpp): move, grasp, homing block until the
        fingers stop; stop halts them and releases a grasp (libfranka Gripper::stop)."""
        server = self.gripper_servers[name]
        result = {
            "homing": HomingResult,
            "move": MoveResult,
            "grasp": GraspResult,
            "stop": StopResult,
        }[name]
        self.gripper_commands.append((name, float(getattr(goal, "width", math.nan))))
        if name == "stop":
            self.gripper_stop.set()
            with self.lock:
                self.grasped = False
            server.set_succeeded(result(success=True))
            return
        self.gripper_stop.clear()
        if self._halt.wait(self.scene.gripper_start_delay_s):
            return
        speed = min(float(getattr(goal, "speed", 0.1)) or 0.1, self.scene.gripper_speed_limit_m_s)
        target = {"homing": GRIPPER_MAX_WIDTH_M}.get(name, float(getattr(goal, "width", 0.0)))
        with self.lock:
            self.grasped = False
        obstacle = self.scene.object_width_m
        while not self._halt.is_set():
            if self.gripper_stop.is_set() or server.is_preempt_requested():
                server.set_aborted(result(success=False, error="stopped"))
                return
            with self.lock:
                step = speed * 0.01
                closing = target < self.width_m
                nxt = (
                    max(target, self.width_m - step)
                    if closing
                    else min(target, self.width_m + step)
                )
                if closing and obstacle is not None and nxt <= obstacle:
                    self.width_m = obstacle
                    if name == "grasp":
                        inner, outer = goal.epsilon.inner, goal.epsilon.outer
                        ok = goal.width - inner <= obstacle <= goal.width + outer
                        self.grasped = ok
                        server.set_succeeded(
                            result(
                                success=ok,
                                error="" if ok else ("grasp failed: width outside epsilon"),
                            )
                        )
                    else:
                        server.set_aborted(result(success=False, error="blocked"))
                    return
                self.width_m = nxt
                if nxt == target:
                    success = name != "grasp" or (
                        goal.width - goal.epsilon.inner <= nxt <= goal.width + goal.epsilon.outer
                    )
                    server.set_succeeded(result(success=success))
                    return
            self._halt.wait(0.01)

    def _gripper_read(self) -> None:
        """franka_gripper_node.cpp:163-170: the gripper state is read at 10 Hz."""
        while not self._halt.wait(0.1):
            with self.lock:
                self.read_width_m = self.width_m

    def _gripper_publish(self) -> None:
        """franka_gripper_node.cpp:139-194: joint_states at publish_rate (config: 30 Hz)."""
        topic = f"/franka_gripper_{self.robot_num}/joint_states"
        while not self._halt.wait(1.0 / 30.0):
            with self.lock:
                half = self.read_width_m / 2.0
            message = JointState(
                position=[half, half], name=["panda_finger_joint1", "panda_finger_joint2"]
            )
            message.header.stamp = rospy.Time.now()
            rospy.MASTER.publish(topic, message)
