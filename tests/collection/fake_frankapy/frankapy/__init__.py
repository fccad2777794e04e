"""A fake ``frankapy`` for tests: ``FrankaArm`` as frankapy 4ba2872 behaves, over the
simulated Control PC of ``fake_control_pc`` (which cites franka-interface).

Rules enforced, with where frankapy does the same (``frankapy/franka_arm.py``):

* ``FrankaArm(rosnode_name, ros_log_level, robot_num, with_gripper, old_gripper, offline,
  init_node)``: the argument is ``init_node`` (not ``init_rosnode``). When not offline it
  calls ``signal.signal(SIGINT, …)`` (``:115``), which raises ValueError off the main
  thread, and its handler cancels the goal and calls ``sys.exit(0)`` (``:255-261``). It
  then waits with no timeout for the status service (``:117``), the skill action server
  (``:123``) and the four gripper action servers (``:126-138``).
* ``goto_pose``: ``tool_pose`` must be ``franka_tool`` → ``world`` (ValueError); the
  target must lie strictly inside the virtual walls (``:406-409``); ``add_goal_pose``
  (``skill_list.py``) asserts the duration is exactly a float or an int and the pose a
  RigidTransform; thresholds must be lists (AssertionError); a second command while a
  skill runs is refused (``_send_goal``). ``use_impedance=False`` selects the
  CartesianPoseSkill, whose clamp the Control PC applies.
* ``reset_joints(duration=5, block=True, ignore_errors=True, skill_desc='')`` has no
  ``use_impedance``; it runs ``goto_joints`` to the home joints in ``duration`` (5 s).
* ``is_skill_done(ignore_errors=False)`` raises FrankaArmException while the Control PC
  shows an error description; after the ~100 ms the error lasts, it reports done.
* ``stop_skill`` cancels, then busy-waits for the skill (``:247-253``); ``stop_gripper``
  blocks on the action result and then sleeps 2 s (``:1739-1755``, ``wait_for_gripper``
  ``:191-203``); a blocking ``goto_gripper`` is that 2 s sleep.
* ``goto_gripper`` widths must be in [0, 0.08] m (ValueError); ``grasp`` defaults to False.
* ``get_robot_state()['gripper_width']`` is 0 and ``gripper_is_grasped`` False under
  franka_interface's ``with_gripper=0`` (``:1943-1946`` marks the latter deprecated);
  ``get_gripper_width()`` waits for a ``joint_states`` message.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Any

import fake_control_pc
import numpy as np
import rospy
from autolab_core import RigidTransform
from fake_control_pc import GRIPPER_MAX_WIDTH, HOME_JOINTS, HOME_ROTATION, HOME_TRANSLATION

WALLS = ((-0.41, 0.75), (-0.46, 0.46), (-0.05, 1.0))
STOP_SKILL_GIVES_UP_S = 10.0
INSTANCES: list[FrankaArm] = []

__all__ = [
    "HOME_JOINTS",
    "FrankaArm",
    "FrankaArmCommException",
    "FrankaArmException",
    "FrankaArmFrankaInterfaceNotReadyException",
]


class FrankaArmCommException(Exception):
    pass


class FrankaArmException(Exception):
    pass


class FrankaArmFrankaInterfaceNotReadyException(Exception):
    pass


def _add_goal_pose(duration: Any, goal_pose: Any) -> None:
    assert type(duration) is float or type(duration) is int, (
        "Incorrect duration type. Should be int or float."
    )
    assert isinstance(goal_pose, RigidTransform), (
        "Incorrect goal_pose type. Should be RigidTransform"
    )


class FrankaArm:
    def __init__(
        self,
        rosnode_name: str = "franka_arm_client",
        ros_log_level: int = rospy.INFO,
        robot_num: int = 1,
        with_gripper: bool = True,
        old_gripper: bool = False,
        offline: bool = False,
        init_node: bool = True,
    ) -> None:
        self.pc = fake_control_pc.PC
        self.robot_num = robot_num
        self.with_gripper = with_gripper
        self.old_gripper = old_gripper
        self.calls: list[tuple[str, dict[str, Any]]] = []
        self._connected = False
        self._in_skill = False
        if init_node:
            rospy.init_node(rosnode_name, disable_signals=True, log_level=ros_log_level)
        if not offline:
            signal.signal(signal.SIGINT, self._sigint_handler_gen())
            status = (
                f"/get_current_franka_interface_status_server_node_{robot_num}/"
                "get_current_franka_interface_status_server"
            )
            rospy.wait_for_service(status)
            self._wait_for_topic(
                f"/execute_skill_action_server_node_{robot_num}/execute_skill/status"
            )
            if with_gripper and not old_gripper:
                for action in ("homing", "move", "grasp", "stop"):
                    self._wait_for_topic(f"/franka_gripper_{robot_num}/{action}/status")
            self._connected = True
        INSTANCES.append(self)

    def _wait_for_topic(self, topic: str) -> None:
        """``SimpleActionClient.wait_for_server()`` with no timeout."""
        deadline = time.monotonic() + 3.0
        while topic not in self.pc.graph()[0]:
            if time.monotonic() > deadline:
                raise RuntimeError(f"fake frankapy: waiting for {topic} would block forever")
            time.sleep(0.01)

    def _sigint_handler_gen(self) -> Any:
        def sigint_handler(sig: int, frame: Any) -> None:
            if self._connected and self._in_skill:
                self.pc.cancel_skill()
            sys.exit(0)

        return sigint_handler

    # -- skills ----------------------------------------------------------------------------

    def _send(
        self,
        kind: str,
        target: np.ndarray,
        duration: float,
        buffer_time: float,
        clamped: bool,
        block: bool,
        ignore_errors: bool,
        walls: bool = True,
    ) -> None:
        if not self.is_skill_done():
            raise ValueError("Cannot send another command when the previous skill is active!")
        self._in_skill = True
        self.pc.start_skill(kind, target, duration, buffer_time, clamped, walls)
        if block:
            while not self.is_skill_done(ignore_errors=ignore_errors):
                time.sleep(0.001)

    def is_skill_done(self, ignore_errors: bool = True) -> bool:
        if not self._in_skill:
            return True
        self.pc.update()
        error = self.pc.error
        if error is not None:
            if ignore_errors:
                self.wait_for_franka_interface()
            else:
                raise FrankaArmException(error)
        done = self.pc.skill_done()
        if done:
            self._in_skill = False
        return done

    def wait_for_franka_interface(self, timeout: float | None = None) -> None:
        deadline = time.monotonic() + (10.0 if timeout is None else timeout)
        while self.pc.error is not None:
            if time.monotonic() > deadline:
                raise FrankaArmCommException("FrankaInterface status not ready for 10s")
            time.sleep(0.01)
            self.pc.update()

    def goto_pose(
        self,
        tool_pose: RigidTransform,
        duration: float = 3,
        use_impedance: bool = True,
        dynamic: bool = False,
        buffer_time: float = 0.2,
        force_thresholds: Any = None,
        torque_thresholds: Any = None,
        cartesian_impedances: Any = None,
        joint_impedances: Any = None,
        block: bool = True,
        ignore_errors: bool = True,
        ignore_virtual_walls: bool = False,
        skill_desc: str = "GoToPose",
    ) -> None:
        self.calls.append(
            (
                "goto_pose",
                {
                    "duration": duration,
                    "use_impedance": use_impedance,
                    "block": block,
                    "ignore_errors": ignore_errors,
                },
            )
        )
        if tool_pose.from_frame != "franka_tool" or tool_pose.to_frame != "world":
            raise ValueError(
                "pose has invalid frame names! Make sure pose has "
                "from_frame=franka_tool and to_frame=world"
            )
        target = np.asarray(tool_pose.translation, dtype=float)
        if not ignore_virtual_walls and any(
            value <= low or value >= high for value, (low, high) in zip(target, WALLS, strict=True)
        ):
            raise ValueError("Target pose is outside of workspace virtual walls!")
        for thresholds in (
            force_thresholds,
            torque_thresholds,
            cartesian_impedances,
            joint_impedances,
        ):
            assert thresholds is None or type(thresholds) is list, "must be a list"
        _add_goal_pose(duration, tool_pose)
        self._send(
            "pose",
            target,
            duration,
            buffer_time,
            clamped=not use_impedance and not dynamic,
            block=block,
            ignore_errors=ignore_errors,
        )

    def reset_joints(
        self,
        duration: float = 5,
        block: bool = True,
        ignore_errors: bool = True,
        skill_desc: str = "",
    ) -> None:
        self.calls.append(("reset_joints", {"duration": duration, "block": block}))
        self._send(
            "joints",
            HOME_TRANSLATION.copy(),
            duration,
            0.2,
            clamped=False,
            block=block,
            ignore_errors=ignore_errors,
            walls=False,
        )
        self.pc.skill["end_s"] = float(duration)  # type: ignore[index]

    def stop_skill(self) -> None:
        self.calls.append(("stop_skill", {"thread": threading.current_thread().name}))
        if self._connected and self._in_skill:
            self.pc.cancel_skill()
        deadline = time.monotonic() + STOP_SKILL_GIVES_UP_S
        while not self.is_skill_done():
            if time.monotonic() > deadline:
                raise FrankaArmCommException("skill did not stop")

    # -- gripper ---------------------------------------------------------------------------

    def goto_gripper(
        self,
        width: float,
        grasp: bool = False,
        speed: float = 0.04,
        force: float = 0.0,
        epsilon_inner: float = 0.08,
        epsilon_outer: float = 0.08,
        block: bool = True,
        ignore_errors: bool = True,
        skill_desc: str = "GoToGripper",
    ) -> None:
        self.calls.append(
            ("goto_gripper", {"width": width, "grasp": grasp, "force": force, "block": block})
        )
        if width < 0.0 or width > GRIPPER_MAX_WIDTH:
            raise ValueError(
                f"gripper width must be within the gripper limits of 0 and {GRIPPER_MAX_WIDTH}"
            )
        self.pc.start_gripper(width, speed)
        if block:
            time.sleep(2.0)

    def open_gripper(self, block: bool = True, skill_desc: str = "OpenGripper") -> None:
        self.goto_gripper(GRIPPER_MAX_WIDTH, block=block, skill_desc=skill_desc)

    def close_gripper(
        self, grasp: bool = True, block: bool = True, skill_desc: str = "CloseGripper"
    ) -> None:
        self.goto_gripper(
            0.0,
            grasp=grasp,
            force=60.0 if grasp else None,
            block=block,  # type: ignore[arg-type]
            skill_desc=skill_desc,
        )

    def stop_gripper(self, block: bool = True, skill_desc: str = "StopGripper") -> None:
        self.calls.append(("stop_gripper", {"thread": threading.current_thread().name}))
        self.pc.stop_gripper()
        if block:
            time.sleep(2.0)

    def get_gripper_width(self) -> float:
        time.sleep(0.01)
        self.pc.update()
        return self.pc.width

    def get_gripper_is_grasped(self) -> bool:
        return bool(self.robot_state_raw()["gripper_is_grasped"])

    # -- state -----------------------------------------------------------------------------

    def robot_state_raw(self) -> dict[str, Any]:
        return self.pc.robot_state()

    def get_pose(self) -> RigidTransform:
        state = self.pc.robot_state()
        return RigidTransform(
            rotation=HOME_ROTATION.copy(),
            translation=state["translation"].copy(),
            from_frame="franka_tool",
            to_frame="world",
        )

    def get_robot_state(self) -> dict[str, Any]:
        state = self.pc.robot_state()
        pose = RigidTransform(
            rotation=HOME_ROTATION.copy(),
            translation=state["translation"],
            from_frame="franka_tool",
            to_frame="world",
        )
        return {
            "pose": pose,
            "joint_torques": state["joint_torques"],
            "joint_torques_derivative": np.zeros(7),
            "joints": state["joints"],
            "joints_desired": state["joints"],
            "joint_velocities": state["joint_velocities"],
            "gripper_width": state["gripper_width"],
            "gripper_is_grasped": state["gripper_is_grasped"],
            "ee_force_torque": state["ee_force_torque"],
        }
