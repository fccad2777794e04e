"""How each log record becomes MCAP message bytes, and back: the on-disk format in one place.

Topic by topic (encodings and schema names are :data:`visclab.formats.log_schema.TOPICS`):

``/camera/color``
    ``foxglove.CompressedImage``: ``timestamp`` = capture time, ``frame_id`` = ``camera``,
    ``format`` = ``jpeg``, ``data`` = the JPEG bytes exactly as captured. The MCAP message
    ``sequence`` is the camera frame index and ``publish_time`` the capture time, so counts,
    gaps and drops can be computed without parsing any protobuf.
``/camera/calibration``
    ``foxglove.CameraCalibration``: ``K`` (row-major 3 × 3), ``P`` = ``[K | 0]``, ``R`` = I,
    ``distortion_model`` = ``plumb_bob`` with no coefficients unless given.
``/robot/joint_states``
    ``sensor_msgs/msg/JointState``: the 7 arm joints, position (rad), velocity (rad/s) and
    effort (N m), every value measured. (Formats 1 and 2 added the 2 finger joints, in
    metres, with NaN velocity and effort.)
``/robot/ee_pose``
    ``foxglove.PoseInFrame`` in ``panda_link0``; quaternion (x, y, z, w).
``/robot/ee_wrench``
    ``geometry_msgs/msg/WrenchStamped``: estimated external force (N) / torque (N m) at the
    end effector, expressed in ``panda_link0``.
``/robot/gripper/width``, ``…/grasp_force``, ``…/grasped``, ``…/finger_positions``
    ``std_msgs/msg/Float64MultiArray``, one quantity each (format 3): the gripper width
    (m), the commanded grasp force (N, 0 when open), grasped (1.0 or 0.0) and the two
    finger positions (m). ``layout.dim[0].label`` names the quantity and its unit
    (:data:`FLOAT_ARRAY_LABELS`); there is no header: the stamp is the message's
    ``publish_time``. Rerun's MCAP loader plots each as its own series, Foxglove's plot
    panel as ``.data[0]``…
``/robot/ee_pose/position``, ``/robot/ee_wrench/force``, ``/robot/ee_wrench/torque``
    the same type: copies of the hand position (m), force (N) and torque (N m), so a
    generic viewer plots them (Rerun's loader plots neither ``PoseInFrame`` nor
    ``WrenchStamped``); readers take the values from the typed topics above.
``/robot/gripper`` (formats 1 and 2)
    ``sensor_msgs/msg/JointState`` with three named "joints" whose ``position`` carries
    ``gripper_width`` (m), ``grasp_force`` (commanded, N) and ``grasped`` (1.0 or 0.0);
    velocity and effort empty. Still read (:func:`decode_joint_state_cdr`).
``/episode/events``
    ``foxglove.Log``: ``name`` = event name, ``message`` = ``name`` or ``"name: detail"``,
    level INFO for phase markers, WARNING for ``frame_dropped``, ERROR for faults/aborts.
``/camera/timing``
    JSON ``{"frame_index", "clock", "arrival_time_ns", "device_time_ns", "offset_ns",
    "drift_ppm", "residual_ns"}`` per real-camera frame (log format 2): which clock the
    frame's stamp came from and how it was mapped (:class:`~visclab.formats.log_schema.
    CameraTiming`); ``publish_time`` and ``sequence`` as on ``/camera/color``.
``/sim/fluid_surface``
    JSON ``{"frame_index": int, "x_m": [...], "height_m": [...]}`` (simulated lab only).
``/tf``, ``/robot_description``, ``/sim/scene``
    the 3D scene: see :mod:`visclab.episode_log.scene_codec`.

All robot topics of one :class:`RobotStateSample` carry the same stamp (``header.stamp``
or ``timestamp``, where the type has one) and the same ``publish_time``: the reader joins
them on it.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import DecodeError
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_ros2._dynamic import serialize_dynamic

from visclab.formats.log_schema import (
    ARM_JOINT_NAMES,
    BASE_FRAME,
    CAMERA_FRAME,
    DEPTH_ENCODING,
    EVENT_ABORTED,
    EVENT_FAULT,
    EVENT_FRAME_DROPPED,
    FINGER_JOINT_NAMES,
    TOPIC_EE_FORCE,
    TOPIC_EE_POSITION,
    TOPIC_EE_TORQUE,
    TOPIC_FINGER_POSITIONS,
    TOPIC_GRASP_FORCE,
    TOPIC_GRASPED,
    TOPIC_GRIPPER_WIDTH,
    CameraTiming,
    EpisodeEvent,
    RobotStateSample,
)

JOINT_STATE_NAMES = ARM_JOINT_NAMES
LEGACY_JOINT_STATE_NAMES = (*ARM_JOINT_NAMES, *FINGER_JOINT_NAMES)
"""``/robot/joint_states`` of formats 1 and 2: the arm, then the fingers."""
GRIPPER_NAMES = ("gripper_width", "grasp_force", "grasped")
"""The "joints" of the format 1 and 2 ``/robot/gripper`` record."""
FLUID_SURFACE_JSON_SCHEMA = json.dumps(
    {
        "title": "visclab.FluidSurface",
        "type": "object",
        "properties": {
            "frame_index": {"type": "integer"},
            "x_m": {"type": "array", "items": {"type": "number"}},
            "height_m": {"type": "array", "items": {"type": "number"}},
        },
    }
).encode()
CAMERA_TIMING_JSON_SCHEMA = json.dumps(
    {
        "title": "visclab.CameraTiming",
        "type": "object",
        "properties": {
            "frame_index": {"type": "integer"},
            "clock": {"type": "string"},
            "arrival_time_ns": {"type": "integer"},
            "device_time_ns": {"type": ["integer", "null"]},
            "offset_ns": {"type": "integer"},
            "drift_ppm": {"type": "number"},
            "residual_ns": {"type": "integer"},
        },
    }
).encode()
JSON_SCHEMAS = {
    "visclab.FluidSurface": FLUID_SURFACE_JSON_SCHEMA,
    "visclab.CameraTiming": CAMERA_TIMING_JSON_SCHEMA,
}

# ROS 2 concatenated message definitions (the text a ROS 2 recorder would store), so no ROS
# install is needed to write or read these topics.
_SEPARATOR = "=" * 80
_HEADER_MSGDEF = f"""{_SEPARATOR}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_SEPARATOR}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
JOINT_STATE_MSGDEF = (
    """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
"""
    + _HEADER_MSGDEF
)
WRENCH_STAMPED_MSGDEF = (
    """std_msgs/Header header
geometry_msgs/Wrench wrench
"""
    + _HEADER_MSGDEF
    + f"""{_SEPARATOR}
MSG: geometry_msgs/Wrench
geometry_msgs/Vector3 force
geometry_msgs/Vector3 torque
{_SEPARATOR}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
)
FLOAT64_MULTI_ARRAY_MSGDEF = f"""std_msgs/MultiArrayLayout layout
float64[] data
{_SEPARATOR}
MSG: std_msgs/MultiArrayLayout
std_msgs/MultiArrayDimension[] dim
uint32 data_offset
{_SEPARATOR}
MSG: std_msgs/MultiArrayDimension
string label
uint32 size
uint32 stride
"""
ROS2_MSGDEFS = {
    "sensor_msgs/msg/JointState": JOINT_STATE_MSGDEF,
    "std_msgs/msg/Float64MultiArray": FLOAT64_MULTI_ARRAY_MSGDEF,
    "geometry_msgs/msg/WrenchStamped": WRENCH_STAMPED_MSGDEF,
    "std_msgs/msg/String": "string data\n",
}

_NAN = float("nan")


def reference_ros2_encoder(datatype: str) -> Callable[[Any], bytes]:
    """``mcap-ros2-support``'s generic CDR encoder for one of :data:`ROS2_MSGDEFS`.

    The writer uses the template encoders below (:func:`encode_joint_state` …, 6–11 ×
    faster); the tests check they produce byte-identical messages to this one, fed the
    dicts of :func:`joint_state_message` and friends.
    """
    return serialize_dynamic(datatype, ROS2_MSGDEFS[datatype])[datatype]


class _CdrBuffer:
    """Little-endian CDR (XCDR1, as ROS 2 writes it), used to lay out the templates:
    alignment is relative to the end of the 4-byte encapsulation header."""

    __slots__ = ("data",)

    def __init__(self) -> None:
        self.data = bytearray(b"\x00\x01\x00\x00")

    def align(self, size: int) -> None:
        padding = -(len(self.data) - 4) % size
        if padding:
            self.data += bytes(padding)

    def uint32(self, value: int) -> None:
        self.align(4)
        self.data += _U32.pack(value)

    def header(self, time_ns: int, frame_id: str) -> None:
        sec, nanosec = divmod(int(time_ns), 1_000_000_000)
        self.align(4)
        self.data += _STAMP.pack(sec, nanosec)
        self.string(frame_id)

    def string(self, value: str) -> None:
        encoded = value.encode()
        self.uint32(len(encoded) + 1)
        self.data += encoded + b"\x00"

    def strings(self, values: tuple[str, ...]) -> None:
        self.uint32(len(values))
        for value in values:
            self.string(value)


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


class _CdrTemplate:
    """A CDR message whose strings and sequence lengths never change (frame id, joint
    names): its bytes are laid out once, and each message only fills in the stamp and the
    doubles — 2.5–3 × faster than encoding field by field, which matters at 100 Hz in the
    recorder's writer thread.

    Args:
        names: the ``string[]`` after the header, or None for a message without one.
        double_runs: the length of each float64 run that follows, in order;
            ``sequence=True`` gives them length prefixes (``float64[]``), False makes them
            fixed fields (``geometry_msgs/Vector3`` members).
    """

    __slots__ = ("_runs", "_template")

    def __init__(
        self,
        frame_id: str,
        names: tuple[str, ...] | None,
        double_runs: tuple[int, ...],
        *,
        sequence: bool,
    ) -> None:
        buffer = _CdrBuffer()
        buffer.header(0, frame_id)
        if names is not None:
            buffer.strings(names)
        runs: list[tuple[struct.Struct, int]] = []
        for count in double_runs:
            if sequence:
                buffer.uint32(count)
            if count:
                buffer.align(8)
                runs.append((struct.Struct(f"<{count}d"), len(buffer.data)))
                buffer.data += bytes(8 * count)
        self._template = bytes(buffer.data)
        self._runs = tuple(runs)

    def pack(self, time_ns: int, *values: tuple[float, ...]) -> bytes:
        """The message with this stamp and one tuple of doubles per non-empty run."""
        data = bytearray(self._template)
        _STAMP.pack_into(data, 4, *divmod(int(time_ns), 1_000_000_000))
        for (run, offset), run_values in zip(self._runs, values, strict=True):
            run.pack_into(data, offset, *run_values)
        return bytes(data)


class _FloatArrayTemplate:
    """A ``std_msgs/msg/Float64MultiArray`` with one labelled dimension of ``count``
    values: everything but the doubles is laid out once."""

    __slots__ = ("_offset", "_run", "_template")

    def __init__(self, label: str, count: int) -> None:
        buffer = _CdrBuffer()
        buffer.uint32(1)  # layout.dim: one dimension
        buffer.string(label)
        buffer.uint32(count)  # size
        buffer.uint32(count)  # stride
        buffer.uint32(0)  # layout.data_offset
        buffer.uint32(count)  # data's length
        buffer.align(8)
        self._offset = len(buffer.data)
        buffer.data += bytes(8 * count)
        self._template = bytes(buffer.data)
        self._run = struct.Struct(f"<{count}d")

    def pack(self, values: tuple[float, ...]) -> bytes:
        data = bytearray(self._template)
        self._run.pack_into(data, self._offset, *values)
        return bytes(data)


_JOINT_STATE = _CdrTemplate(BASE_FRAME, JOINT_STATE_NAMES, (7, 7, 7), sequence=True)
_LEGACY_JOINT_STATE = _CdrTemplate(BASE_FRAME, LEGACY_JOINT_STATE_NAMES, (9, 9, 9), sequence=True)
_GRIPPER = _CdrTemplate(BASE_FRAME, GRIPPER_NAMES, (3, 0, 0), sequence=True)
_WRENCH = _CdrTemplate(BASE_FRAME, None, (6,), sequence=False)
_NAN_PAIR = (float("nan"), float("nan"))

FLOAT_ARRAY_LABELS: dict[str, tuple[str, int]] = {
    TOPIC_GRIPPER_WIDTH: ("gripper_width_m", 1),
    TOPIC_GRASP_FORCE: ("grasp_force_n", 1),
    TOPIC_GRASPED: ("grasped_0_or_1", 1),
    TOPIC_FINGER_POSITIONS: ("finger_positions_m", 2),
    TOPIC_EE_POSITION: ("ee_position_xyz_m", 3),
    TOPIC_EE_FORCE: ("ee_force_xyz_n", 3),
    TOPIC_EE_TORQUE: ("ee_torque_xyz_nm", 3),
}
"""topic -> (``layout.dim[0].label``, number of values) of each Float64MultiArray topic."""
_FLOAT_ARRAYS = {
    topic: _FloatArrayTemplate(label, count) for topic, (label, count) in FLOAT_ARRAY_LABELS.items()
}


def float_array_values(sample: RobotStateSample) -> dict[str, tuple[float, ...]]:
    """The values each Float64MultiArray topic carries for one sample."""
    return {
        TOPIC_GRIPPER_WIDTH: (float(sample.gripper_width_m),),
        TOPIC_GRASP_FORCE: (float(sample.grasp_force_n),),
        TOPIC_GRASPED: (1.0 if sample.grasped else 0.0,),
        TOPIC_FINGER_POSITIONS: tuple(map(float, sample.finger_positions_m)),
        TOPIC_EE_POSITION: tuple(map(float, sample.ee_position_m)),
        TOPIC_EE_FORCE: tuple(map(float, sample.ee_force_n)),
        TOPIC_EE_TORQUE: tuple(map(float, sample.ee_torque_nm)),
    }


def encode_float_arrays(sample: RobotStateSample) -> list[tuple[str, bytes]]:
    """(topic, bytes) of every Float64MultiArray topic for one sample; identical to
    encoding :func:`float_array_message` with the reference encoder."""
    return [
        (topic, _FLOAT_ARRAYS[topic].pack(values))
        for topic, values in float_array_values(sample).items()
    ]


def float_array_message(topic: str, values: tuple[float, ...]) -> dict[str, Any]:
    label, count = FLOAT_ARRAY_LABELS[topic]
    return {
        "layout": {"dim": [{"label": label, "size": count, "stride": count}], "data_offset": 0},
        "data": [float(v) for v in values],
    }


def decode_float_array_cdr(data: bytes) -> tuple[str, tuple[float, ...]]:
    """``std_msgs/msg/Float64MultiArray`` -> (first dimension's label or "", data).

    Raises:
        ValueError, struct.error: not a little-endian CDR Float64MultiArray.
    """
    cursor = _CdrCursor(data)
    labels = []
    for _ in range(cursor.uint32()):
        labels.append(cursor.string())
        cursor.uint32()  # size
        cursor.uint32()  # stride
    cursor.uint32()  # data_offset
    return (labels[0] if labels else ""), cursor.float64_sequence()


def encode_joint_state(sample: RobotStateSample) -> bytes:
    """``/robot/joint_states`` (``sensor_msgs/msg/JointState``, the 7 arm joints) for one
    sample; identical to encoding :func:`joint_state_message` with the reference encoder."""
    return _JOINT_STATE.pack(
        sample.time_ns,
        tuple(sample.joint_positions_rad),
        tuple(sample.joint_velocities_rad_s),
        tuple(sample.joint_efforts_nm),
    )


def encode_legacy_joint_state(sample: RobotStateSample) -> bytes:
    """``/robot/joint_states`` as formats 1 and 2 wrote it (arm and fingers, NaN finger
    velocity and effort): kept so tests can build a log of the old layout."""
    return _LEGACY_JOINT_STATE.pack(
        sample.time_ns,
        (*sample.joint_positions_rad, *sample.finger_positions_m),
        (*sample.joint_velocities_rad_s, *_NAN_PAIR),
        (*sample.joint_efforts_nm, *_NAN_PAIR),
    )


def encode_legacy_gripper(sample: RobotStateSample) -> bytes:
    """``/robot/gripper`` as formats 1 and 2 wrote it (``sensor_msgs/msg/JointState``);
    see :func:`legacy_gripper_message`."""
    return _GRIPPER.pack(
        sample.time_ns,
        (sample.gripper_width_m, sample.grasp_force_n, 1.0 if sample.grasped else 0.0),
    )


def encode_wrench(sample: RobotStateSample) -> bytes:
    """``/robot/ee_wrench`` (``geometry_msgs/msg/WrenchStamped``); see
    :func:`wrench_message`."""
    return _WRENCH.pack(sample.time_ns, (*sample.ee_force_n, *sample.ee_torque_nm))


class _CdrCursor:
    """Reads what :class:`_CdrBuffer` writes (little-endian CDR only)."""

    __slots__ = ("data", "offset")

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[0:2] != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        self.data = data
        self.offset = 4

    def _align(self, size: int) -> None:
        self.offset += -(self.offset - 4) % size

    def uint32(self) -> int:
        self._align(4)
        (value,) = _U32.unpack_from(self.data, self.offset)
        self.offset += 4
        return int(value)

    def stamp_ns(self) -> int:
        self._align(4)
        sec, nanosec = _STAMP.unpack_from(self.data, self.offset)
        self.offset += 8
        return int(sec) * 1_000_000_000 + int(nanosec)

    def string(self) -> str:
        length = self.uint32()
        value = self.data[self.offset : self.offset + length - 1].decode()
        self.offset += length
        return value

    def float64s(self, count: int) -> tuple[float, ...]:
        if count == 0:
            return ()
        self._align(8)
        values = struct.unpack_from(f"<{count}d", self.data, self.offset)
        self.offset += 8 * count
        return values

    def float64_sequence(self) -> tuple[float, ...]:
        return self.float64s(self.uint32())


def decode_joint_state_cdr(
    data: bytes,
) -> tuple[int, tuple[str, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """``sensor_msgs/msg/JointState`` -> (stamp ns, names, position, velocity, effort).

    Raises:
        ValueError, struct.error: not a little-endian CDR JointState.
    """
    cursor = _CdrCursor(data)
    stamp_ns = cursor.stamp_ns()
    cursor.string()  # frame_id
    names = tuple(cursor.string() for _ in range(cursor.uint32()))
    position = cursor.float64_sequence()
    velocity = cursor.float64_sequence()
    effort = cursor.float64_sequence()
    return stamp_ns, names, position, velocity, effort


def decode_wrench_stamped_cdr(
    data: bytes,
) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """``geometry_msgs/msg/WrenchStamped`` -> (stamp ns, force N, torque N m)."""
    cursor = _CdrCursor(data)
    stamp_ns = cursor.stamp_ns()
    cursor.string()  # frame_id
    fx, fy, fz, tx, ty, tz = cursor.float64s(6)
    return stamp_ns, (fx, fy, fz), (tx, ty, tz)


def _stamp(time_ns: int) -> dict[str, int]:
    sec, nanosec = divmod(int(time_ns), 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (decoded) -> int nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _timestamp(time_ns: int) -> Timestamp:
    ts = Timestamp()
    ts.FromNanoseconds(int(time_ns))
    return ts


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _length_delimited(field_number: int, payload: bytes) -> bytes:
    return _varint(field_number << 3 | 2) + _varint(len(payload)) + payload


_IMAGE_TAIL = _length_delimited(3, b"jpeg") + _length_delimited(4, CAMERA_FRAME.encode())


def _image_tail(frame_id: str) -> bytes:
    if frame_id == CAMERA_FRAME:
        return _IMAGE_TAIL
    return _length_delimited(3, b"jpeg") + _length_delimited(4, frame_id.encode())


def encode_image(jpeg: bytes, capture_time_ns: int, frame_id: str = CAMERA_FRAME) -> bytes:
    """``foxglove.CompressedImage`` wire bytes, built by hand so the (large) JPEG is copied
    once; byte-identical to ``SerializeToString`` (fields in number order: timestamp 1,
    data 2, format 3, frame_id 4). ``frame_id``: the camera's ``/tf`` frame."""
    seconds, nanos = divmod(int(capture_time_ns), 1_000_000_000)
    timestamp = b""
    if seconds:
        timestamp += b"\x08" + _varint(seconds)
    if nanos:
        timestamp += b"\x10" + _varint(nanos)
    head = _length_delimited(1, timestamp)
    if jpeg:
        head += b"\x12" + _varint(len(jpeg))
    return b"".join((head, jpeg, _image_tail(frame_id)))


def reference_encode_image(jpeg: bytes, capture_time_ns: int) -> bytes:
    """The same message through the protobuf library (used by tests as the reference)."""
    msg = CompressedImage(frame_id=CAMERA_FRAME, data=jpeg, format="jpeg")
    msg.timestamp.CopyFrom(_timestamp(capture_time_ns))
    return msg.SerializeToString()


def jpeg_size(jpeg: bytes) -> tuple[int, int]:
    """(width, height) from the JPEG's SOF marker, without decoding; (0, 0) if none."""
    i = 2
    n = len(jpeg)
    while i + 9 < n:
        if jpeg[i] != 0xFF:
            i += 1
            continue
        marker = jpeg[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7 or marker == 0xFF:
            i += 1 if marker == 0xFF else 2
            continue
        length = int.from_bytes(jpeg[i + 2 : i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height = int.from_bytes(jpeg[i + 5 : i + 7], "big")
            width = int.from_bytes(jpeg[i + 7 : i + 9], "big")
            return width, height
        i += 2 + length
    return 0, 0


def encode_camera_timing(frame_index: int, timing: CameraTiming) -> bytes:
    payload = {
        "frame_index": int(frame_index),
        "clock": timing.clock,
        "arrival_time_ns": int(timing.arrival_time_ns),
        "device_time_ns": None if timing.device_time_ns is None else int(timing.device_time_ns),
        "offset_ns": int(timing.offset_ns),
        "drift_ppm": float(timing.drift_ppm),
        "residual_ns": int(timing.residual_ns),
    }
    return json.dumps(payload, separators=(",", ":")).encode()


def decode_camera_timing(data: bytes) -> tuple[int, CameraTiming]:
    """-> (frame index, timing). Raises ValueError, KeyError, TypeError when malformed."""
    payload = json.loads(data)
    device = payload["device_time_ns"]
    return int(payload["frame_index"]), CameraTiming(
        clock=str(payload["clock"]),
        arrival_time_ns=int(payload["arrival_time_ns"]),
        device_time_ns=None if device is None else int(device),
        offset_ns=int(payload["offset_ns"]),
        drift_ppm=float(payload["drift_ppm"]),
        residual_ns=int(payload["residual_ns"]),
    )


def decode_image(data: bytes) -> tuple[bytes, int]:
    """-> (jpeg bytes, capture time ns)."""
    msg = CompressedImage()
    msg.ParseFromString(data)
    return msg.data, msg.timestamp.ToNanoseconds()


def encode_calibration(
    time_ns: int,
    width: int,
    height: int,
    k: np.ndarray,
    distortion: tuple[float, ...] = (),
    frame_id: str = CAMERA_FRAME,
) -> bytes:
    k = np.asarray(k, dtype=np.float64).reshape(3, 3)
    p = np.zeros((3, 4))
    p[:, :3] = k
    msg = CameraCalibration(
        frame_id=frame_id,
        width=int(width),
        height=int(height),
        distortion_model="plumb_bob",
        D=list(distortion),
        K=k.ravel().tolist(),
        R=np.eye(3).ravel().tolist(),
        P=p.ravel().tolist(),
    )
    msg.timestamp.CopyFrom(_timestamp(time_ns))
    return msg.SerializeToString()


def decode_calibration(data: bytes) -> tuple[int, int, int, np.ndarray]:
    """-> (time ns, width, height, K 3 × 3)."""
    msg = CameraCalibration()
    msg.ParseFromString(data)
    k = np.asarray(msg.K, dtype=np.float64).reshape(3, 3)
    return msg.timestamp.ToNanoseconds(), msg.width, msg.height, k


def encode_depth(depth_mm: np.ndarray, capture_time_ns: int, frame_id: str) -> bytes:
    """``foxglove.RawImage`` of a ``uint16`` (H, W) depth image in millimetres
    (:data:`DEPTH_ENCODING`, little-endian rows)."""
    depth = np.ascontiguousarray(depth_mm, dtype="<u2")
    if depth.ndim != 2:
        raise ValueError(f"a depth image is (H, W), not {depth.shape}")
    height, width = depth.shape
    msg = RawImage(
        frame_id=frame_id,
        width=width,
        height=height,
        encoding=DEPTH_ENCODING,
        step=2 * width,
        data=depth.tobytes(),
    )
    msg.timestamp.CopyFrom(_timestamp(capture_time_ns))
    return msg.SerializeToString()


def decode_depth(data: bytes) -> tuple[int, np.ndarray]:
    """-> (time ns, ``uint16`` (H, W) millimetres).

    Raises:
        ValueError: not a ``RawImage``, not :data:`DEPTH_ENCODING`, or its size and data
            disagree.
    """
    msg = RawImage()
    try:
        msg.ParseFromString(data)
    except DecodeError as error:
        raise ValueError(f"not a RawImage ({error})") from None
    if msg.encoding != DEPTH_ENCODING:
        raise ValueError(f"a depth image is {DEPTH_ENCODING}, not {msg.encoding!r}")
    if msg.step != 2 * msg.width or len(msg.data) != msg.step * msg.height:
        raise ValueError(
            f"a {msg.width}x{msg.height} depth image (step {msg.step}) holds {len(msg.data)} bytes"
        )
    depth = np.frombuffer(msg.data, dtype="<u2").reshape(msg.height, msg.width)
    return msg.timestamp.ToNanoseconds(), depth.astype(np.uint16)


def joint_state_message(sample: RobotStateSample) -> dict[str, Any]:
    return {
        "header": {"stamp": _stamp(sample.time_ns), "frame_id": BASE_FRAME},
        "name": list(JOINT_STATE_NAMES),
        "position": [*map(float, sample.joint_positions_rad)],
        "velocity": [*map(float, sample.joint_velocities_rad_s)],
        "effort": [*map(float, sample.joint_efforts_nm)],
    }


def legacy_joint_state_message(sample: RobotStateSample) -> dict[str, Any]:
    return {
        "header": {"stamp": _stamp(sample.time_ns), "frame_id": BASE_FRAME},
        "name": list(LEGACY_JOINT_STATE_NAMES),
        "position": [
            *map(float, sample.joint_positions_rad),
            *map(float, sample.finger_positions_m),
        ],
        "velocity": [*map(float, sample.joint_velocities_rad_s), _NAN, _NAN],
        "effort": [*map(float, sample.joint_efforts_nm), _NAN, _NAN],
    }


def wrench_message(sample: RobotStateSample) -> dict[str, Any]:
    fx, fy, fz = sample.ee_force_n
    tx, ty, tz = sample.ee_torque_nm
    return {
        "header": {"stamp": _stamp(sample.time_ns), "frame_id": BASE_FRAME},
        "wrench": {
            "force": {"x": float(fx), "y": float(fy), "z": float(fz)},
            "torque": {"x": float(tx), "y": float(ty), "z": float(tz)},
        },
    }


def legacy_gripper_message(sample: RobotStateSample) -> dict[str, Any]:
    return {
        "header": {"stamp": _stamp(sample.time_ns), "frame_id": BASE_FRAME},
        "name": list(GRIPPER_NAMES),
        "position": [
            float(sample.gripper_width_m),
            float(sample.grasp_force_n),
            1.0 if sample.grasped else 0.0,
        ],
        "velocity": [],
        "effort": [],
    }


def encode_pose(sample: RobotStateSample) -> bytes:
    msg = PoseInFrame(frame_id=BASE_FRAME)
    msg.timestamp.CopyFrom(_timestamp(sample.time_ns))
    px, py, pz = sample.ee_position_m
    qx, qy, qz, qw = sample.ee_orientation_xyzw
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = px, py, pz
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return msg.SerializeToString()


def decode_pose(data: bytes) -> tuple[int, tuple[float, float, float], tuple[float, ...]]:
    """-> (time ns, position m, quaternion xyzw)."""
    msg = PoseInFrame()
    msg.ParseFromString(data)
    p, o = msg.pose.position, msg.pose.orientation
    return msg.timestamp.ToNanoseconds(), (p.x, p.y, p.z), (o.x, o.y, o.z, o.w)


def event_level(name: str) -> int:
    if name in (EVENT_FAULT, EVENT_ABORTED):
        return Log.Level.ERROR
    if name == EVENT_FRAME_DROPPED:
        return Log.Level.WARNING
    return Log.Level.INFO


def encode_event(event: EpisodeEvent) -> bytes:
    text = f"{event.name}: {event.detail}" if event.detail else event.name
    msg = Log(level=event_level(event.name), message=text, name=event.name)
    msg.timestamp.CopyFrom(_timestamp(event.time_ns))
    return msg.SerializeToString()


def decode_event(data: bytes) -> EpisodeEvent:
    msg = Log()
    msg.ParseFromString(data)
    prefix = f"{msg.name}: "
    detail = msg.message[len(prefix) :] if msg.message.startswith(prefix) else ""
    return EpisodeEvent(time_ns=msg.timestamp.ToNanoseconds(), name=msg.name, detail=detail)


def encode_fluid_surface(frame_index: int, x_m: np.ndarray, height_m: np.ndarray) -> bytes:
    payload = {
        "frame_index": int(frame_index),
        "x_m": np.asarray(x_m, dtype=np.float64).tolist(),
        "height_m": np.asarray(height_m, dtype=np.float64).tolist(),
    }
    return json.dumps(payload, separators=(",", ":")).encode()


def decode_fluid_surface(data: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    payload = json.loads(data)
    return (
        int(payload["frame_index"]),
        np.asarray(payload["x_m"], dtype=np.float64),
        np.asarray(payload["height_m"], dtype=np.float64),
    )
