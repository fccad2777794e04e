"""The Control PC behind the fake frankapy: franka_interface, franka_ros_interface, the
franka_gripper node and the ROS master, simulated in wall time.

What it reproduces, and where the real behaviour is written (frankapy 4ba2872,
franka-interface c18b96e; a file the index only holds at another commit says so):

* Skills. ``goto_pose(use_impedance=True)`` follows the min-jerk path; with
  ``use_impedance=False`` the CartesianPoseSkill clamps each axis to 0.1 × the datasheet:
  0.17 m/s, 1.3 m/s², 650 m/s³ (``cartesian_pose_skill.h:55,62-68``,
  ``cartesian_pose_skill.cpp:17-78``). A pose skill ends when the pose is reached
  (``final_pose_termination_handler.cpp``, thresholds ``DEFAULT_POSE_THRESHOLDS``) or at
  duration + buffer_time (``termination_handler.cpp:21-25``).
* Runtime walls: a skill stops when a frame Joint2 … Flange comes within its margin of one
  of six planes (``termination_handler.h:79-94``); the hand frames are modelled with the
  hand pointing down.
* Reflexes: the error description is set, franka_interface recovers by itself and clears
  it about 100 ms later, and the skill result is still written (``run_loop.cpp:571-591``,
  ``:481``).
* Robot state: cached at 100 Hz; a read between updates returns the previous state
  unchanged (``robot_state_publisher.cpp:16-29``). With ``with_gripper=0`` (what
  ``start_control_pc.sh`` passes, from ``old_gripper=0``) franka_interface never reads the
  gripper: ``gripper_width`` is 0 and ``gripper_is_grasped`` False (``run_loop.cpp:333-336``).
* The franka_gripper node publishes ``/franka_gripper_<n>/joint_states`` at 100 Hz, each
  finger at half the width, stamped with its header time.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

HOME_TRANSLATION = np.array([0.3069, 0.0, 0.4867])
HOME_ROTATION = np.diag([1.0, -1.0, -1.0])
HOME_JOINTS = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
GRIPPER_MAX_WIDTH = 0.08
STATE_PERIOD_S = 0.01
ERROR_CLEARS_AFTER_S = 0.1
CLAMP_SPEED, CLAMP_ACCEL, CLAMP_JERK = 0.17, 1.3, 650.0
HAND_OFFSETS = {
    "joint7": (np.array([0.0, 0.0, 0.2104]), 0.07),
    "flange": (np.array([0.0, 0.0, 0.1034]), 0.10),
}
PLANES = ((0, 0.75), (1, 0.47), (1, -0.47), (2, -0.015), (2, 1.25), (0, -0.46))

DEFAULTS: dict[str, Any] = {
    "master_up": True,
    "franka_ros_interface_up": True,
    "gripper_node_up": True,
    "robot_num": 1,
    "franka_interface_with_gripper": 0,
    "object_width_m": 0.05,
    "fault_on_skill": None,
    "fault_after_s": 0.3,
    "gripper_fails": False,
    "impedance_lag_m": 0.0,
}


def _min_jerk(tau: float) -> float:
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def _wall_hit(ee: np.ndarray) -> bool:
    for offset, margin in HAND_OFFSETS.values():
        frame = ee + offset
        for axis, coordinate in PLANES:
            if abs(frame[axis] - coordinate) < margin:
                return True
    return False


class ControlPC:
    """One simulated Control PC (reset for every test)."""

    def __init__(self) -> None:
        self.config: dict[str, Any] = dict(DEFAULTS)
        self.lock = threading.RLock()
        self.translation = HOME_TRANSLATION.copy()
        self.skill: dict[str, Any] | None = None
        self.skill_count = 0
        self.error: str | None = None
        self.error_since = 0.0
        self.width = GRIPPER_MAX_WIDTH
        self.gripper: dict[str, Any] | None = None
        self.cached_state: dict[str, Any] | None = None
        self.cached_at = 0.0
        self.state_updates = 0
        self.subscribers: dict[str, list[Any]] = {}
        self.log: list[tuple[str, dict[str, Any]]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- the ROS graph ---------------------------------------------------------------------

    def graph(self) -> tuple[list[str], list[str]]:
        """(published topics, services) on the master."""
        n = self.config["robot_num"]
        topics: list[str] = []
        services: list[str] = []
        if self.config["franka_ros_interface_up"]:
            services += [
                f"/get_current_robot_state_server_node_{n}/get_current_robot_state_server",
                f"/get_current_franka_interface_status_server_node_{n}/"
                "get_current_franka_interface_status_server",
            ]
            topics.append(f"/execute_skill_action_server_node_{n}/execute_skill/status")
        if self.config["gripper_node_up"]:
            topics += [
                f"/franka_gripper_{n}/{a}/status" for a in ("homing", "move", "grasp", "stop")
            ]
            topics.append(f"/franka_gripper_{n}/joint_states")
        return topics, services

    def start_publishing(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._publish_loop, daemon=True)
            self._thread.start()

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)

    def _publish_loop(self) -> None:
        from sensor_msgs.msg import JointState

        while not self._stop.wait(STATE_PERIOD_S):
            if not self.config["gripper_node_up"]:
                continue
            with self.lock:
                self.update()
                half = self.width / 2.0
            message = JointState(
                name=["panda_finger_joint1", "panda_finger_joint2"],
                position=[half, half],
                velocity=[0.0, 0.0],
                effort=[0.0, 0.0],
            )
            message.header.stamp.set(time.time())
            topic = f"/franka_gripper_{self.config['robot_num']}/joint_states"
            for callback in list(self.subscribers.get(topic, [])):
                callback(message)

    # -- simulation ------------------------------------------------------------------------

    def update(self) -> None:
        with self.lock:
            now = time.monotonic()
            if self.error is not None and now - self.error_since >= ERROR_CLEARS_AFTER_S:
                self.error = None
            skill = self.skill
            if skill is not None and not skill["done"]:
                elapsed = now - skill["t0"]
                if skill["fault_after_s"] is not None and elapsed >= skill["fault_after_s"]:
                    self.translation = self._position_at(skill, skill["fault_after_s"])
                    self._finish(
                        skill,
                        error="cartesian_reflex: Cartesian force/torque above "
                        "threshold (libfranka: Move command aborted)",
                    )
                else:
                    position = self._position_at(skill, elapsed)
                    if skill["walls"] and _wall_hit(position):
                        self._finish(skill, error=None)
                    else:
                        self.translation = position
                        reached = np.all(np.abs(position - skill["target"]) < 1e-4)
                        if (reached and skill["kind"] == "pose") or elapsed > skill["end_s"]:
                            self._finish(skill, error=None)
            self._update_gripper(now)

    def _finish(self, skill: dict[str, Any], error: str | None) -> None:
        skill["done"] = True
        if error is not None:
            self.error = error
            self.error_since = time.monotonic()

    def _position_at(self, skill: dict[str, Any], elapsed: float) -> np.ndarray:
        path = skill.get("path")
        if path is not None:
            index = min(int(elapsed / 0.001), len(path) - 1)
            return path[index].copy()
        fraction = _min_jerk(elapsed / skill["duration"])
        position = skill["start"] + fraction * (skill["target"] - skill["start"])
        lag = self.config["impedance_lag_m"]
        if lag and skill["kind"] == "pose" and elapsed <= skill["duration"]:
            direction = skill["target"] - skill["start"]
            norm = np.linalg.norm(direction)
            if norm > 0:
                position = position - lag * direction / norm * min(1.0, elapsed / skill["duration"])
        return position

    def start_skill(
        self,
        kind: str,
        target: np.ndarray,
        duration: float,
        buffer_time: float,
        clamped: bool,
        walls: bool = True,
    ) -> None:
        with self.lock:
            self.update()
            fault_after = None
            if self.config["fault_on_skill"] == self.skill_count:
                fault_after = self.config["fault_after_s"]
            self.skill_count += 1
            skill: dict[str, Any] = {
                "kind": kind,
                "t0": time.monotonic(),
                "duration": float(duration),
                "end_s": float(duration) + float(buffer_time),
                "start": self.translation.copy(),
                "target": np.array(target, dtype=float),
                "fault_after_s": fault_after,
                "done": False,
                "walls": walls,
                "cancelled": False,
            }
            if clamped:
                skill["path"] = self._clamped_path(skill)
            self.skill = skill

    def _clamped_path(self, skill: dict[str, Any]) -> np.ndarray:
        """The CartesianPoseSkill's per-axis rate limiting of the min-jerk reference at 1 kHz
        (``cartesian_pose_skill.cpp:17-78``)."""
        dt = 0.001
        steps = int(skill["end_s"] / dt) + 1
        start, target = skill["start"], skill["target"]
        position, velocity, accel = start.copy(), np.zeros(3), np.zeros(3)
        path = np.empty((steps, 3))
        for step in range(steps):
            desired = start + _min_jerk(step * dt / skill["duration"]) * (target - start)
            wanted_v = (desired - position) / dt
            wanted_a = np.clip(
                (wanted_v - velocity) / dt, accel - CLAMP_JERK * dt, accel + CLAMP_JERK * dt
            )
            accel = np.clip(wanted_a, -CLAMP_ACCEL, CLAMP_ACCEL)
            velocity = np.clip(velocity + accel * dt, -CLAMP_SPEED, CLAMP_SPEED)
            position = position + velocity * dt
            path[step] = position
        return path

    def skill_done(self) -> bool:
        with self.lock:
            self.update()
            return self.skill is None or self.skill["done"]

    def cancel_skill(self) -> None:
        with self.lock:
            self.update()
            if self.skill is not None and not self.skill["done"]:
                self.skill["done"] = True
                self.skill["cancelled"] = True

    def _update_gripper(self, now: float) -> None:
        gripper = self.gripper
        if gripper is None:
            return
        elapsed = now - gripper["t0"]
        start, target = gripper["start"], gripper["target"]
        obj = self.config["object_width_m"]
        stop_at = max(target, obj) if start >= obj and target < start else target
        if self.config["gripper_fails"]:
            stop_at = start + 0.3 * (stop_at - start)
        direction = np.sign(stop_at - start)
        width = start + direction * gripper["speed"] * elapsed
        if (direction >= 0 and width >= stop_at) or (direction < 0 and width <= stop_at):
            width = stop_at
            self.gripper = None
        self.width = float(width)

    def start_gripper(self, target: float, speed: float) -> None:
        with self.lock:
            self.update()
            self.gripper = {
                "t0": time.monotonic(),
                "start": self.width,
                "target": float(target),
                "speed": float(speed),
            }

    def stop_gripper(self) -> None:
        with self.lock:
            self.update()
            self.gripper = None

    def robot_state(self) -> dict[str, Any]:
        """The cached state: refreshed at most every 10 ms, resent unchanged in between."""
        with self.lock:
            now = time.monotonic()
            if self.cached_state is None or now - self.cached_at >= STATE_PERIOD_S:
                self.update()
                self.cached_at = now
                self.state_updates += 1
                moving = self.skill is not None and not self.skill["done"]
                with_gripper = self.config["franka_interface_with_gripper"]
                jitter = 1e-4 * np.sin(self.state_updates)
                self.cached_state = {
                    "translation": self.translation.copy(),
                    "joints": HOME_JOINTS.copy(),
                    "joint_velocities": np.zeros(7),
                    "joint_torques": np.full(7, 0.5 + jitter),
                    "ee_force_torque": np.array([-8.0 if moving else 0.0, 0.0, -2.0, 0, 0, 0]),
                    "gripper_width": self.width if with_gripper else 0.0,
                    "gripper_is_grasped": False,
                }
            return self.cached_state


PC = ControlPC()


def reset() -> ControlPC:
    global PC
    PC.shutdown()
    PC = ControlPC()
    return PC
