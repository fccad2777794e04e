"""The 3D scene topics of the episode log, to and from MCAP message bytes.

``/tf``
    ``foxglove.FrameTransforms``, one message per robot state sample, stamped with it:
    every URDF joint's parent → child transform from forward kinematics of the measured
    joints (7 arm joints, flange, hand, TCP, 2 fingers) and, once the camera pose is
    known, ``panda_link0 → camera``. Each message holds the whole tree, so a viewer that
    opens the log at any time finds every frame connected to ``panda_link0``.
``/robot_description``
    ``std_msgs/msg/String`` (CDR): the URDF text, once, at the first state sample — the
    topic and schema Foxglove's 3D panel takes as a URDF layer's "topic" source. The same
    text is the ``panda.urdf`` attachment (``application/xml``).
``/sim/scene``
    ``foxglove.PointCloud`` in ``panda_link0`` (simulated lab only, one per camera frame):
    points of the bottle's outline and of the fluid's free surface, ``x y z`` float32
    and ``red green blue alpha`` uint8 (16 bytes a point). Rerun's MCAP loader turns it
    into ``Points3D``, Foxglove's 3D panel draws it as a point cloud.

The ``/tf`` encoder lays the protobuf bytes out by hand (frame ids and constant
translations are encoded once): it runs at 100 Hz in the recorder's writer thread.
Every double is written, zeros included (proto3 parsers read explicit zeros as zeros), so
the bytes differ from ``SerializeToString`` but decode to the same message; the tests
check that against the protobuf library.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

from visclab.formats.log_schema import BASE_FRAME, CAMERA_FRAME
from visclab.robot_model.kinematics import (
    FIXED_TRANSFORMS,
    HALF_ALPHA,
    Transform,
    arm_transforms,
    finger_transforms,
)

_U32 = struct.Struct("<I")
_POSE = struct.Struct("<BBBdBdBdBBBdBdBdBd")
_PIECE_CACHE: dict[tuple[str, str], bytes] = {}


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if not value:
            out.append(byte)
            return bytes(out)
        out.append(byte | 0x80)


def _field(number: int, payload: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _frame_ids(parent: str, child: str) -> bytes:
    key = (parent, child)
    ids = _PIECE_CACHE.get(key)
    if ids is None:
        ids = _PIECE_CACHE[key] = _field(2, parent.encode()) + _field(3, child.encode())
    return ids


def _pose_bytes(translation: Sequence[float], rotation: Sequence[float]) -> bytes:
    tx, ty, tz = translation
    qx, qy, qz, qw = rotation
    return _POSE.pack(
        0x22, 27, 0x09, tx, 0x11, ty, 0x19, tz, 0x2A, 36, 0x09, qx, 0x11, qy, 0x19, qz, 0x21, qw
    )


def _timestamp_field(time_ns: int) -> bytes:
    seconds, nanos = divmod(int(time_ns), 1_000_000_000)
    body = b""
    if seconds:
        body += b"\x08" + _varint(seconds)
    if nanos:
        body += b"\x10" + _varint(nanos)
    return _field(1, body)


def constant_transform_bytes(transform: Transform) -> bytes:
    """A transform's frame ids, translation and rotation fields (everything but the stamp)."""
    parent, child, translation, rotation = transform
    return _frame_ids(parent, child) + _pose_bytes(translation, rotation)


FIXED_TRANSFORM_BYTES = tuple(constant_transform_bytes(t) for t in FIXED_TRANSFORMS)


def camera_transform(
    position_m: Sequence[float], orientation_xyzw: Sequence[float], frame: str = CAMERA_FRAME
) -> Transform:
    """``panda_link0 → camera`` (or ``→ frame``, a further camera's): the camera's optical
    frame (x right, y down, z forward)."""
    x, y, z = (float(v) for v in position_m)
    qx, qy, qz, qw = (float(v) for v in orientation_xyzw)
    return (BASE_FRAME, frame, (x, y, z), (qx, qy, qz, qw))


class _TfLayout:
    """The byte layout of one ``/tf`` message for a stamp of ``stamp_length`` bytes and
    these extra constant transforms: one ``struct`` format whose constant runs (frame
    ids, fixed translations and rotations, field tags) are filled in once, so a message
    is one ``pack`` of the stamp and the 30 doubles that change (4 per arm joint
    rotation, 1 per finger)."""

    __slots__ = ("_args", "_doubles", "_stamps", "_struct")

    def __init__(self, stamp_length: int, extra: tuple[bytes, ...]) -> None:
        tokens: list[bytes | str] = []  # constant bytes, "s" (stamp) or "d" (a double)
        dummy_stamp = bytes(stamp_length)

        def entry(constant_after_stamp: list[bytes | str]) -> None:
            length = stamp_length + sum(8 if t == "d" else len(t) for t in constant_after_stamp)
            tokens.append(b"\x0a" + _varint(length))
            tokens.append("s")
            tokens.extend(constant_after_stamp)

        tag = {0: b"\x09", 1: b"\x11", 2: b"\x19", 3: b"\x21"}
        for parent, child, translation, _ in arm_transforms((0.0,) * 7):
            head = _frame_ids(parent, child) + _pose_bytes(translation, (0.0,) * 4)[:29]
            parts: list[bytes | str] = [head + b"\x2a\x24"]
            for i in range(4):
                parts += [tag[i], "d"]
            entry(parts)
        for constant in FIXED_TRANSFORM_BYTES:
            entry([constant])
        for parent, child, translation, rotation in finger_transforms((0.0, 0.0)):
            ids = _frame_ids(parent, child)
            pose = _pose_bytes(translation, rotation)
            # translation: 0x22 27 | 0x09 x | 0x11 y | 0x19 z — y (bytes 12-19) varies
            entry([ids + pose[:12], "d", pose[20:]])
        for constant in extra:
            entry([constant])
        merged: list[bytes | str] = []
        for token in tokens:
            if isinstance(token, bytes) and merged and isinstance(merged[-1], bytes):
                merged[-1] = merged[-1] + token
            else:
                merged.append(token)
        fmt = "<"
        args: list[object] = []
        stamps: list[int] = []
        doubles: list[int] = []
        for token in merged:
            if token == "s":
                fmt += f"{stamp_length}s"
                stamps.append(len(args))
                args.append(dummy_stamp)
            elif token == "d":
                fmt += "d"
                doubles.append(len(args))
                args.append(0.0)
            else:
                assert isinstance(token, bytes)
                fmt += f"{len(token)}s"
                args.append(token)
        self._struct = struct.Struct(fmt)
        self._args = args
        self._stamps = stamps
        self._doubles = doubles

    def pack(self, stamp: bytes, doubles: list[float]) -> bytes:
        args = self._args.copy()
        for i in self._stamps:
            args[i] = stamp
        for i, value in zip(self._doubles, doubles, strict=True):
            args[i] = value
        return self._struct.pack(*args)


_LAYOUTS: dict[tuple[int, tuple[bytes, ...]], _TfLayout] = {}


def encode_frame_transforms(
    time_ns: int,
    joint_positions_rad: Sequence[float],
    finger_positions_m: Sequence[float],
    extra: tuple[bytes, ...] = (),
) -> bytes:
    """``/tf`` for one state sample; ``extra``: :func:`constant_transform_bytes` of more
    fixed transforms (the camera) to stamp and append."""
    stamp = _timestamp_field(time_ns)
    key = (len(stamp), extra)
    layout = _LAYOUTS.get(key)
    if layout is None:
        layout = _LAYOUTS[key] = _TfLayout(len(stamp), extra)
    doubles: list[float] = []
    for (sa, ca), q in zip(HALF_ALPHA, joint_positions_rad, strict=True):
        sz, cz = math.sin(q / 2), math.cos(q / 2)
        doubles += (sa * cz, -sa * sz, ca * sz, ca * cz)  # as in kinematics.arm_transforms
    left, right = finger_positions_m
    doubles += (float(left), -float(right))
    return layout.pack(stamp, doubles)


def reference_encode_frame_transforms(time_ns: int, transforms: Sequence[Transform]) -> bytes:
    """The same message through the protobuf library (the tests' reference)."""
    msg = FrameTransforms()
    for parent, child, translation, rotation in transforms:
        entry = msg.transforms.add(parent_frame_id=parent, child_frame_id=child)
        entry.timestamp.FromNanoseconds(int(time_ns))
        entry.translation.x, entry.translation.y, entry.translation.z = translation
        r = entry.rotation
        r.x, r.y, r.z, r.w = rotation
    return msg.SerializeToString()


@dataclass(frozen=True, slots=True)
class StampedTransform:
    time_ns: int
    parent: str
    child: str
    translation_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


def decode_frame_transforms(data: bytes) -> list[StampedTransform]:
    msg = FrameTransforms()
    msg.ParseFromString(data)
    return [
        StampedTransform(
            t.timestamp.ToNanoseconds(),
            t.parent_frame_id,
            t.child_frame_id,
            (t.translation.x, t.translation.y, t.translation.z),
            (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w),
        )
        for t in msg.transforms
    ]


def encode_string_cdr(text: str) -> bytes:
    """``std_msgs/msg/String`` in little-endian CDR."""
    encoded = text.encode()
    return b"\x00\x01\x00\x00" + _U32.pack(len(encoded) + 1) + encoded + b"\x00"


def decode_string_cdr(data: bytes) -> str:
    """Raises ValueError / struct.error on anything but a little-endian CDR String."""
    if data[:2] != b"\x00\x01":
        raise ValueError("not little-endian CDR")
    (length,) = _U32.unpack_from(data, 4)
    if length < 1 or 8 + length > len(data):
        raise ValueError("string length past the end of the message")
    return data[8 : 8 + length - 1].decode()


_F32, _U8 = PackedElementField.NumericType.FLOAT32, PackedElementField.NumericType.UINT8
POINT_FIELDS = (
    ("x", 0, _F32),
    ("y", 4, _F32),
    ("z", 8, _F32),
    ("red", 12, _U8),
    ("green", 13, _U8),
    ("blue", 14, _U8),
    ("alpha", 15, _U8),
)
POINT_DTYPE = np.dtype([("xyz", "<f4", 3), ("rgba", "u1", 4)])


def encode_point_cloud(time_ns: int, points_m: np.ndarray, colors_rgba: np.ndarray) -> bytes:
    """``foxglove.PointCloud`` in ``panda_link0``: (N, 3) points, (N, 4) uint8 colours."""
    points = np.asarray(points_m, dtype=np.float32).reshape(-1, 3)
    colors = np.asarray(colors_rgba, dtype=np.uint8).reshape(-1, 4)
    packed = np.empty(points.shape[0], dtype=POINT_DTYPE)
    packed["xyz"] = points
    packed["rgba"] = colors
    msg = PointCloud(frame_id=BASE_FRAME, point_stride=POINT_DTYPE.itemsize, data=packed.tobytes())
    msg.timestamp.FromNanoseconds(int(time_ns))
    msg.pose.orientation.w = 1.0
    for name, offset, kind in POINT_FIELDS:
        msg.fields.add(name=name, offset=offset, type=kind)
    return msg.SerializeToString()


def decode_point_cloud(data: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    """-> (time ns, points (N, 3) m, colours (N, 4) uint8), for clouds this module wrote.

    Raises:
        ValueError: another layout, or data that is not whole points.
    """
    msg = PointCloud()
    msg.ParseFromString(data)
    layout = tuple((f.name, f.offset, f.type) for f in msg.fields)
    if msg.point_stride != POINT_DTYPE.itemsize or layout != POINT_FIELDS:
        raise ValueError("not a visclab scene point cloud (x y z float32, rgba uint8)")
    if len(msg.data) % POINT_DTYPE.itemsize:
        raise ValueError("point cloud data is not a whole number of points")
    packed = np.frombuffer(msg.data, dtype=POINT_DTYPE)
    return (
        msg.timestamp.ToNanoseconds(),
        packed["xyz"].astype(np.float64),
        packed["rgba"].copy(),
    )
