"""What QA needs from one log, read in one pass over its records.

The same pass reads a finished log and the ``.partial`` file of a log being closed (the
sink flushes every chunk first), so the QA written at close and ``visclab qa`` later see
the same bytes. Frames are decoded reduced (libjpeg DCT scaling, as processing does) and
reduced at once to a few numbers each (:class:`FrameStats`); nothing image-sized is kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from google.protobuf.message import DecodeError
from mcap.records import Attachment, Channel, Message, Metadata

from visclab.episode_log import codec
from visclab.episode_log.errors import LogError
from visclab.episode_log.reader import CAMERA_POSE_SEARCH_MESSAGES, CameraCalibration
from visclab.episode_log.scan import ScanState, scan_records
from visclab.episode_log.scene_codec import decode_frame_transforms
from visclab.episode_log.summary import scanned_metadata
from visclab.formats.log_schema import (
    BASE_FRAME,
    CAMERA_FRAME,
    PROTOCOL_ATTACHMENT_NAME,
    TOPIC_CALIBRATION,
    TOPIC_CAMERA,
    TOPIC_EE_POSE,
    TOPIC_EVENTS,
    TOPIC_GRASP_FORCE,
    TOPIC_GRASPED,
    TOPIC_GRIPPER,
    TOPIC_GRIPPER_WIDTH,
    TOPIC_TF,
    EpisodeEvent,
    EpisodeMetadata,
)
from visclab.qa.errors import QaError
from visclab.qa.fluid import FluidStrip, measure_strip

MIN_DECODE_WIDTH_PX = 240
"""QA decodes frames reduced to at least this width (1/8 of 1920 px): its cost per frame
is in benchmarks/README.md, the "episode QA" row."""
_REDUCED = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4}
_REDUCED[8] = cv2.IMREAD_REDUCED_COLOR_8


CameraPose = tuple[tuple[float, float, float], tuple[float, float, float, float]]


@dataclass(frozen=True, slots=True)
class FrameStats:
    index: int
    time_ns: int
    brightness: float  # mean grey level, 0-255
    strip: FluidStrip | None  # None: no fluid found


@dataclass(frozen=True)
class CameraFrameTimes:
    """A further camera's frames as QA's timing checks read them (no image decoded)."""

    index: np.ndarray  # (N,) int64, frame numbers in time order
    time_ns: np.ndarray  # (N,) int64, capture times, sorted


@dataclass
class QaInputs:
    """One episode's log as QA sees it (arrays sorted by time)."""

    path: Path
    metadata: EpisodeMetadata
    protocol_yaml: str | None
    events: list[EpisodeEvent]
    state_time_ns: np.ndarray  # (N,) int64
    ee_position_m: np.ndarray  # (N, 3)
    gripper_width_m: np.ndarray  # (N,)
    grasp_force_n: np.ndarray  # (N,)
    grasped: np.ndarray  # (N,) bool
    frames: list[FrameStats]
    image_width_px: int = 0  # of the decoded (reduced) frames
    image_height_px: int = 0
    reduce: int = 1
    truncated: bool = False
    further_cameras: dict[str, CameraFrameTimes] = field(default_factory=dict)
    """The episode's further cameras by name (the primary's frames are :attr:`frames`)."""
    calibration: CameraCalibration | None = None  # the first /camera/calibration
    camera_pose: CameraPose | None = None  # /tf panda_link0 → camera: position m, xyzw

    def event_ns(self, name: str) -> int | None:
        return next((e.time_ns for e in self.events if e.name == name), None)

    @property
    def frame_time_ns(self) -> np.ndarray:
        return np.asarray([f.time_ns for f in self.frames], dtype=np.int64)

    @property
    def frame_index(self) -> np.ndarray:
        return np.asarray([f.index for f in self.frames], dtype=np.int64)


class _FrameDecoder:
    """Decodes each JPEG at the reduction chosen from the first frame's width."""

    def __init__(self) -> None:
        self.reduce: int | None = None
        self.size = (0, 0)

    def __call__(self, jpeg: bytes) -> np.ndarray | None:
        buffer = np.frombuffer(jpeg, dtype=np.uint8)
        if self.reduce is None:
            probe = cv2.imdecode(buffer, _REDUCED[8])
            if probe is None:
                return None
            full_width = probe.shape[1] * 8
            self.reduce = next((k for k in (8, 4, 2) if full_width / k >= MIN_DECODE_WIDTH_PX), 1)
            if self.reduce == 8:
                self.size = (probe.shape[1], probe.shape[0])
                return probe
        image = cv2.imdecode(buffer, _REDUCED[self.reduce])
        if image is not None:
            self.size = (image.shape[1], image.shape[0])
        return image


def read_qa_inputs(path: str | os.PathLike[str]) -> QaInputs:
    """Read ``path`` (a finished log or a ``.partial`` one) for QA.

    Raises:
        QaError: not an episode log, or a required part (camera, robot state) is missing.
    """
    path = Path(path)
    state = ScanState(path)
    decode = _FrameDecoder()
    topics: dict[int, str] = {}
    metadata: dict[str, dict[str, str]] = {}
    protocol: str | None = None
    events: list[EpisodeEvent] = []
    poses: dict[int, tuple[float, float, float]] = {}
    grippers: dict[int, tuple[float, ...]] = {}
    gripper_parts: dict[str, dict[int, float]] = {
        TOPIC_GRIPPER_WIDTH: {},
        TOPIC_GRASP_FORCE: {},
        TOPIC_GRASPED: {},
    }
    frames: list[FrameStats] = []
    further: dict[str, list[tuple[int, int]]] = {}  # camera -> (time, index)
    undecodable = 0
    calibration: CameraCalibration | None = None
    camera_pose: CameraPose | None = None
    tf_messages = 0
    try:
        for record in scan_records(path, state, validate_crcs=False):
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment) and record.name == PROTOCOL_ATTACHMENT_NAME:
                protocol = record.data.decode("utf-8", errors="replace")
            elif isinstance(record, Message):
                topic = topics.get(record.channel_id)
                if topic == TOPIC_CAMERA:
                    jpeg, capture_ns = codec.decode_image(record.data)
                    image = decode(jpeg)
                    if image is None:
                        undecodable += 1
                        continue
                    frames.append(_frame_stats(record.sequence, capture_ns, image))
                elif topic is not None and _is_further_color(topic):
                    name = topic.split("/")[2]
                    further.setdefault(name, []).append((record.publish_time, record.sequence))
                elif topic == TOPIC_EE_POSE:
                    t, position, _ = codec.decode_pose(record.data)
                    poses[t] = position
                elif topic == TOPIC_GRIPPER:  # formats 1 and 2
                    t, _, values, _, _ = codec.decode_joint_state_cdr(record.data)
                    grippers[t] = values
                elif topic in gripper_parts:  # format 3: one quantity a topic
                    _, values = codec.decode_float_array_cdr(record.data)
                    gripper_parts[topic][int(record.publish_time)] = values[0]
                elif topic == TOPIC_EVENTS:
                    events.append(codec.decode_event(record.data))
                elif topic == TOPIC_CALIBRATION and calibration is None:
                    calibration = _calibration(record.data)
                elif topic == TOPIC_TF and camera_pose is None:
                    tf_messages += 1
                    if tf_messages <= CAMERA_POSE_SEARCH_MESSAGES:
                        camera_pose = _camera_pose(record.data)
    except LogError as error:
        raise QaError(f"cannot check {path}: {error}") from None
    except (ValueError, IndexError) as error:  # a damaged message inside a whole chunk
        raise QaError(f"cannot check {path}: a message is damaged ({error})") from None
    try:
        meta = scanned_metadata(path, state, metadata)
    except LogError as error:
        raise QaError(str(error)) from None
    if not frames:
        raise QaError(f"{path} has no decodable camera frame; QA needs the camera")
    width, force, grasped = gripper_parts.values()
    for t in set(width) & set(force) & set(grasped):
        grippers[t] = (width[t], force[t], grasped[t])
    times = sorted(set(poses) & set(grippers)) if grippers else sorted(poses)
    if len(times) < 3:
        raise QaError(f"{path} has {len(times)} robot state samples; QA needs the robot state")
    grip = np.asarray([grippers.get(t, (np.nan, np.nan, 0.0))[:3] for t in times], dtype=float)
    frames.sort(key=lambda f: f.time_ns)
    further_cameras = {}
    for name in meta.camera_names()[1:]:
        rows = sorted(further.get(name, []))
        further_cameras[name] = CameraFrameTimes(
            index=np.asarray([i for _, i in rows], dtype=np.int64),
            time_ns=np.asarray([t for t, _ in rows], dtype=np.int64),
        )
    return QaInputs(
        path=path,
        metadata=meta,
        protocol_yaml=protocol,
        events=sorted(events, key=lambda e: e.time_ns),
        state_time_ns=np.asarray(times, dtype=np.int64),
        ee_position_m=np.asarray([poses[t] for t in times], dtype=float),
        gripper_width_m=grip[:, 0],
        grasp_force_n=grip[:, 1],
        grasped=grip[:, 2] > 0.5,
        frames=frames,
        image_width_px=decode.size[0],
        image_height_px=decode.size[1],
        reduce=decode.reduce or 1,
        truncated=state.truncated,
        calibration=calibration,
        camera_pose=camera_pose,
        further_cameras=further_cameras,
    )


def _is_further_color(topic: str) -> bool:
    """``/camera/<name>/color``: a further camera's frames."""
    parts = topic.split("/")
    return len(parts) == 4 and parts[1] == "camera" and parts[3] == "color"


def _calibration(data: bytes) -> CameraCalibration | None:
    """The intrinsics; None for a damaged message (QA falls back to the strip's width)."""
    try:
        return CameraCalibration(*codec.decode_calibration(data))
    except (DecodeError, ValueError):
        return None


def _camera_pose(tf_data: bytes) -> CameraPose | None:
    """``panda_link0 → camera`` of one ``/tf`` message (in each once the pose is known);
    None where it is not there or the message is damaged."""
    try:
        transforms = decode_frame_transforms(tf_data)
    except (DecodeError, ValueError):
        return None
    for transform in transforms:
        if transform.parent == BASE_FRAME and transform.child == CAMERA_FRAME:
            return transform.translation_m, transform.rotation_xyzw
    return None


def _frame_stats(index: int, time_ns: int, image: np.ndarray) -> FrameStats:
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return FrameStats(int(index), int(time_ns), float(grey.mean()), measure_strip(image))
