"""A fake ``frankapy`` for tests: the FrankaArm calls visclab uses, with the real rules.

Enforced as frankapy does (``shared/docs/frankapy.md``): ``goto_pose`` wants
``from_frame='franka_tool'``, ``to_frame='world'`` (ValueError), refuses targets beyond the
client-side virtual walls (ValueError) and a second command while a skill is active
("Cannot send another command when the previous skill is active!"); thresholds must be
plain lists (AssertionError); ``goto_gripper`` widths must be in [0, 0.08] m (ValueError)
and ``grasp`` defaults to False (no force is held unless asked); a blocking gripper call
sleeps 2 s; skill errors are hidden unless ``is_skill_done(ignore_errors=False)``.

Motion is simulated in wall time with minimum-jerk timing. ``FAKE`` configures the
hardware: constructor delay, the bottle's width, and an injected fault (a reflex after
``fault_after_s`` of the ``fault_on_skill``-th ``goto_pose``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from autolab_core import RigidTransform

FAKE: dict[str, Any] = {
    "constructor_delay_s": 0.0,
    "object_width_m": 0.05,
    "fault_on_skill": None,
    "fault_after_s": 0.3,
    "instances": [],
}

HOME_TRANSLATION = np.array([0.3069, 0.0, 0.4867])
HOME_ROTATION = np.diag([1.0, -1.0, -1.0])
HOME_JOINTS = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
WALLS = ((-0.41, 0.75), (-0.46, 0.46), (-0.05, 1.0))
GRIPPER_MAX_WIDTH = 0.08


class FrankaArmCommException(Exception):
    pass


class FrankaArmException(Exception):
    pass


class FrankaArmFrankaInterfaceNotReadyException(Exception):
    pass


def _min_jerk(tau: float) -> float:
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


class FrankaArm:
    def __init__(
        self,
        rosnode_name: str = "franka_arm_client",
        ros_log_level: int = 0,
        robot_num: int = 1,
        with_gripper: bool = True,
        old_gripper: bool = False,
        offline: bool = False,
        init_rosnode: bool = True,
    ) -> None:
        time.sleep(FAKE["constructor_delay_s"])
        self.with_gripper = with_gripper
        self._translation = HOME_TRANSLATION.copy()
        self._skill: dict[str, Any] | None = None
        self._skill_count = 0
        self._error: str | None = None
        self._width = GRIPPER_MAX_WIDTH
        self._gripper: dict[str, Any] | None = None
        self._grasped = False
        self.calls: list[tuple[str, dict[str, Any]]] = []
        FAKE["instances"].append(self)

    # -- internal simulation ----------------------------------------------------------------

    def _update(self) -> None:
        now = time.monotonic()
        skill = self._skill
        if skill is not None:
            elapsed = now - skill["t0"]
            faulty = skill["fault_after_s"] is not None and elapsed >= skill["fault_after_s"]
            if faulty:
                elapsed = skill["fault_after_s"]
            fraction = _min_jerk(elapsed / skill["duration"])
            self._translation = skill["start"] + fraction * (skill["target"] - skill["start"])
            if faulty:
                self._error = "cartesian_reflex: Cartesian force/torque above threshold"
                self._skill = None
            elif elapsed >= skill["duration"] + skill["buffer_time"]:
                self._skill = None
        gripper = self._gripper
        if gripper is not None:
            elapsed = now - gripper["t0"]
            start, target = gripper["start"], gripper["target"]
            obj = FAKE["object_width_m"]
            stop_at = max(target, obj) if start >= obj and target < start else target
            direction = np.sign(stop_at - start)
            width = start + direction * gripper["speed"] * elapsed
            if (direction >= 0 and width >= stop_at) or (direction < 0 and width <= stop_at):
                width = stop_at
                self._gripper = None
                self._grasped = bool(gripper["grasp"] and gripper["force"] > 0 and stop_at == obj)
            self._width = float(width)

    def _skill_active(self) -> bool:
        self._update()
        return self._skill is not None

    def _start_skill(self, target: np.ndarray, duration: float, buffer_time: float) -> None:
        if self._skill_active():
            raise ValueError("Cannot send another command when the previous skill is active!")
        fault_after = None
        if FAKE["fault_on_skill"] is not None and self._skill_count == FAKE["fault_on_skill"]:
            fault_after = FAKE["fault_after_s"]
        self._skill_count += 1
        self._error = None
        self._skill = {
            "t0": time.monotonic(),
            "duration": float(duration),
            "buffer_time": float(buffer_time),
            "start": self._translation.copy(),
            "target": np.array(target, dtype=float),
            "fault_after_s": fault_after,
        }

    def _wait_skill(self, ignore_errors: bool) -> None:
        while not self.is_skill_done(ignore_errors=ignore_errors):
            time.sleep(0.01)

    # -- FrankaArm API ----------------------------------------------------------------------

    def get_pose(self) -> RigidTransform:
        self._update()
        return RigidTransform(
            rotation=HOME_ROTATION.copy(),
            translation=self._translation.copy(),
            from_frame="franka_tool",
            to_frame="world",
        )

    def goto_pose(
        self,
        tool_pose: RigidTransform,
        duration: float = 3,
        use_impedance: bool = True,
        dynamic: bool = False,
        buffer_time: float = 0.2,
        force_thresholds: list[float] | None = None,
        torque_thresholds: list[float] | None = None,
        cartesian_impedances: list[float] | None = None,
        block: bool = True,
        ignore_errors: bool = True,
        ignore_virtual_walls: bool = False,
        skill_desc: str = "GoToPose",
    ) -> None:
        self.calls.append(("goto_pose", {"duration": duration, "block": block}))
        if tool_pose.from_frame != "franka_tool" or tool_pose.to_frame != "world":
            raise ValueError(
                "pose has invalid frame names! Make sure pose has from_frame=franka_tool "
                "and to_frame=world"
            )
        for thresholds in (force_thresholds, torque_thresholds, cartesian_impedances):
            assert thresholds is None or type(thresholds) is list, "must be a list"
        target = np.asarray(tool_pose.translation, dtype=float)
        if not ignore_virtual_walls:
            for value, (low, high) in zip(target, WALLS, strict=True):
                if not low <= value <= high:
                    raise ValueError("Target is in virtual walls!")
        self._start_skill(target, duration, buffer_time)
        if block:
            self._wait_skill(ignore_errors)

    def goto_pose_delta(self, delta_tool_pose: RigidTransform, duration: float = 3,
                        block: bool = True, ignore_errors: bool = True, **_: Any) -> None:
        pose = self.get_pose()
        pose.translation = pose.translation + np.asarray(delta_tool_pose.translation)
        self.goto_pose(pose, duration=duration, block=block, ignore_errors=ignore_errors)

    def reset_joints(self, duration: float = 5, use_impedance: bool = False, block: bool = True,
                     ignore_errors: bool = True, skill_desc: str = "") -> None:
        self.calls.append(("reset_joints", {"duration": duration, "block": block}))
        self._start_skill(HOME_TRANSLATION.copy(), min(duration, 0.3), 0.0)
        if block:
            self._wait_skill(ignore_errors)

    def is_skill_done(self, ignore_errors: bool = True) -> bool:
        active = self._skill_active()
        if self._error is not None and not ignore_errors:
            raise FrankaArmException(f"Skill errored: {self._error}")
        return not active

    def stop_skill(self) -> None:
        self.calls.append(("stop_skill", {}))
        self._update()
        self._skill = None

    def goto_gripper(self, width: float, grasp: bool = False, speed: float = 0.04,
                     force: float = 0.0, epsilon_inner: float = 0.08,
                     epsilon_outer: float = 0.08, block: bool = True,
                     ignore_errors: bool = True, skill_desc: str = "GoToGripper") -> None:
        self.calls.append(("goto_gripper", {"width": width, "grasp": grasp, "force": force,
                                            "block": block}))
        if width < 0.0 or width > GRIPPER_MAX_WIDTH:
            raise ValueError(
                f"gripper width must be within the gripper limits [0.0, {GRIPPER_MAX_WIDTH}]"
            )
        self._update()
        self._grasped = False
        self._gripper = {"t0": time.monotonic(), "start": self._width, "target": float(width),
                         "speed": float(speed), "grasp": grasp, "force": float(force)}
        if block:
            time.sleep(2.0)

    def open_gripper(self, block: bool = True) -> None:
        self.goto_gripper(GRIPPER_MAX_WIDTH, block=block)

    def close_gripper(self, grasp: bool = True, block: bool = True) -> None:
        self.goto_gripper(0.0, grasp=grasp, force=60.0, block=block)

    def get_gripper_width(self) -> float:
        time.sleep(0.01)  # waits for a message in the real client
        self._update()
        return self._width

    def get_gripper_is_grasped(self) -> bool:
        self._update()
        return self._grasped

    def get_robot_state(self) -> dict[str, Any]:
        self._update()
        pose = self.get_pose()
        moving = self._skill is not None
        force = [-8.0 if moving else 0.0, 0.0, -2.0, 0.0, 0.0, 0.0]
        return {
            "pose": pose,
            "pose_desired": pose,
            "joints": HOME_JOINTS.copy(),
            "joints_desired": HOME_JOINTS.copy(),
            "joint_velocities": np.zeros(7),
            "joint_torques": np.full(7, 0.5),
            "cartesian_velocities": np.zeros(6),
            "ee_force_torque": np.array(force),
            "gripper_width": self._width,
            "gripper_is_grasped": self._grasped,
        }
