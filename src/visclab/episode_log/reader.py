"""``EpisodeReader``: read a finished episode log through its summary and indexes.

Each iteration opens its own file handle, so several iterators (frames and state, say)
can be used at once and the reader holds no file open between calls.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Message
from mcap.summary import Summary

from visclab.episode_log import codec
from visclab.episode_log.errors import (
    CorruptLogError,
    LogError,
    MissingTopicError,
    TruncatedLogError,
)
from visclab.episode_log.scan import check_magic, ends_with_magic
from visclab.episode_log.scene_codec import (
    StampedTransform,
    decode_frame_transforms,
    decode_point_cloud,
)
from visclab.episode_log.summary import EpisodeSummary, inspect_log, parse_metadata
from visclab.formats.log_schema import (
    BASE_FRAME,
    CLOSE_METADATA_NAME,
    METADATA_NAME,
    PROTOCOL_ATTACHMENT_NAME,
    REQUIRED_TOPICS,
    TOPIC_EE_POSE,
    TOPIC_EE_WRENCH,
    TOPIC_EVENTS,
    TOPIC_FINGER_POSITIONS,
    TOPIC_FLUID_SURFACE,
    TOPIC_GRASP_FORCE,
    TOPIC_GRASPED,
    TOPIC_GRIPPER,
    TOPIC_GRIPPER_WIDTH,
    TOPIC_JOINT_STATES,
    TOPIC_SIM_SCENE,
    TOPIC_TF,
    CameraFrame,
    CameraTiming,
    CameraTopics,
    DepthFrame,
    EpisodeEvent,
    EpisodeMetadata,
    RobotStateArrays,
    camera_topics,
)

_NAN = float("nan")
GRIPPER_ARRAY_TOPICS = (
    TOPIC_GRIPPER_WIDTH,
    TOPIC_GRASP_FORCE,
    TOPIC_GRASPED,
    TOPIC_FINGER_POSITIONS,
)
"""Format 3's gripper topics the reader joins (the ee copies are for viewers only)."""
REDUCE_FLAGS = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """A decoded camera frame: BGR uint8 (H, W, 3), at ``1 / reduce`` of the logged size."""

    index: int
    capture_time_ns: int
    image: np.ndarray


@dataclass(frozen=True, slots=True)
class FluidSurfaceSeries:
    """The simulated lab's ground-truth free surface, one row per camera frame."""

    time_ns: np.ndarray  # (N,) int64
    frame_index: np.ndarray  # (N,) int64
    x_m: np.ndarray  # (N, M)
    height_m: np.ndarray  # (N, M)


CAMERA_POSE_SEARCH_MESSAGES = 100
"""How many ``/tf`` messages :meth:`EpisodeReader.camera_pose` looks through."""


@dataclass(frozen=True, slots=True)
class CameraCalibration:
    time_ns: int
    width: int
    height: int
    k: np.ndarray  # (3, 3)


class EpisodeReader:
    """Read one finished episode log.

    Args:
        path: the ``.mcap`` file.
        camera: the camera whose frames, timing, calibration and pose the camera methods
            read (:attr:`cameras` lists them); None: the primary camera, the one every
            log has (``/camera/color``).

    Raises:
        LogError: the file does not exist.
        NotMcapError: empty or not an MCAP file.
        TruncatedLogError: the file has no footer (crash); repair with ``visclab recover``.
        NotEpisodeLogError: MCAP, but not written by visclab.
        UnsupportedVersionError: a ``log_format_version`` this visclab cannot read.
        MissingTopicError: a required topic (camera, joints, pose, events) is absent.
        LogError: ``camera`` names no camera of the log (the message lists them).
    """

    def __init__(self, path: str | os.PathLike[str], camera: str | None = None) -> None:
        self.path = Path(path)
        check_magic(self.path)
        if not ends_with_magic(self.path):
            raise TruncatedLogError(
                f"{self.path} is truncated (it has no MCAP footer: the writer crashed or was "
                f"killed); repair it with `visclab recover {self.path} -o FIXED.mcap`"
            )
        with open(self.path, "rb") as f:
            reader = SeekingReader(f)
            try:
                summary = reader.get_summary()
                metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
                attachments = {
                    a.name: a.data
                    for a in reader.iter_attachments()
                    if a.name == PROTOCOL_ATTACHMENT_NAME
                }
            except Exception as error:  # any parse failure of a file that has a footer
                raise CorruptLogError(
                    f"{self.path} is damaged ({error}); try `visclab recover {self.path} "
                    "-o FIXED.mcap` to keep what is readable"
                ) from error
        if summary is None:
            raise CorruptLogError(
                f"{self.path} has no summary section; rewrite it with "
                f"`visclab recover {self.path} -o FIXED.mcap`"
            )
        self._summary: Summary = summary
        self._metadata = parse_metadata(self.path, metadata.get(METADATA_NAME))
        self._close_record = metadata.get(CLOSE_METADATA_NAME)
        self._metadata_records = metadata
        self._protocol = attachments.get(PROTOCOL_ATTACHMENT_NAME)
        self._channel_ids = {c.topic: cid for cid, c in summary.channels.items()}
        missing = [t for t in REQUIRED_TOPICS if t not in self._channel_ids]
        if missing:
            raise MissingTopicError(
                f"{self.path} lacks required topic(s) {', '.join(missing)}; it cannot be "
                "processed — record the episode again"
            )
        self._camera_topics: CameraTopics = self.camera_topics(camera)

    # -- cameras ---------------------------------------------------------------------------

    @property
    def cameras(self) -> list[str]:
        """The episode's cameras, the primary first (one, ``main``, for a log written
        before several cameras)."""
        return self._metadata.camera_names()

    @property
    def camera_name(self) -> str:
        """The camera the camera methods read."""
        return self._camera_topics.name

    def camera_topics(self, camera: str | None = None) -> CameraTopics:
        """The topics and ``/tf`` frame of ``camera`` (None: the primary camera).

        Raises:
            LogError: the log has no such camera (the message lists its cameras).
        """
        names = self.cameras
        if camera is None:
            return camera_topics(names[0], primary=True)
        if camera not in names or (
            camera != names[0] and f"/camera/{camera}/color" not in self._channel_ids
        ):
            raise LogError(
                f"{self.path} has no camera {camera!r}; its cameras: {', '.join(names)} "
                f"(the first, {names[0]!r}, is the primary camera)"
            )
        return camera_topics(camera, primary=camera == names[0])

    # -- metadata --------------------------------------------------------------------------

    @property
    def metadata(self) -> EpisodeMetadata:
        return self._metadata

    @property
    def protocol_yaml(self) -> str | None:
        return self._protocol.decode() if self._protocol is not None else None

    def metadata_record(self, name: str) -> dict[str, str] | None:
        """Another MCAP metadata record by name (e.g. ``visclab.episode.qa``), or None."""
        record = self._metadata_records.get(name)
        return dict(record) if record is not None else None

    @property
    def close_status(self) -> str | None:
        """``complete`` or ``aborted`` as recorded by the writer at close."""
        return self._close_record.get("status") if self._close_record else None

    def message_count(self, topic: str) -> int:
        stats = self._summary.statistics
        cid = self._channel_ids.get(topic)
        if stats is None or cid is None:
            return 0
        return int(stats.channel_message_counts.get(cid, 0))

    @property
    def topics(self) -> list[str]:
        return sorted(self._channel_ids)

    # -- raw access ------------------------------------------------------------------------

    def _messages(self, topic: str) -> Iterator[Message]:
        for _, message in self._topic_messages([topic]):
            yield message

    def _camera_messages(self, start: int, stop: int | None) -> Iterator[Message]:
        """Camera messages at logged positions ``start:stop`` (``stop=None``: to the end)."""
        for position, message in enumerate(self._messages(self._camera_topics.color)):
            if stop is not None and position >= stop:
                return
            if position < start:
                continue
            yield message

    def _topic_messages(
        self, topics: list[str], *, in_time_order: bool = True
    ) -> Iterator[tuple[str, Message]]:
        """Messages of ``topics`` in one pass over the file (images and state share chunks,
        so one pass per topic would read the images each time); in log-time order, or in
        file order when the caller sorts anyway (much cheaper)."""
        wanted = [t for t in topics if t in self._channel_ids]
        if not wanted:
            return
        with open(self.path, "rb") as f:
            reader = SeekingReader(f, validate_crcs=True)
            messages = reader.iter_messages(topics=wanted, log_time_order=in_time_order)
            while True:
                try:
                    _, channel, message = next(messages)
                except StopIteration:
                    return
                except (McapError, ValueError, struct.error) as error:
                    raise CorruptLogError(
                        f"{self.path} is damaged ({error}); `visclab recover {self.path} "
                        "-o FIXED.mcap` keeps every undamaged chunk"
                    ) from error
                yield channel.topic, message

    # -- camera ----------------------------------------------------------------------------

    @property
    def frame_count(self) -> int:
        return self.message_count(self._camera_topics.color)

    @cached_property
    def _frame_index_and_time(self) -> tuple[np.ndarray, np.ndarray]:
        seq, times = [], []
        for message in self._messages(self._camera_topics.color):
            seq.append(message.sequence)
            times.append(message.publish_time)
        return np.asarray(seq, dtype=np.int64), np.asarray(times, dtype=np.int64)

    def frame_indices(self) -> np.ndarray:
        """Camera frame index of every logged frame, in log order (gaps = drops)."""
        return self._frame_index_and_time[0].copy()

    def frame_times_ns(self) -> np.ndarray:
        """Capture time of every logged frame (int64 ns), in log order."""
        return self._frame_index_and_time[1].copy()

    def jpeg_frames(self, start: int = 0, stop: int | None = None) -> Iterator[CameraFrame]:
        """The logged JPEG bytes, unchanged, for logged positions ``start:stop``."""
        for message in self._camera_messages(start, stop):
            jpeg, capture_ns = codec.decode_image(message.data)
            width, height = codec.jpeg_size(jpeg)
            camera = None if self._camera_topics.primary else self._camera_topics.name
            yield CameraFrame(jpeg, capture_ns, message.sequence, width, height, camera=camera)

    def frames(
        self, start: int = 0, stop: int | None = None, reduce: int = 1
    ) -> Iterator[DecodedFrame]:
        """Decode frames lazily, one at a time.

        Args:
            start, stop: positions in the logged sequence (not frame indices).
            reduce: 1, 2, 4 or 8: decode at 1/reduce resolution (libjpeg DCT scaling,
                several times faster than decoding then resizing).

        Raises:
            LogError: ``reduce`` is not 1, 2, 4 or 8; or a frame is not a decodable JPEG.
        """
        reduce_flag(reduce)
        for message in self._camera_messages(start, stop):
            jpeg, capture_ns = codec.decode_image(message.data)
            image = decode_jpeg(jpeg, reduce, f"{self.path}: frame {message.sequence}")
            yield DecodedFrame(message.sequence, capture_ns, image)

    def camera_timing(self) -> dict[int, CameraTiming]:
        """Each frame's timing by frame index (``/camera/timing``): which clock its stamp
        came from, its arrival time and the clock mapping. Empty for a log without it
        (format 1, or the simulated camera, whose stamps are the episode clock's).

        Raises:
            CorruptLogError: a timing message is not the JSON visclab writes.
        """
        timing: dict[int, CameraTiming] = {}
        for message in self._messages(self._camera_topics.timing):
            try:
                index, record = codec.decode_camera_timing(message.data)
            except (ValueError, KeyError, TypeError) as error:
                raise CorruptLogError(
                    f"{self.path}: a {self._camera_topics.timing} message (log time "
                    f"{message.log_time}) "
                    f"is not visclab's JSON ({error}); the file is damaged"
                ) from error
            timing[index] = record
        return timing

    @property
    def depth_count(self) -> int:
        """Depth images of the camera (0 when it records no depth)."""
        return self.message_count(self._camera_topics.depth)

    def depth_frames(self) -> Iterator[DepthFrame]:
        """The camera's depth images (``uint16`` mm), in log order; none when it records
        no depth.

        Raises:
            CorruptLogError: a depth message is not a 16-bit depth image.
        """
        camera = None if self._camera_topics.primary else self._camera_topics.name
        for message in self._messages(self._camera_topics.depth):
            try:
                capture_ns, depth_mm = codec.decode_depth(message.data)
            except ValueError as error:
                raise CorruptLogError(
                    f"{self.path}: a {self._camera_topics.depth} message (log time "
                    f"{message.log_time}) is not a depth image ({error}); the file is damaged"
                ) from error
            yield DepthFrame(depth_mm, capture_ns, message.sequence, camera)

    def calibration(self) -> CameraCalibration | None:
        for message in self._messages(self._camera_topics.calibration):
            t, w, h, k = codec.decode_calibration(message.data)
            return CameraCalibration(t, w, h, k)
        return None

    # -- robot state -----------------------------------------------------------------------

    def robot_state(self) -> RobotStateArrays:
        """All robot state samples as arrays, joined across the robot topics by stamp (the
        gripper's Float64MultiArray topics of format 3 by ``publish_time``; format 1 and 2
        logs by their ``/robot/gripper`` record and the finger joints in
        ``/robot/joint_states``).

        Only samples present on every robot topic are returned (they are written
        together, so a difference means damage; :meth:`summary` reports per-topic counts).
        A log without the (optional) wrench or gripper topic gets NaN there.

        Raises:
            CorruptLogError: a robot-state message cannot be decoded.
        """
        joints: dict[int, tuple] = {}
        poses: dict[int, tuple] = {}
        wrenches: dict[int, tuple] = {}
        grippers: dict[int, tuple] = {}  # formats 1 and 2: (width, force, grasped)
        arrays: dict[str, dict[int, tuple[float, ...]]] = {t: {} for t in GRIPPER_ARRAY_TOPICS}
        robot_topics = [
            TOPIC_JOINT_STATES,
            TOPIC_EE_POSE,
            TOPIC_EE_WRENCH,
            TOPIC_GRIPPER,
            *GRIPPER_ARRAY_TOPICS,
        ]
        for topic, message in self._topic_messages(robot_topics, in_time_order=False):
            if topic == TOPIC_JOINT_STATES:
                t, _, position, velocity, effort = self._decode_cdr(
                    codec.decode_joint_state_cdr, message
                )
                joints[t] = (position, velocity, effort)
            elif topic == TOPIC_EE_POSE:
                t, p, q = codec.decode_pose(message.data)
                poses[t] = (p, q)
            elif topic == TOPIC_EE_WRENCH:
                t, force, torque = self._decode_cdr(codec.decode_wrench_stamped_cdr, message)
                wrenches[t] = (force, torque)
            elif topic == TOPIC_GRIPPER:
                t, _, position, _, _ = self._decode_cdr(codec.decode_joint_state_cdr, message)
                grippers[t] = position
            else:  # format 3: one Float64MultiArray per quantity, stamped by publish_time
                _, values = self._decode_cdr(codec.decode_float_array_cdr, message)
                arrays[topic][int(message.publish_time)] = values

        # format 3 gripper quantities, joined into the format 1 and 2 record
        width, force, grasped = (
            arrays[TOPIC_GRIPPER_WIDTH],
            arrays[TOPIC_GRASP_FORCE],
            arrays[TOPIC_GRASPED],
        )
        for t in set(width) & set(force) & set(grasped):
            grippers[t] = (width[t][0], force[t][0], grasped[t][0])
        fingers = arrays[TOPIC_FINGER_POSITIONS]

        times_set = set(joints) & set(poses)
        # Wrench and gripper are not required topics: absent entirely -> NaN columns.
        nan2, nan3, nan_gripper = (_NAN,) * 2, (_NAN,) * 3, (_NAN, _NAN, 0.0)
        if wrenches:
            times_set &= set(wrenches)
        if grippers:
            times_set &= set(grippers)
        if fingers:
            times_set &= set(fingers)
        times = sorted(times_set)
        n = len(times)

        def stack(values: list, width: int) -> np.ndarray:
            return np.asarray(values, dtype=np.float64).reshape(n, width)

        def finger_positions(t: int) -> tuple[float, ...]:
            if t in fingers:
                return fingers[t][:2]
            position = joints[t][0]  # formats 1 and 2: after the arm's 7 joints
            return position[7:9] if len(position) >= 9 else nan2

        jp = [joints[t] for t in times]
        wr = [wrenches.get(t, (nan3, nan3)) for t in times]
        gr = [grippers.get(t, nan_gripper) for t in times]
        return RobotStateArrays(
            time_ns=np.asarray(times, dtype=np.int64),
            joint_positions_rad=stack([j[0][:7] for j in jp], 7),
            joint_velocities_rad_s=stack([j[1][:7] for j in jp], 7),
            joint_efforts_nm=stack([j[2][:7] for j in jp], 7),
            finger_positions_m=stack([finger_positions(t) for t in times], 2),
            ee_position_m=stack([poses[t][0] for t in times], 3),
            ee_orientation_xyzw=stack([poses[t][1] for t in times], 4),
            ee_force_n=stack([w[0] for w in wr], 3),
            ee_torque_nm=stack([w[1] for w in wr], 3),
            gripper_width_m=np.asarray([g[0] for g in gr], dtype=np.float64),
            grasp_force_n=np.asarray([g[1] for g in gr], dtype=np.float64),
            grasped=np.asarray([g[2] > 0.5 for g in gr], dtype=bool),
        )

    def _decode_cdr(self, decode: Callable[[bytes], Any], message: Message) -> Any:
        try:
            return decode(message.data)
        except (ValueError, struct.error, UnicodeDecodeError) as error:
            raise CorruptLogError(
                f"{self.path}: a robot-state message (log time {message.log_time}) is not "
                f"valid CDR ({error}); the file is damaged"
            ) from error

    # -- events and sim --------------------------------------------------------------------

    def events(self) -> list[EpisodeEvent]:
        """Phase markers and faults, in time order."""
        events = [codec.decode_event(m.data) for m in self._messages(TOPIC_EVENTS)]
        return sorted(events, key=lambda e: e.time_ns)

    def event_time_ns(self, name: str) -> int | None:
        """Time of the first event called ``name``, or None."""
        return next((e.time_ns for e in self.events() if e.name == name), None)

    def fluid_surface(self) -> FluidSurfaceSeries | None:
        """Ground-truth surface profiles (simulated lab logs only), else None."""
        rows = []
        for message in self._messages(TOPIC_FLUID_SURFACE):
            index, x_m, h_m = codec.decode_fluid_surface(message.data)
            rows.append((message.publish_time, index, x_m, h_m))
        if not rows:
            return None
        try:
            x = np.stack([r[2] for r in rows])
            h = np.stack([r[3] for r in rows])
        except ValueError as error:
            raise CorruptLogError(
                f"{self.path}: /sim/fluid_surface profiles change length between frames"
            ) from error
        return FluidSurfaceSeries(
            time_ns=np.asarray([r[0] for r in rows], dtype=np.int64),
            frame_index=np.asarray([r[1] for r in rows], dtype=np.int64),
            x_m=x,
            height_m=h,
        )

    # -- 3D scene --------------------------------------------------------------------------

    def camera_pose(self) -> StampedTransform | None:
        """``panda_link0 → camera`` (the camera read's frame) as logged on ``/tf`` (it is
        in every ``/tf`` message once known, so the first messages tell), or None when the
        log has none."""
        frame = self._camera_topics.frame
        for position, message in enumerate(self._messages(TOPIC_TF)):
            if position >= CAMERA_POSE_SEARCH_MESSAGES:
                return None
            for transform in self._decode_scene(decode_frame_transforms, message):
                if transform.child == frame and transform.parent == BASE_FRAME:
                    return transform
        return None

    def scene_points(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """The simulated bottle and fluid surface per frame: (time ns, points, RGBA)."""
        for message in self._messages(TOPIC_SIM_SCENE):
            yield self._decode_scene(decode_point_cloud, message)

    def _decode_scene(self, decode: Callable[[bytes], Any], message: Message) -> Any:
        try:
            return decode(message.data)
        except (ValueError, DecodeError) as error:
            raise CorruptLogError(
                f"{self.path}: a 3D-scene message (log time {message.log_time}) cannot be "
                f"decoded ({error}); the file is damaged"
            ) from error

    def summary(self) -> EpisodeSummary:
        """Counts, rates, gaps and dropped frames (see :func:`inspect_log`)."""
        return inspect_log(self.path)

    def __repr__(self) -> str:
        return f"EpisodeReader({str(self.path)!r})"


def reduce_flag(reduce: int) -> int:
    """OpenCV's decode flag for 1/``reduce`` resolution. Raises LogError for another factor."""
    flag = REDUCE_FLAGS.get(reduce)
    if flag is None:
        raise LogError(f"reduce must be 1, 2, 4 or 8, not {reduce!r}")
    return flag


def decode_jpeg(jpeg: bytes, reduce: int, what: str) -> np.ndarray:
    """One logged frame's JPEG decoded at 1/``reduce`` resolution, as every reader of the
    log decodes it (``what`` names the frame in the error).

    Raises:
        LogError: ``reduce`` is not 1, 2, 4 or 8; CorruptLogError: not a decodable JPEG.
    """
    image = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), reduce_flag(reduce))
    if image is None:
        raise CorruptLogError(f"{what} is not a decodable JPEG")
    return image
