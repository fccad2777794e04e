"""Backends by name, and the station: a session's robot, camera and clock.

``--robot sim|frankapy|franky:<host>`` and ``--camera sim|opencv:<index|file|url>|
realsense[:<serial|recording>]`` are
resolved here; drivers are imported only for the backend chosen, so a machine without
frankapy, ROS, franky or a camera still records in the simulated lab.

Hardware (frankapy) runs on one :class:`WallClock` for the whole session and keeps its
connections open between episodes. The simulated lab gets a fresh :class:`SimRig` (lab +
virtual clock) per episode; a real camera filming a simulated robot is reopened per
episode on that episode's clock; the simulated camera filming a real robot gets a fresh
lab per episode whose hand follows the robot's measured path (``sim_follow``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from visclab.collection.camera import Camera
from visclab.collection.clock import Clock, WallClock
from visclab.collection.errors import CollectionError
from visclab.collection.frankapy_backend import FrankapyRobot
from visclab.collection.franky_backend import FrankyRobot, check_host_answers, parse_robot_spec
from visclab.collection.labels import SampleLabel
from visclab.collection.opencv_camera import OpenCVCamera
from visclab.collection.plan import episode_seed
from visclab.collection.realsense_camera import RealSenseCamera
from visclab.collection.robot import Robot, RobotError
from visclab.collection.sim_backend import SimCamera, SimRig, SimRobot, SimView
from visclab.collection.sim_follow import FollowingRobot
from visclab.errors import VisclabError
from visclab.formats.protocol import GLYCEROL, SIM_CAMERA_VIEWS, CameraConfig, Protocol
from visclab.formats.session_record import PlannedEpisode
from visclab.sim.config import SimConfig
from visclab.sim.faults import EpisodeFaults

CameraFactory = Callable[[Clock, Protocol, tuple[int, int]], Camera]
"""A custom camera: built from the episode clock, the protocol and the resolution."""

RobotFactory = Callable[[Clock, Protocol, "RobotOptions"], Robot]
CameraSourceFactory = Callable[[str, Clock, Protocol, tuple[int, int]], Camera]


@dataclass(frozen=True)
class RobotOptions:
    """What ``--robot KIND:ADDRESS`` and ``--realtime`` give a hardware robot's factory."""

    address: str = ""
    realtime: str = "enforce"
    state_rate: str = "tick"
    """``tick`` (one state per 100 Hz tick) or ``full`` (every state a motion reports)."""


def _frankapy_robot(clock: Clock, protocol: Protocol, options: RobotOptions) -> Robot:
    m = protocol.motion
    moves = [("motion.push_duration_s", m.push_displacement_m, m.push_duration_s)]
    if m.return_to_start:
        moves.append(("motion.return_duration_s", m.push_displacement_m, m.return_duration_s))
    return FrankapyRobot(clock, workspace_m=m.workspace.bounds(), motions=moves)


def _opencv_camera(
    source: str,
    clock: Clock,
    protocol: Protocol,
    resolution: tuple[int, int],
    config: CameraConfig | None = None,
) -> Camera:
    c = config or protocol.camera
    return OpenCVCamera(
        source,
        clock,
        fps=c.fps,
        width_px=resolution[0],
        height_px=resolution[1],
        exposure=c.exposure,
        exposure_value=c.exposure_value,
        intrinsics=_intrinsics(c, resolution),
        pose=None if c.pose is None else (c.pose.position_m, c.pose.orientation_xyzw),
        encoding=c.encoding,
    )


def _realsense_camera(
    source: str,
    clock: Clock,
    protocol: Protocol,
    resolution: tuple[int, int],
    config: CameraConfig | None = None,
) -> Camera:
    c = config or protocol.camera
    return RealSenseCamera(
        source,
        clock,
        fps=c.fps,
        width_px=resolution[0],
        height_px=resolution[1],
        intrinsics=_intrinsics(c, resolution),
        pose=None if c.pose is None else (c.pose.position_m, c.pose.orientation_xyzw),
        depth_size=None if c.depth is None else (c.depth.width_px, c.depth.height_px),
    )


def _franky_robot(clock: Clock, protocol: Protocol, options: RobotOptions) -> Robot:
    m = protocol.motion
    return FrankyRobot(
        clock,
        parse_robot_spec(f"franky:{options.address}"),
        realtime=options.realtime,
        workspace_m=m.workspace.bounds(),
        start_position_m=m.start_position_m,
        max_contact_force_n=m.max_contact_force_n,
        auto_error_recovery=m.auto_error_recovery,
        grasp_epsilon_outer_m=m.open_width_m,
        full_rate_state=options.state_rate == "full",
    )


HARDWARE_ROBOTS: dict[str, RobotFactory] = {"frankapy": _frankapy_robot, "franky": _franky_robot}
"""Real robots by the kind in ``--robot KIND[:ADDRESS]`` (``sim`` is built in); factories
import their drivers lazily."""

CAMERAS: dict[str, Callable[..., Camera]] = {
    "opencv": _opencv_camera,
    "realsense": _realsense_camera,
}
"""Real cameras by the kind in ``--camera KIND:SOURCE`` (``sim`` is built in): each a
:data:`CameraSourceFactory` that also takes ``config=``, the protocol's entry of the
camera it makes (default: the primary camera's)."""

ROBOT_BACKENDS = ("sim", *HARDWARE_ROBOTS)
STATE_RATES = ("tick", "full")
MOVE_TO_START_SPEED_M_S = 0.1
HOME_TIMEOUT_S = 30.0


@dataclass
class EpisodeRig:
    """What one episode records with: ``camera`` the primary one, ``further_cameras``
    the protocol's further cameras by name."""

    clock: Clock
    robot: Robot
    camera: Camera
    is_virtual: bool
    sim_config: Any = None
    further_cameras: dict[str, Camera] = field(default_factory=dict)


def _parse_camera(spec: str) -> tuple[str, str | None]:
    if spec == "sim":
        return "sim", None
    if spec.startswith("sim:") and spec[4:] in SIM_CAMERA_VIEWS:
        return "sim", spec[4:]
    kind, _, source = spec.partition(":")
    if kind == "realsense":  # no source: the only RealSense connected
        return kind, source
    if kind in CAMERAS:
        return kind, source or "0"
    raise CollectionError(
        f"unknown camera {spec!r}: use --camera sim, opencv:0 (device index), "
        "opencv:/path/to/video.mp4, opencv:rtsp://host/stream, realsense, "
        "realsense:SERIAL or realsense:/path/to/recording.bag (a protocol's further camera "
        "also sim:wide)"
    )


def _intrinsics(camera: CameraConfig, resolution: tuple[int, int]) -> np.ndarray | None:
    given = camera.intrinsics
    if given is None:
        return None
    scale_x = resolution[0] / camera.width_px
    scale_y = resolution[1] / camera.height_px
    return np.array(
        [
            [given.fx * scale_x, 0.0, given.cx * scale_x],
            [0.0, given.fy * scale_y, given.cy * scale_y],
            [0.0, 0.0, 1.0],
        ]
    )


def wait_for_robot(robot: Robot, what: str, timeout_s: float) -> None:
    """Poll a robot (outside an episode) until its command is done."""
    deadline = time.monotonic() + timeout_s
    while not robot.is_motion_done():
        if time.monotonic() > deadline:
            robot.stop()
            raise CollectionError(f"the robot did not finish {what} within {timeout_s:g} s")
        time.sleep(0.01)


class Station:
    """A session's backends. Use as a context manager.

    Args:
        robot: ``"sim"``, ``"frankapy"`` or ``"franky:<host>"``.
        camera: ``"sim"``, ``"opencv:<source>"`` or a :data:`CameraFactory`.
        fast: run simulated episodes as fast as possible (sim robot and camera only).
        realtime: franky's real-time mode, ``"enforce"`` or ``"ignore"`` (simulators).
        state_rate: ``"tick"`` (100 Hz) or ``"full"`` (franky: every 1 kHz state of a
            motion).
    """

    def __init__(
        self,
        protocol: Protocol,
        *,
        robot: str = "sim",
        camera: str | CameraFactory | None = "sim",
        resolution: tuple[int, int] | None = None,
        fast: bool = False,
        realtime: str = "enforce",
        state_rate: str = "tick",
    ) -> None:
        kind, _, address = robot.partition(":")
        if robot != "sim" and kind not in HARDWARE_ROBOTS:
            raise CollectionError(
                f"unknown robot {robot!r}: use --robot sim (simulated lab), frankapy or "
                "franky:<host>"
            )
        if kind == "franky" and not address.strip():
            raise CollectionError(
                "--robot franky needs the robot's address: --robot franky:<host> (the FCI "
                "address set in Desk, or franky:127.0.0.1 for franky-sim)"
            )
        self.protocol = protocol
        self.robot_name = robot
        self.robot_kind = kind
        if state_rate not in STATE_RATES:
            raise CollectionError(f"--state-rate {state_rate!r}: use tick (default) or full")
        if state_rate == "full" and kind != "franky":
            raise CollectionError(
                "--state-rate full needs --robot franky:<host> (the only backend whose driver "
                "reports every state of a motion)"
            )
        self.robot_options = RobotOptions(address=address, realtime=realtime, state_rate=state_rate)
        if camera is None:  # the protocol's first camera names its backend, or sim
            camera = protocol.camera.backend or "sim"
        if callable(camera):
            self._camera_factory: CameraFactory | None = camera
            self.camera_kind, self._camera_source = "custom", None
            self.camera_name = getattr(camera, "backend_name", "custom")
        else:
            self._camera_factory = None
            self.camera_kind, self._camera_source = _parse_camera(camera)
            if self.camera_kind == "sim":
                if self._camera_source not in (None, "side"):
                    raise CollectionError(
                        f"camera {camera!r}: the primary simulated camera is the side view "
                        "(sim); give sim:wide to a further camera of the protocol's cameras:"
                    )
                self._camera_source, camera = None, "sim"
            self.camera_name = camera
        self.resolution = resolution or (protocol.camera.width_px, protocol.camera.height_px)
        self.further = [
            _FurtherSpec(c, *_parse_camera(c.backend or "")) for c in protocol.further_cameras
        ]
        self.camera_backends = {protocol.camera.name: self.camera_name}
        # --resolution scales every camera alike: a further camera keeps its size relative
        # to the primary one
        scale_x = self.resolution[0] / protocol.camera.width_px
        scale_y = self.resolution[1] / protocol.camera.height_px
        self.camera_resolutions = {protocol.camera.name: self.resolution}
        for c in protocol.further_cameras:
            self.camera_resolutions[c.name] = (
                max(16, round(c.width_px * scale_x)),
                max(16, round(c.height_px * scale_y)),
            )
        for spec in self.further:
            self.camera_backends[spec.config.name] = spec.config.backend or ""
            if spec.kind == "sim" and self.camera_kind != "sim":
                raise CollectionError(
                    f"camera {spec.config.name!r} ({spec.config.backend}) is simulated: a "
                    "further simulated camera films the simulated lab, so the primary camera "
                    "must be --camera sim too"
                )
        kinds = {protocol.camera.name: self.camera_kind}
        kinds.update((spec.config.name, spec.kind) for spec in self.further)
        for c in protocol.cameras or ():
            if c.depth is not None and kinds[c.name] not in ("realsense", "custom"):
                raise CollectionError(
                    f"camera {c.name!r} records depth, which only a RealSense camera has "
                    f"(its backend is {kinds[c.name]}): give it realsense[:<serial|recording>] "
                    "(--camera for the first camera) or drop its depth:"
                )
        self.fast = fast
        all_sim = self.camera_kind == "sim" and all(s.kind == "sim" for s in self.further)
        if fast and (robot != "sim" or not all_sim):
            raise CollectionError(
                "--fast needs --robot sim and --camera sim (and every camera of the protocol "
                "simulated): real devices run in real time"
            )
        self.hardware = robot != "sim"
        self._wall_clock: Clock | None = None
        self._robot: Robot | None = None
        self._camera: Camera | None = None
        self._further_cameras: dict[str, Camera] = {}

    # -- session lifecycle ------------------------------------------------------------------

    def open(self) -> None:
        """Connect hardware once per session and bring the arm to the start pose."""
        if not self.hardware:
            return
        self._wall_clock = WallClock()
        self._robot = self._make_hardware_robot(self._wall_clock)
        self._robot.connect()
        # a robot with its own clock (franky: the robot's time) is the session's clock
        self._wall_clock = getattr(self._robot, "episode_clock", None) or self._wall_clock
        try:
            if self.camera_kind != "sim":  # the simulated camera is built per episode
                self._camera = self._make_camera(self._wall_clock)
                self._camera.connect()
            for spec in self._real_further():
                camera = self._make_further(spec, self._wall_clock)
                self._further_cameras[spec.config.name] = camera
                camera.connect()
            m = self.protocol.motion
            self._robot.open_gripper(m.open_width_m, m.grasp_speed_m_s)
            self._robot.home()
            wait_for_robot(self._robot, "homing", HOME_TIMEOUT_S)
        except RobotError as error:
            self.close()
            raise CollectionError(
                f"cannot open the gripper and bring the hand to the start pose: {error}"
            ) from None
        except BaseException:
            self.close()
            raise

    def check_camera(self) -> None:
        """Open the camera once and close it again, before anything is written: a camera
        that cannot open (a bad index, a missing file) then leaves no session folder.

        A franky robot's FCI port is tried here too, so an address that does not answer
        leaves no session folder either.

        Raises:
            CollectionError: the camera's own message of why it cannot open, or the robot
                address that does not answer.
        """
        if self.robot_kind == "franky":
            check_host_answers(self.robot_options.address)
        for spec in self._real_further():
            camera = self._make_further(spec, WallClock())
            camera.connect()
            camera.disconnect()
        if self.camera_kind == "sim":
            return
        camera = self._make_camera(WallClock())
        camera.connect()
        camera.disconnect()

    def close(self) -> None:
        for device in (*self._further_cameras.values(), self._camera, self._robot):
            if device is not None:
                try:
                    device.disconnect()
                except Exception:  # closing must not hide the error that got us here
                    continue
        self._camera = self._robot = None
        self._further_cameras = {}

    def __enter__(self) -> Station:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stop_robot(self) -> None:
        if self._robot is not None:
            self._robot.stop()

    # -- factories --------------------------------------------------------------------------

    def _make_hardware_robot(self, clock: Clock) -> Robot:
        return HARDWARE_ROBOTS[self.robot_kind](clock, self.protocol, self.robot_options)

    def _make_camera(self, clock: Clock) -> Camera:
        if self._camera_factory is not None:
            return self._camera_factory(clock, self.protocol, self.resolution)
        assert self._camera_source is not None
        factory = CAMERAS[self.camera_kind]
        return factory(self._camera_source, clock, self.protocol, self.resolution)

    def _real_further(self) -> list[_FurtherSpec]:
        return [s for s in self.further if s.kind != "sim"]

    def _make_further(self, spec: _FurtherSpec, clock: Clock) -> Camera:
        c = spec.config
        assert spec.source is not None
        resolution = self.camera_resolutions[c.name]
        return CAMERAS[spec.kind](spec.source, clock, self.protocol, resolution, config=c)

    def _sim_views(self) -> list[Any]:
        return [
            SimView(
                s.config.name,
                s.source or "side",
                s.config.fps,
                *self.camera_resolutions[s.config.name],
            )
            for s in self.further
            if s.kind == "sim"
        ]

    def _further_of(self, rig: Any, clock: Clock) -> dict[str, Camera]:
        """The episode's further cameras: the rig's simulated views and the real ones
        (the session's on hardware, else made on the episode's ``clock``)."""
        cameras: dict[str, Camera] = {}
        for spec in self.further:
            name = spec.config.name
            if spec.kind == "sim":
                cameras[name] = SimCamera(rig, name)
            elif self.hardware:
                cameras[name] = self._further_cameras[name]
            else:
                cameras[name] = self._make_further(spec, clock)
        return cameras

    def _sim_config(self, planned: PlannedEpisode, label: SampleLabel) -> Any:
        sample = self.protocol.sample(planned.sample)
        return SimConfig(
            width_px=self.resolution[0],
            height_px=self.resolution[1],
            fps=self.protocol.camera.fps,
            seed=episode_seed(self.protocol.seed, planned.sample, planned.repetition),
            repetition=planned.repetition,
            viscosity_cp=label.viscosity_cp,
            density_kg_m3=label.density_kg_m3 or 1000.0,
            dye_bgr=label.dye_bgr,
            fill_ml=sample.fill_ml,
            temperature_c=sample.temperature_c,
            start_time_ns=time.time_ns(),
            home_position_m=tuple(self.protocol.motion.start_position_m),
            fluid_class="" if sample.fluid == GLYCEROL else sample.fluid,
        )

    # -- per episode ------------------------------------------------------------------------

    def _following_rig(self, planned: PlannedEpisode, label: SampleLabel) -> EpisodeRig:
        """A real robot filmed by the simulated camera: a fresh lab on the session's wall clock,
        its hand at the robot's measured position and then following it."""

        assert self._robot is not None and self._wall_clock is not None
        position = self._robot.read_state().ee_position_m
        config = dataclasses.replace(
            self._sim_config(planned, label),
            start_time_ns=self._wall_clock.now_ns(),
            home_position_m=tuple(float(v) for v in position),
        )
        rig = SimRig(config, paced=False, render_frames=True, views=self._sim_views())
        robot = FollowingRobot(self._robot, rig)
        return EpisodeRig(
            self._wall_clock,
            robot,
            SimCamera(rig),
            is_virtual=False,
            sim_config=config,
            further_cameras=self._further_of(rig, self._wall_clock),
        )

    def _move_to_start(self, robot: Robot) -> None:
        m = self.protocol.motion
        position = robot.read_state().ee_position_m
        offset = [s - p for s, p in zip(m.start_position_m, position, strict=True)]
        distance_m = math.sqrt(sum(v * v for v in offset))
        if distance_m <= 0.005:
            return
        if distance_m > m.start_tolerance_m:
            raise CollectionError(
                f"the hand is at {tuple(round(v, 3) for v in position)} m, "
                f"{distance_m:.3f} m from motion.start_position_m {m.start_position_m} "
                f"(tolerance {m.start_tolerance_m} m): jog the robot near the start pose or "
                "fix the protocol"
            )
        duration_s = max(1.0, distance_m / MOVE_TO_START_SPEED_M_S)
        try:
            robot.move_linear((offset[0], offset[1], offset[2]), duration_s)
        except RobotError as error:
            raise CollectionError(f"cannot move to the start pose: {error}") from None
        wait_for_robot(robot, "the move to the start pose", duration_s + 5.0)

    def prepare(self) -> None:
        """Before the operator loads a sample: fingers open, hand at the start pose — also
        after a fault that left the bottle held or the hand mid-push. No-op in the sim
        (each simulated episode starts at home with open fingers)."""
        if not self.hardware:
            return
        assert self._robot is not None
        m = self.protocol.motion
        try:
            self._robot.open_gripper(m.open_width_m, m.grasp_speed_m_s)
        except RobotError as error:
            raise CollectionError(f"cannot open the gripper: {error}") from None
        wait_for_robot(self._robot, "opening the gripper", 5.0)
        self._move_to_start(self._robot)

    def check_plan(self, todo: list[PlannedEpisode], labels: dict[str, SampleLabel]) -> None:
        """Build every planned episode's simulated lab, faults included, before anything is
        written: a fault value the lab refuses stops the session here, not at its episode.

        Raises:
            CollectionError: one line per episode whose lab cannot be built.
        """
        if self.hardware and self.camera_kind != "sim":
            return
        problems = []
        for planned in todo:
            faults = [
                f for f in self.protocol.sim_faults if f.hits(planned.sample, planned.repetition)
            ]
            try:
                with_fault_physics(self._sim_config(planned, labels[planned.sample]), faults)
            except VisclabError as error:
                kinds = ", ".join(f.kind for f in faults) or "no sim_faults"
                problems.append(f"{planned.stem} ({kinds}): {error}")
        if problems:
            raise CollectionError(
                "the simulated lab refuses these episodes (check the protocol's sim_faults "
                "values): " + "; ".join(problems)
            )

    @contextmanager
    def episode(self, planned: PlannedEpisode, label: SampleLabel) -> Iterator[EpisodeRig]:
        """The rig of one episode (call :meth:`prepare` first on hardware)."""
        if self.hardware and self.camera_kind == "sim":
            yield self._following_rig(planned, label)
            return
        if self.hardware:
            assert self._robot is not None and self._camera is not None
            assert self._wall_clock is not None
            further = dict(self._further_cameras)
            yield EpisodeRig(
                self._wall_clock, self._robot, self._camera, False, further_cameras=further
            )
            return

        config = self._sim_config(planned, label)
        faults = [f for f in self.protocol.sim_faults if f.hits(planned.sample, planned.repetition)]
        config = with_fault_physics(config, faults)
        rig = SimRig(
            config,
            paced=not self.fast,
            render_frames=self.camera_kind == "sim",
            faults=faults,
            views=self._sim_views(),
        )
        robot = SimRobot(rig)
        camera = SimCamera(rig) if self.camera_kind == "sim" else self._make_camera(rig.clock)
        further = self._further_of(rig, rig.clock)
        virtual = self.camera_kind == "sim" and not self._real_further()
        robot.connect()
        opened: list[Camera] = []
        try:
            for device in (camera, *further.values()):
                device.connect()
                opened.append(device)
            yield EpisodeRig(
                rig.clock, robot, camera, virtual, sim_config=config, further_cameras=further
            )
        finally:
            for device in reversed(opened):
                device.disconnect()
            robot.disconnect()


@dataclass(frozen=True)
class _FurtherSpec:
    """A protocol's further camera with its backend parsed (kind, source or sim view)."""

    config: CameraConfig
    kind: str
    source: str | None


def with_fault_physics(config: Any, faults: list[Any]) -> Any:
    """The sim config with a ``weak_grasp`` fault's lower fingertip friction and a
    ``wrong_fill`` fault's fill."""
    episode = EpisodeFaults(faults)
    friction, fill = episode.friction_factor(), episode.fill_factor()
    if friction == 1.0 and fill == 1.0:
        return config
    return dataclasses.replace(
        config,
        friction_coefficient=config.friction_coefficient * friction,
        fill_ml=config.fill_ml * fill,
    )
