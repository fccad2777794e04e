"""A franky-sim server for the franky backend's tests, run as its own process.

    python franky_sim_server.py [--object] [--wall-at DX] [--die-at DX] [--signal-file F]

It serves one simulated FR3 (franky-sim, MuJoCo, headless) on the first free address of
127.0.0.1 … 127.0.0.40 and prints ``READY <host>`` once clients can connect. What the
stock franky-sim lacks for the tests, added here at the hardware seam:

* the arm starts with the hand at the smoke protocol's start pose (hand down, fingers open),
  or with ``--stock-start`` where stock franky-sim starts it (0.554, 0, 0.521) m;
* ``--object``: a 5 cm weightless block between the fingers, sprung back to its place
  after each episode (the "bottle"); ``--wall-at DX`` stops it DX metres ahead;
* ``O_F_ext_hat_K`` carries the contact force the hand applies to the world (stock
  franky-sim leaves it at zero), so franky's force reactions see a wall;
* ``--die-at DX``: the process exits at once (sockets dropped) when the hand has moved DX
  along +x; ``--signal-file F``: it sends SIGINT to the pid written in F then instead;
* ``--reflex-at DX``: a collision reflex when the hand has moved DX along +x in a motion
  (stock franky-sim never raises one: docs/franky.md, "Reflexes and automatic error
  recovery"), as libfranka reads one from a robot: :class:`ReflexRobotServer`.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
from franky_sim import SimulationServer
from franky_sim.franka_robot_protocol import (
    AutomaticErrorRecoveryCommand,
    AutomaticErrorRecoveryStatus,
    BaseCommand,
    MoveStatus,
    RobotCommand,
    RobotMode,
)
from franky_sim.franka_robot_server import FrankaRobotServer
from franky_sim.mujoco_simulator import FrankaMujocoRobot, MujocoSimulator

START_TCP_M = (0.31, 0.0, 0.49)
HOSTS = [f"127.0.0.{i}" for i in range(1, 41)]
OBJECT_HALF_WIDTH_M = 0.025
CARTESIAN_REFLEX = 7
"""Index of ``cartesian_reflex`` in libfranka's 41 error flags: the eighth member of
``franka::Errors`` (frankarobotics/libfranka@6474466b:src/errors.cpp:26-38); franky names
the flag so in the test's fault text."""


class ContactSensingRobot(FrankaMujocoRobot):
    """The stock MuJoCo FR3 whose state carries the hand's contact force (base frame, the
    force the robot applies to the environment, libfranka's sign)."""

    def hand_force_n(self) -> np.ndarray:
        model, data = self._model, self._data
        if model is None or data is None:
            return np.zeros(3)
        total = np.zeros(3)
        wrench = np.zeros(6)
        for i in range(data.ncon):
            contact = data.contact[i]
            bodies = (model.geom_bodyid[contact.geom1], model.geom_bodyid[contact.geom2])
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in bodies]
            robot = [n.startswith("robot0_") for n in names]
            if robot[0] == robot[1]:
                continue
            mujoco.mj_contactForce(model, data, i, wrench)
            force = contact.frame.reshape(3, 3).T @ wrench[:3]  # on geom2 from geom1
            total += force if robot[0] else -force
        return total

    @property
    def state(self):  # type: ignore[override]
        base = super().state
        force = self.hand_force_n()
        return base.replace(O_F_ext_hat_K=(*force.tolist(), 0.0, 0.0, 0.0))


class ReflexRobotServer(FrankaRobotServer):
    """franky-sim's robot server with a collision reflex, the robot's safety system at the
    protocol seam, as libfranka reads it: a state whose robot mode is not ``kMove`` during
    a motion makes it read the ``Move`` answer, and ``kReflexAborted`` becomes a
    ``ControlException`` with the last-motion errors
    (frankarobotics/libfranka@6474466b:src/robot_impl.cpp:96-111):

    * :meth:`trigger_reflex` answers the running ``Move`` with ``kReflexAborted`` and stops
      the motion (franky-sim's own stop: the arm holds its desired joints);
    * from then on every state reports robot mode ``kReflex`` and ``cartesian_reflex`` in
      ``errors`` and ``reflex_reason`` (libfranka's current and last-motion errors);
    * a ``Move`` is refused (``kAborted``: franky-sim's answer when ``start_motion``
      raises, franky_sim/franka_robot_protocol.py ``MoveCommand.handle``) until an
      ``AutomaticErrorRecovery`` clears the reflex.
    """

    def __init__(self, robot: FrankaMujocoRobot, hostname_candidates: list[str]) -> None:
        super().__init__(robot, hostname_candidates)
        self.in_reflex = False
        # the command table franky-sim's FrankaServer keeps (franka_server.py, __init__)
        self._FrankaServer__command_class_map[RobotCommand.kAutomaticErrorRecovery] = (  # type: ignore[attr-defined]
            ClearingErrorRecovery
        )

    def trigger_reflex(self) -> None:
        motion_id = self.current_motion_id
        self.stop_motion(send_preemption_signal=False)
        self.in_reflex = True
        if motion_id:
            BaseCommand.send_response(
                self._tcp_socket, RobotCommand.kMove, motion_id, MoveStatus.kReflexAborted
            )
            self.reset_current_motion_id()

    def start_motion(self, *args, **kwargs) -> None:  # type: ignore[override]
        if self.in_reflex:
            raise RuntimeError("the robot is in a reflex: recover from errors first")
        super().start_motion(*args, **kwargs)

    @property
    def robot_state(self):  # type: ignore[override]
        state = super().robot_state
        if not self.in_reflex:
            return state
        flags = tuple(i == CARTESIAN_REFLEX for i in range(len(state.errors)))
        return state.replace(robot_mode=RobotMode.kReflex, errors=flags, reflex_reason=flags)


class ClearingErrorRecovery(AutomaticErrorRecoveryCommand):
    """``AutomaticErrorRecovery`` that clears a :class:`ReflexRobotServer`'s reflex. A state
    without the errors goes out before the answer (as franky-sim's ``StopMoveCommand``
    sends one before its ``Move`` answer): franky's ``recover_from_errors`` returns ``not
    has_errors`` of the state it reads next (TimSchneider42/franky@e7e63c7:src/robot.cpp:93-98),
    the newest on the socket (frankarobotics/libfranka@6474466b:src/robot_impl.cpp:191-217)."""

    def handle(self, server: ReflexRobotServer) -> None:  # type: ignore[override]
        server.in_reflex = False
        server.send_state()
        self.reply(AutomaticErrorRecoveryStatus.kSuccess)


class ReflexSimulationServer(SimulationServer):
    """A ``SimulationServer`` whose robots are served by :class:`ReflexRobotServer`."""

    def init(self) -> None:
        for robot in self.sim.robots:
            server = ReflexRobotServer(robot, list(self._remaining_hostname_candidates))
            server.init()
            self.robot_servers.append(server)
        self.sim.start()


def start_joints(robot: FrankaMujocoRobot) -> tuple[float, ...]:
    """Joint positions with the TCP at START_TCP_M and the default hand-down orientation."""
    q = np.array(robot.initial_q, dtype=float)
    target = pin.SE3(robot.kinematics(q).rotation.copy(), np.array(START_TCP_M))
    for _ in range(200):
        error = pin.log6(robot.kinematics(q).inverse() * target).vector
        if np.linalg.norm(error) < 1e-7:
            break
        jacobian = np.zeros((6, 7))
        for j in range(7):  # a numeric Jacobian of the local error: small, no model needed
            dq = np.zeros(7)
            dq[j] = 1e-6
            moved = pin.log6(robot.kinematics(q + dq).inverse() * target).vector
            jacobian[:, j] = (error - moved) / 1e-6
        q = q + np.linalg.lstsq(jacobian, error, rcond=None)[0]
    return tuple(float(v) for v in q)


def add_object(sim: MujocoSimulator, wall_at_m: float | None) -> None:
    """A weightless block between the fingers, free to translate, sprung back to its place
    (the wall, when there is one, stops its x slide ``wall_at_m`` ahead)."""
    position = " ".join(map(str, START_TCP_M))
    body = ET.SubElement(sim.worldbody, "body", name="bottle", pos=position, gravcomp="1")
    for axis, vector in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")):
        joint = {"name": f"bottle_{axis}", "type": "slide", "axis": vector}
        joint |= {"stiffness": "10", "damping": "8", "springref": "0"}
        if axis == "x" and wall_at_m is not None:
            joint |= {"limited": "true", "range": f"-0.05 {wall_at_m}"}
        ET.SubElement(body, "joint", **joint)
    size = f"0.02 {OBJECT_HALF_WIDTH_M} 0.015"
    ET.SubElement(body, "geom", type="box", size=size, mass="0.3", friction="1.5 0.01 0.001")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--object", action="store_true")
    parser.add_argument("--stock-start", action="store_true")
    parser.add_argument("--wall-at", type=float, default=None)
    parser.add_argument("--die-at", type=float, default=None)
    parser.add_argument("--signal-file", type=Path, default=None)
    parser.add_argument("--reflex-at", type=float, default=None)
    args = parser.parse_args()

    probe = MujocoSimulator(enable_visualization=False)
    robot0 = probe.add_robot()
    q0 = robot0.initial_q if args.stock_start else start_joints(robot0)
    with MujocoSimulator(enable_visualization=False) as sim:
        sim.add_robot(initial_q=q0, initial_hand_width=0.08)
        robot = ContactSensingRobot(initial_q=q0, initial_hand_width=0.08)
        sim._robots[0] = robot  # the scene XML add_robot wrote is the same for this class
        if args.object:
            add_object(sim, args.wall_at)
        serving = SimulationServer if args.reflex_at is None else ReflexSimulationServer
        with serving(sim, hostname_candidates=HOSTS) as server:
            print(f"READY {robot.hostname}", flush=True)
            watch = args.die_at is not None
            start_x = START_TCP_M[0]
            reflex_x = None if args.reflex_at is None else start_x + args.reflex_at
            while True:
                server.run_once()
                if reflex_x is not None:
                    robot_server = server.robot_servers[0]
                    hand_x = robot.kinematics(np.array(robot.inner_state.q)).translation[0]
                    if robot_server.current_motion_id and hand_x > reflex_x:
                        robot_server.trigger_reflex()
                        reflex_x = None  # once
                if watch and robot.kinematics(np.array(robot.inner_state.q)).translation[0] > (
                    start_x + args.die_at
                ):
                    if args.signal_file is None:
                        os._exit(3)  # a crash: no cleanup, the sockets drop
                    os.kill(int(args.signal_file.read_text()), signal.SIGINT)
                    watch = False


if __name__ == "__main__":
    sys.exit(main())
