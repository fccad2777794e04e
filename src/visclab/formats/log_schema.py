"""Typed records of the episode log: the contract between collection, logging and processing.

The on-disk form of each record (topic, encoding, schema) is listed in :data:`TOPICS`;
``visclab.episode_log.writer`` and ``visclab.episode_log.reader`` are the only code that maps
between these records and MCAP messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

LOG_FORMAT_VERSION = 3
"""Version of the episode-log layout. Readers refuse versions they do not know.

1: the first layout. 2: adds ``/camera/timing`` (which clock each frame's stamp came
from, its arrival time and the clock mapping); version 1 logs read as before.
3: every robot quantity in a message type a generic viewer (Rerun's MCAP loader,
Foxglove's plot panel) plots in one unit:

* ``/robot/joint_states`` holds the 7 arm joints only (rad, rad/s, N m), every value
  measured; the finger joints, which had NaN velocity and effort and put metres in a
  plot of radians, move to ``/robot/gripper/finger_positions`` (m).
* ``/robot/gripper`` (a ``sensor_msgs/msg/JointState`` used as a record: width in m,
  force in N and grasped 0/1 in one array) is gone: ``/robot/gripper/width`` (m),
  ``/robot/gripper/grasp_force`` (N, commanded) and ``/robot/gripper/grasped`` (0 or 1)
  each carry one quantity.
* ``/robot/ee_pose`` and ``/robot/ee_wrench`` keep their types (``foxglove.PoseInFrame``,
  ``geometry_msgs/msg/WrenchStamped``: what ROS tools and Foxglove's 3D and plot panels
  read); copies for plotting, ``/robot/ee_pose/position`` (m), ``/robot/ee_wrench/force``
  (N) and ``/robot/ee_wrench/torque`` (N m), are added beside them.

The new topics are ``std_msgs/msg/Float64MultiArray`` (the one generic float type Rerun's
loader plots): one quantity each, its name and unit in ``layout.dim[0].label``, stamped
by the message's ``publish_time`` (the sample's time, as on every robot topic). Version 1
and 2 logs read as before (:data:`LEGACY_TOPICS`).

A camera that records depth adds a depth topic (:data:`TOPIC_CAMERA_DEPTH`) within
version 3: a topic a reader does not know is one it does not read."""

METADATA_NAME = "visclab.episode"
PROTOCOL_ATTACHMENT_NAME = "protocol.yaml"
CLOSE_METADATA_NAME = "visclab.episode.close"
"""Metadata written at a clean close: ``status`` (complete / aborted) and message counts."""
QA_METADATA_NAME = "visclab.episode.qa"
"""Metadata written at close by ``visclab.qa``: each check's value, limit and verdict."""
RECOVERY_METADATA_NAME = "visclab.recovery"
"""Metadata added by ``visclab recover``: the source file and what was lost."""

TOPIC_CAMERA = "/camera/color"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_CAMERA_TIMING = "/camera/timing"
TOPIC_CAMERA_DEPTH = "/camera/depth"
"""A camera's depth images (RealSense), only in logs whose camera records depth."""
DEPTH_TOPIC_SCHEMA = ("protobuf", "foxglove.RawImage")
DEPTH_ENCODING = "16UC1"
"""Depth pixels: unsigned 16-bit millimetres, 0 where the sensor has no depth (the ROS
convention for 16-bit depth, which Foxglove and Rerun read)."""
DEPTH_MM_PER_M = 1000.0
"""Depth counts per metre in :data:`DEPTH_ENCODING`."""
TOPIC_JOINT_STATES = "/robot/joint_states"
TOPIC_EE_POSE = "/robot/ee_pose"
TOPIC_EE_WRENCH = "/robot/ee_wrench"
TOPIC_GRIPPER = "/robot/gripper"
"""Format 1 and 2 only: the gripper as a ``JointState`` record (width, force, grasped)."""
TOPIC_GRIPPER_WIDTH = "/robot/gripper/width"
TOPIC_GRASP_FORCE = "/robot/gripper/grasp_force"
TOPIC_GRASPED = "/robot/gripper/grasped"
TOPIC_FINGER_POSITIONS = "/robot/gripper/finger_positions"
TOPIC_EE_POSITION = "/robot/ee_pose/position"
TOPIC_EE_FORCE = "/robot/ee_wrench/force"
TOPIC_EE_TORQUE = "/robot/ee_wrench/torque"
TOPIC_EVENTS = "/episode/events"
TOPIC_FLUID_SURFACE = "/sim/fluid_surface"
TOPIC_TF = "/tf"
TOPIC_ROBOT_DESCRIPTION = "/robot_description"
TOPIC_SIM_SCENE = "/sim/scene"
ROBOT_DESCRIPTION_ATTACHMENT_NAME = "panda.urdf"

TOPICS: dict[str, tuple[str, str]] = {
    TOPIC_CAMERA: ("protobuf", "foxglove.CompressedImage"),
    TOPIC_CALIBRATION: ("protobuf", "foxglove.CameraCalibration"),
    TOPIC_JOINT_STATES: ("ros2msg", "sensor_msgs/msg/JointState"),
    TOPIC_EE_POSE: ("protobuf", "foxglove.PoseInFrame"),
    TOPIC_EE_WRENCH: ("ros2msg", "geometry_msgs/msg/WrenchStamped"),
    TOPIC_GRIPPER_WIDTH: ("ros2msg", "std_msgs/msg/Float64MultiArray"),
    TOPIC_GRASP_FORCE: ("ros2msg", "std_msgs/msg/Float64MultiArray"),
    TOPIC_GRASPED: ("ros2msg", "std_msgs/msg/Float64MultiArray"),
    TOPIC_FINGER_POSITIONS: ("ros2msg", "std_msgs/msg/Float64MultiArray"),
    TOPIC_EE_POSITION: ("ros2msg", "std_msgs/msg/Float64MultiArray"),
    TOPIC_EE_FORCE: ("ros2msg", "std_msgs/msg/Float64MultiArray"),
    TOPIC_EE_TORQUE: ("ros2msg", "std_msgs/msg/Float64MultiArray"),
    TOPIC_EVENTS: ("protobuf", "foxglove.Log"),
    TOPIC_FLUID_SURFACE: ("json", "visclab.FluidSurface"),
    TOPIC_CAMERA_TIMING: ("json", "visclab.CameraTiming"),
    TOPIC_TF: ("protobuf", "foxglove.FrameTransforms"),
    TOPIC_ROBOT_DESCRIPTION: ("ros2msg", "std_msgs/msg/String"),
    TOPIC_SIM_SCENE: ("protobuf", "foxglove.PointCloud"),
}
"""topic -> (message encoding, schema name) of the current format, as in the design card
(which allows "a small schema" for the gripper)."""

LEGACY_TOPICS: dict[str, tuple[str, str]] = {
    TOPIC_GRIPPER: ("ros2msg", "sensor_msgs/msg/JointState"),
}
"""Topics of formats 1 and 2 that format 3 no longer writes; readers still read them.
Format 1 and 2 ``/robot/joint_states`` also held the two finger joints after the arm's
(positions in m, velocity and effort NaN)."""

REQUIRED_TOPICS = (TOPIC_CAMERA, TOPIC_JOINT_STATES, TOPIC_EE_POSE, TOPIC_EVENTS)

ARM_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")
BASE_FRAME = "panda_link0"
EE_FRAME = "panda_hand_tcp"
CAMERA_FRAME = "camera"

DEFAULT_CAMERA_NAME = "main"
"""The name of an episode's camera when the protocol names none (and of an old log's
only camera)."""


@dataclass(frozen=True, slots=True)
class CameraTopics:
    """Where one camera of an episode is logged.

    The primary camera (the protocol's first) keeps the single-camera topics
    (``/camera/color``, ``/camera/calibration``, ``/camera/timing``, ``/tf`` frame
    ``camera``), so every reader, the dataset build and the exports read it as they read
    any log; each further camera ``<name>`` has ``/camera/<name>/color``,
    ``/camera/<name>/calibration``, ``/camera/<name>/timing`` and the frame
    ``camera_<name>``. A camera that records depth adds ``/camera/depth`` (a further
    camera's: ``/camera/<name>/depth``).
    """

    name: str
    primary: bool
    color: str
    calibration: str
    timing: str
    frame: str
    depth: str


def camera_topics(name: str, *, primary: bool) -> CameraTopics:
    """The topics and ``/tf`` frame of camera ``name`` (see :class:`CameraTopics`)."""
    if primary:
        return CameraTopics(
            name,
            True,
            TOPIC_CAMERA,
            TOPIC_CALIBRATION,
            TOPIC_CAMERA_TIMING,
            CAMERA_FRAME,
            TOPIC_CAMERA_DEPTH,
        )
    base = f"/camera/{name}"
    return CameraTopics(
        name,
        False,
        f"{base}/color",
        f"{base}/calibration",
        f"{base}/timing",
        f"camera_{name}",
        f"{base}/depth",
    )


def camera_topic_schemas(topics: CameraTopics) -> dict[str, tuple[str, str]]:
    """A camera's topics -> (message encoding, schema name), as :data:`TOPICS` has them."""
    return {
        topics.color: TOPICS[TOPIC_CAMERA],
        topics.calibration: TOPICS[TOPIC_CALIBRATION],
        topics.timing: TOPICS[TOPIC_CAMERA_TIMING],
    }


# Event names of the recording protocol (phase markers), in the order they occur.
EVENT_RECORD_START = "record_start"
EVENT_SAMPLE_LOADED = "sample_loaded"
EVENT_GRASP_CLOSED = "grasp_closed"
EVENT_PUSH_START = "push_start"
EVENT_PUSH_ONSET = "push_onset"
"""When the measured hand began to move after ``push_start`` (the command returned)."""
EVENT_PUSH_END = "push_end"
EVENT_SETTLE_END = "settle_end"
EVENT_RELEASED = "released"
EVENT_RECORD_END = "record_end"
EVENT_FRAME_DROPPED = "frame_dropped"
EVENT_STATE_DROPPED = "state_dropped"
"""Streamed robot states lost because the recorder fell behind the robot's stream."""
EVENT_FAULT = "fault"
EVENT_ABORTED = "aborted"
PHASE_EVENTS = (
    EVENT_RECORD_START,
    EVENT_SAMPLE_LOADED,
    EVENT_GRASP_CLOSED,
    EVENT_PUSH_START,
    EVENT_PUSH_ONSET,
    EVENT_PUSH_END,
    EVENT_SETTLE_END,
    EVENT_RELEASED,
    EVENT_RECORD_END,
)


CLOCK_ARRIVAL = "arrival"
"""A frame stamped when it reached visclab: the device gave no timestamp of its own."""
CLOCK_EPISODE = "episode"
"""A frame stamped on the episode clock itself (the simulated camera)."""


@dataclass(frozen=True, slots=True)
class CameraTiming:
    """Where one frame's capture time came from.

    ``clock`` names the device clock the stamp was read from (``v4l2_buffer``,
    ``stream_pts``, ``realsense_hardware_clock``, ``realsense_global_time``…) or
    :data:`CLOCK_ARRIVAL`. The capture time is ``device_time_ns + offset_ns`` on the
    episode clock, with the offset (and the drift it includes) estimated online from
    the arrivals; ``residual_ns`` is the arrival time minus the capture time under the
    estimate at that frame (transport latency above the smallest seen).
    """

    clock: str
    arrival_time_ns: int
    device_time_ns: int | None = None
    offset_ns: int = 0
    drift_ppm: float = 0.0
    residual_ns: int = 0


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One camera frame: JPEG bytes as the camera sent them (or as encoded from its
    pixels), with its capture time and, for a real camera, where that time came from."""

    jpeg: bytes
    capture_time_ns: int
    frame_index: int
    width: int
    height: int
    timing: CameraTiming | None = None
    camera: str | None = None
    """The camera's name; None: the primary camera."""


@dataclass(frozen=True, slots=True)
class DepthFrame:
    """One depth image (:data:`DEPTH_ENCODING`: ``uint16`` millimetres, (H, W)), stamped
    on the episode clock; ``frame_index`` is the depth stream's own frame number."""

    depth_mm: np.ndarray
    capture_time_ns: int
    frame_index: int
    camera: str | None = None
    """The camera's name; None: the primary camera."""


@dataclass(frozen=True, slots=True)
class RobotStateSample:
    """One robot state sample, as measured (not as commanded), in SI units.

    Poses are in the robot base frame; quaternions are (x, y, z, w).

    Sign convention, the same for every backend: the wrench and the joint efforts are the
    **external load acting on the robot**, positive as the environment acts on it.
    ``ee_force_n`` / ``ee_torque_nm`` are the force and torque the environment (a held
    bottle included) exerts on the hand, base frame, so a held bottle's weight shows as
    about ``-m g`` along z when the driver has no load model (franka-interface never sets
    one). ``joint_efforts_nm`` are the joint torques that external load causes, ``Jᵀ F``:
    not the total measured torque, which includes gravity. libfranka reports the
    opposite sign (``O_F_ext_hat_K`` and ``tau_ext_hat_filtered`` are what the robot
    exerts on its environment), so the frankapy and franky backends negate both.

    ``time_ns`` is on the episode clock: the robot's own measurement time mapped onto it
    where the driver reports one, else the time of the reading.
    """

    time_ns: int
    joint_positions_rad: tuple[float, ...]  # 7 arm joints
    joint_velocities_rad_s: tuple[float, ...]  # 7
    joint_efforts_nm: tuple[float, ...]  # 7
    finger_positions_m: tuple[float, float]
    ee_position_m: tuple[float, float, float]
    ee_orientation_xyzw: tuple[float, float, float, float]
    ee_force_n: tuple[float, float, float]
    ee_torque_nm: tuple[float, float, float]
    gripper_width_m: float
    grasp_force_n: float  # the commanded grasp force; 0 when open
    grasped: bool


@dataclass(frozen=True, slots=True)
class EpisodeEvent:
    """A phase marker or fault. ``name`` is one of the ``EVENT_*`` names or free text."""

    time_ns: int
    name: str
    detail: str = ""


TEMPERATURE_RANGE_C = (-50.0, 150.0)
"""Sample temperatures a log and a dataset accept (water and glycerol are liquid here)."""
MAX_CAMERA_FPS = 1000.0
MAX_DENSITY_KG_M3 = 1e5

_FLOAT_LIMITS: dict[str, tuple[float, float, bool]] = {
    # field: (low, high, low excluded); viscosity_cp's range is a label question, see
    # visclab.episode_log.summary.label_problem
    "density_kg_m3": (0.0, MAX_DENSITY_KG_M3, True),
    "concentration_percent": (0.0, 100.0, False),
    "temperature_c": (*TEMPERATURE_RANGE_C, False),
    "camera_fps": (0.0, MAX_CAMERA_FPS, True),
}


class MetadataValueError(ValueError):
    """A ``visclab.episode`` field holds a value visclab never writes (not a number, not
    finite, out of range): the record was edited or is damaged."""


def parse_float_field(name: str, text: str) -> float:
    """A float field of the record: a finite number inside the field's limits."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise MetadataValueError(f"{name} = {text!r} (not a number)") from None
    if not math.isfinite(value):
        raise MetadataValueError(f"{name} = {text!r} (not a finite number)")
    if name in _FLOAT_LIMITS:
        low, high, low_excluded = _FLOAT_LIMITS[name]
        if value > high or value < low or (low_excluded and value == low):
            interval = f"{'(' if low_excluded else '['}{low:g}, {high:g}]"
            raise MetadataValueError(f"{name} = {text!r} (outside {interval})")
    return value


def parse_int_field(name: str, text: str) -> int:
    """An int field of the record: a whole number, not negative."""
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise MetadataValueError(f"{name} = {text!r} (not a whole number)") from None
    if value < 0:
        raise MetadataValueError(f"{name} = {text!r} (negative)")
    return value


@dataclass(slots=True)
class EpisodeMetadata:
    """What the ``visclab.episode`` MCAP metadata record holds.

    ``viscosity_provenance`` says how the label was computed (formula or table and its
    inputs). Values are stored as strings in MCAP; :meth:`to_record` and
    :meth:`from_record` do that conversion in one place.
    """

    episode_id: str
    session_id: str
    sample: str
    repetition: int
    fluid_class: str
    viscosity_cp: float
    viscosity_provenance: str
    density_kg_m3: float | None = None
    concentration_percent: float | None = None
    concentration_basis: str | None = None  # "wt" or "vol"
    temperature_c: float = 20.0
    protocol_name: str = ""
    protocol_sha256: str = ""
    robot_backend: str = ""
    camera_backend: str = ""
    software_version: str = ""
    clock: str = "monotonic clock expressed as epoch nanoseconds"
    camera_fps: float | None = None  # nominal rate: the reference for dropped frames
    cameras: str | None = None
    """The episode's camera names, comma-separated, the primary first (``main`` for a
    one-camera protocol); absent in logs written before several cameras (one camera,
    :data:`DEFAULT_CAMERA_NAME`). A further camera ``<name>``'s backend, rate and
    resolution are in ``extra`` as ``camera.<name>.backend``, ``.fps``, ``.resolution``;
    a camera that records depth (the primary one too) has ``camera.<name>.depth``, the
    depth stream's ``WxH``."""
    log_format_version: int = LOG_FORMAT_VERSION
    extra: dict[str, str] = field(default_factory=dict)

    _FLOATS = (
        "viscosity_cp",
        "density_kg_m3",
        "concentration_percent",
        "temperature_c",
        "camera_fps",
    )
    _INTS = ("repetition", "log_format_version")

    def camera_names(self) -> list[str]:
        """The cameras the episode recorded, the primary first."""
        names = [n.strip() for n in (self.cameras or "").split(",") if n.strip()]
        return names or [DEFAULT_CAMERA_NAME]

    def records_depth(self, name: str) -> bool:
        """Whether camera ``name`` records depth (its ``camera.<name>.depth`` is set)."""
        return bool(self.extra.get(f"camera.{name}.depth"))

    def camera_fps_of(self, name: str) -> float | None:
        """The nominal rate of camera ``name`` (the primary's is :attr:`camera_fps`)."""
        if name == self.camera_names()[0]:
            return self.camera_fps
        try:
            return parse_float_field("camera_fps", self.extra[f"camera.{name}.fps"])
        except (KeyError, MetadataValueError):
            return None

    def to_record(self) -> dict[str, str]:
        record: dict[str, str] = {}
        for name in self.__dataclass_fields__:
            if name == "extra":
                continue
            value = getattr(self, name)
            if value is not None:
                record[name] = repr(value) if isinstance(value, float) else str(value)
        for key, value in self.extra.items():
            record[f"extra.{key}"] = value
        return record

    @classmethod
    def from_record(cls, record: dict[str, str]) -> EpisodeMetadata:
        """Parse the stored strings.

        Raises:
            MetadataValueError: a number field is not a number, not finite or out of range.
            TypeError: a required field is missing.
        """
        kwargs: dict[str, Any] = {}
        extra: dict[str, str] = {}
        for key, value in record.items():
            if key.startswith("extra."):
                extra[key.removeprefix("extra.")] = value
            elif key in cls._FLOATS:
                kwargs[key] = parse_float_field(key, value)
            elif key in cls._INTS:
                kwargs[key] = parse_int_field(key, value)
            elif key in cls.__dataclass_fields__:
                kwargs[key] = value
        return cls(**kwargs, extra=extra)


@dataclass(frozen=True, slots=True)
class RobotStateArrays:
    """A whole episode's robot state as time-indexed arrays (N samples)."""

    time_ns: np.ndarray  # (N,) int64
    joint_positions_rad: np.ndarray  # (N, 7)
    joint_velocities_rad_s: np.ndarray  # (N, 7)
    joint_efforts_nm: np.ndarray  # (N, 7)
    finger_positions_m: np.ndarray  # (N, 2)
    ee_position_m: np.ndarray  # (N, 3)
    ee_orientation_xyzw: np.ndarray  # (N, 4)
    ee_force_n: np.ndarray  # (N, 3)
    ee_torque_nm: np.ndarray  # (N, 3)
    gripper_width_m: np.ndarray  # (N,)
    grasp_force_n: np.ndarray  # (N,)
    grasped: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return int(self.time_ns.shape[0])

    @classmethod
    def from_samples(cls, samples: list[RobotStateSample]) -> RobotStateArrays:
        """The samples as a log's reader returns them: one per stamp (the last written),
        in time order."""
        by_time = {int(s.time_ns): s for s in samples}
        rows = [by_time[t] for t in sorted(by_time)]

        def column(name: str, width: int) -> np.ndarray:
            values = [getattr(r, name) for r in rows]
            return np.asarray(values, dtype=np.float64).reshape(len(rows), width)

        return cls(
            time_ns=np.asarray(sorted(by_time), dtype=np.int64),
            joint_positions_rad=column("joint_positions_rad", 7),
            joint_velocities_rad_s=column("joint_velocities_rad_s", 7),
            joint_efforts_nm=column("joint_efforts_nm", 7),
            finger_positions_m=column("finger_positions_m", 2),
            ee_position_m=column("ee_position_m", 3),
            ee_orientation_xyzw=column("ee_orientation_xyzw", 4),
            ee_force_n=column("ee_force_n", 3),
            ee_torque_nm=column("ee_torque_nm", 3),
            gripper_width_m=column("gripper_width_m", 1).reshape(-1),
            grasp_force_n=column("grasp_force_n", 1).reshape(-1),
            grasped=np.asarray([bool(r.grasped) for r in rows], dtype=bool),
        )

    def ee_speed_m_s(self) -> np.ndarray:
        """End-effector translational speed from measured positions (N,), 0 at the ends."""
        if len(self) < 2:
            return np.zeros(len(self))
        t_s = self.time_ns.astype(np.float64) * 1e-9
        return np.linalg.norm(np.gradient(self.ee_position_m, t_s, axis=0), axis=1)
