"""``EpisodeWriter``: one episode -> one chunked MCAP file, crash-safe while recording.

Guarantees:

* The file is written as ``<path>.partial`` and renamed to ``<path>`` only when it has been
  finalised (summary, indexes, footer). A finished log is never confused with a partial one.
* It never overwrites: an existing ``<path>`` or ``<path>.partial`` is refused.
* Chunks are closed (and flushed to the OS) whenever the open chunk spans
  ``chunk_duration_s`` of log time or of wall time, or holds ``chunk_target_bytes``: a
  crash or SIGKILL loses at most the open chunk (≤ ``chunk_duration_s``, default 0.5 s).
  The messages of one robot state sample (the robot topics and ``/tf``) always land in
  the same chunk.
* Metadata (``visclab.episode``) and the protocol attachment are written first, so even a
  truncated file says what it holds. At close a ``visclab.episode.close`` metadata record
  holds the status (``complete`` or ``aborted``) and message counts.
* On ``__exit__`` with an exception the file is still finalised and renamed (status
  ``aborted``): the caller logs its ``aborted`` event before that.

All writes go through one ``mcap.writer.Writer`` (chunks uncompressed: JPEG does not
compress further, and zstd would triple the write cost).
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any, TypeVar

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from visclab.episode_log import codec, scene_codec
from visclab.episode_log.errors import LogError, LogExistsError
from visclab.episode_log.inputs import output_folder_problem
from visclab.formats.log_schema import (
    CLOSE_METADATA_NAME,
    DEPTH_TOPIC_SCHEMA,
    METADATA_NAME,
    PROTOCOL_ATTACHMENT_NAME,
    ROBOT_DESCRIPTION_ATTACHMENT_NAME,
    TOPIC_EE_POSE,
    TOPIC_EE_WRENCH,
    TOPIC_EVENTS,
    TOPIC_FLUID_SURFACE,
    TOPIC_JOINT_STATES,
    TOPIC_ROBOT_DESCRIPTION,
    TOPIC_SIM_SCENE,
    TOPIC_TF,
    TOPICS,
    CameraFrame,
    CameraTopics,
    DepthFrame,
    EpisodeEvent,
    EpisodeMetadata,
    MetadataValueError,
    RobotStateSample,
    camera_topic_schemas,
    camera_topics,
)
from visclab.robot_model.urdf import shipped_urdf

PARTIAL_SUFFIX = ".partial"
MCAP_PROFILE = "visclab"
DEFAULT_CHUNK_DURATION_S = 0.5
DEFAULT_CHUNK_TARGET_BYTES = 1024 * 1024  # small chunks stay in CPU cache while copied
_MCAP_CHUNK_SIZE_LIMIT = 256 * 1024 * 1024  # our own policy closes chunks long before this
_Method = TypeVar("_Method", bound=Callable[..., Any])


def _disk_errors_as_log_errors(method: _Method) -> _Method:
    """A failing disk (full, removed, read-only) becomes a LogError that says where the
    part already written is (it stays on disk and ``visclab recover`` can repair it)."""

    @functools.wraps(method)
    def wrapper(self: EpisodeWriter, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except OSError as error:
            self._failed = True
            raise LogError(
                f"writing {self.partial_path} failed ({error.strerror or error}); what was "
                f"written before is kept — repair it with `visclab recover "
                f"{self.partial_path} -o FIXED.mcap` once the disk is fixed"
            ) from error

    return wrapper  # type: ignore[return-value]


def check_metadata(path: Path, metadata: EpisodeMetadata) -> None:
    """Refuse metadata that the log's readers would refuse (a NaN label, say): such a log
    could never be read back, so it is not started."""
    try:
        EpisodeMetadata.from_record(metadata.to_record())
    except MetadataValueError as error:
        raise LogError(
            f"cannot record {path}: its episode metadata says {error}; fix the protocol or label"
        ) from None


def robot_description() -> str:
    """The URDF every log carries (attachment and ``/robot_description``)."""
    return shipped_urdf()


def partial_path(path: Path) -> Path:
    """The temporary name a log has while it is being written."""
    return path.with_name(path.name + PARTIAL_SUFFIX)


class EpisodeWriter:
    """Write one episode log. Use as a context manager, from one thread.

    Args:
        path: final path of the log (``.mcap``). The file is written to
            ``<path>.partial`` and renamed on close.
        metadata: the ``visclab.episode`` record (ids, sample, labels, provenance...).
        protocol_yaml: the protocol text, stored as the ``protocol.yaml`` attachment.
        clock: optional callable returning "now" in ns on the episode clock, used as
            ``log_time`` (when the message was written). Without it ``log_time`` is the
            sample's own time (deterministic; right for simulated ``--fast`` runs).
        chunk_duration_s: close the open chunk once it spans this much log or wall time.
        chunk_target_bytes: close the open chunk once it holds this many bytes (1 MiB: as
            fast as the bare mcap writer; 8 MiB chunks were 20 % slower, out of cache).

    Raises:
        LogExistsError: ``path`` or its ``.partial`` file already exists.
        LogError: a metadata number is not finite or out of range (nothing is created);
            the folder does not exist or is not writable; later, any write when the
            disk fails (what was written before stays in ``.partial``).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: EpisodeMetadata,
        *,
        protocol_yaml: str | None = None,
        clock: Callable[[], int] | None = None,
        chunk_duration_s: float = DEFAULT_CHUNK_DURATION_S,
        chunk_target_bytes: int = DEFAULT_CHUNK_TARGET_BYTES,
    ) -> None:
        self.path = Path(path)
        self.partial_path = partial_path(self.path)
        check_metadata(self.path, metadata)
        for existing in (self.path, self.partial_path):
            if existing.exists():
                raise LogExistsError(
                    f"{existing} already exists; episode logs are never overwritten — "
                    "choose another path or move the old file away"
                )
        problem = output_folder_problem(self.path.parent)
        if problem is not None:
            raise LogError(f"{problem}; record into an existing folder")
        try:
            # "xb": fail rather than clobber a file created by a racing writer.
            self._stream: IO[bytes] = open(self.partial_path, "xb")  # noqa: SIM115
        except FileExistsError as error:
            raise LogExistsError(f"{self.partial_path} already exists; not overwriting") from error
        except OSError as error:
            raise LogError(f"cannot create {self.partial_path}: {error.strerror}") from error

        self.metadata = metadata
        self._clock = clock
        self._chunk_duration_ns = int(chunk_duration_s * 1e9)
        self._chunk_target_bytes = int(chunk_target_bytes)
        self._mcap = Writer(
            self._stream,
            chunk_size=_MCAP_CHUNK_SIZE_LIMIT,
            compression=CompressionType.NONE,
        )
        self._mcap.start(profile=MCAP_PROFILE, library="visclab")
        self._channels: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._chunk_bytes = 0
        self._chunk_first_log_ns: int | None = None
        self._chunk_opened_wall_s = 0.0
        self._closed = False
        self._failed = False
        self._tf_extra: tuple[bytes, ...] = ()  # the cameras, once their poses are known
        self._camera_poses: dict[str, bytes] = {}
        names = metadata.camera_names()
        self._cameras: dict[str | None, CameraTopics] = {
            name: camera_topics(name, primary=position == 0) for position, name in enumerate(names)
        }
        self._cameras[None] = self._cameras[names[0]]
        self._robot_description = robot_description()

        try:
            self._mcap.add_metadata(METADATA_NAME, metadata.to_record())
            if protocol_yaml is not None:
                now = time.time_ns()
                self._mcap.add_attachment(
                    create_time=now,
                    log_time=now,
                    name=PROTOCOL_ATTACHMENT_NAME,
                    media_type="application/yaml",
                    data=protocol_yaml.encode(),
                )
            self._mcap.add_attachment(
                create_time=time.time_ns(),
                log_time=time.time_ns(),
                name=ROBOT_DESCRIPTION_ATTACHMENT_NAME,
                media_type="application/xml",
                data=self._robot_description.encode(),
            )
            self._register_channels()
            self._mcap.flush()
        except OSError as error:  # nothing recorded yet: do not leave a stub behind
            self._stream.close()
            self.partial_path.unlink(missing_ok=True)
            raise LogError(
                f"cannot write {self.partial_path}: {error.strerror or error}"
            ) from error

    # -- setup -----------------------------------------------------------------------------

    def _register_channels(self) -> None:
        """All design-card channels are registered up front, so every log has them."""

        protobuf_classes = {
            "foxglove.CompressedImage": CompressedImage,
            "foxglove.CameraCalibration": CameraCalibration,
            "foxglove.PoseInFrame": PoseInFrame,
            "foxglove.Log": Log,
            "foxglove.FrameTransforms": FrameTransforms,
            "foxglove.PointCloud": PointCloud,
            "foxglove.RawImage": RawImage,
        }
        schema_ids: dict[str, int] = {}
        topics = dict(TOPICS)
        for camera in self._cameras.values():
            if not camera.primary:  # a further camera: its own color, calibration, timing
                topics.update(camera_topic_schemas(camera))
            if self.metadata.records_depth(camera.name):
                topics[camera.depth] = DEPTH_TOPIC_SCHEMA
        for topic, (encoding, schema_name) in topics.items():
            if schema_name not in schema_ids:
                if encoding == "protobuf":
                    schema_ids[schema_name] = register_schema(
                        self._mcap, protobuf_classes[schema_name]
                    )
                elif encoding == "ros2msg":
                    schema_ids[schema_name] = self._mcap.register_schema(
                        schema_name, SchemaEncoding.ROS2, codec.ROS2_MSGDEFS[schema_name].encode()
                    )
                else:
                    schema_ids[schema_name] = self._mcap.register_schema(
                        schema_name, SchemaEncoding.JSONSchema, codec.JSON_SCHEMAS[schema_name]
                    )
            message_encoding = {
                "protobuf": MessageEncoding.Protobuf,
                "ros2msg": MessageEncoding.CDR,
                "json": MessageEncoding.JSON,
            }[encoding]
            self._channels[topic] = self._mcap.register_channel(
                topic, message_encoding, schema_ids[schema_name]
            )
            self._counts[topic] = 0

    # -- chunk policy ----------------------------------------------------------------------

    def _before_record(self, log_time_ns: int) -> None:
        """Close the open chunk if it is too old for this record, or already full.

        Called once per logical record (a state sample's messages count as one), so a
        sample never straddles two chunks."""
        if self._chunk_first_log_ns is None:
            self._chunk_first_log_ns = log_time_ns
            self._chunk_opened_wall_s = time.monotonic()
            return
        too_old = (
            log_time_ns - self._chunk_first_log_ns >= self._chunk_duration_ns
            or (time.monotonic() - self._chunk_opened_wall_s) * 1e9 >= self._chunk_duration_ns
        )
        if too_old or self._chunk_bytes >= self._chunk_target_bytes:
            self.flush()
            self._chunk_first_log_ns = log_time_ns
            self._chunk_opened_wall_s = time.monotonic()

    def _add(
        self, topic: str, log_time_ns: int, publish_time_ns: int, data: bytes, seq: int
    ) -> None:
        self._mcap.add_message(
            channel_id=self._channels[topic],
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns,
            sequence=seq,
        )
        self._chunk_bytes += len(data) + 31  # + the message record's fixed fields
        self._counts[topic] += 1

    def _log_time(self, sample_time_ns: int) -> int:
        return int(self._clock()) if self._clock is not None else int(sample_time_ns)

    def _check_open(self) -> None:
        if self._closed:
            raise LogError(f"{self.path} is already closed; open a new EpisodeWriter")
        if self._failed:
            raise LogError(
                f"an earlier write to {self.partial_path} failed; this writer is unusable — "
                f"repair the file with `visclab recover {self.partial_path} -o FIXED.mcap`"
            )

    # -- public writes ---------------------------------------------------------------------

    def _camera(self, name: str | None) -> CameraTopics:
        try:
            return self._cameras[name]
        except KeyError:
            known = ", ".join(n for n in self._cameras if n is not None)
            raise LogError(
                f"{self.path} records no camera {name!r} (its cameras: {known}); name the "
                "camera in the episode metadata's cameras"
            ) from None

    @property
    def camera_names(self) -> list[str]:
        """The cameras this log records, the primary first."""
        return [n for n in self._cameras if n is not None]

    @_disk_errors_as_log_errors
    def write_frame(self, frame: CameraFrame) -> None:
        """Write one camera frame (JPEG bytes as captured; ``sequence`` = frame index) and,
        when it has them, its timing (``/camera/timing``, in the same chunk), on the
        topics of ``frame.camera`` (None: the primary camera)."""
        self._check_open()
        camera = self._camera(frame.camera)
        log_ns = self._log_time(frame.capture_time_ns)
        data = codec.encode_image(frame.jpeg, frame.capture_time_ns, camera.frame)
        self._before_record(log_ns)
        self._add(camera.color, log_ns, frame.capture_time_ns, data, frame.frame_index)
        if frame.timing is not None:
            timing = codec.encode_camera_timing(frame.frame_index, frame.timing)
            self._add(camera.timing, log_ns, frame.capture_time_ns, timing, frame.frame_index)

    @_disk_errors_as_log_errors
    def write_depth(self, frame: DepthFrame) -> None:
        """Write one depth image on its camera's depth topic (``sequence`` = the depth
        stream's frame number).

        Raises:
            LogError: the camera does not record depth (its metadata names no depth).
        """
        self._check_open()
        camera = self._camera(frame.camera)
        if camera.depth not in self._channels:
            raise LogError(
                f"{self.path}: camera {camera.name!r} records no depth; set its "
                f"camera.{camera.name}.depth in the episode metadata"
            )
        log_ns = self._log_time(frame.capture_time_ns)
        data = codec.encode_depth(frame.depth_mm, frame.capture_time_ns, camera.frame)
        self._before_record(log_ns)
        self._add(camera.depth, log_ns, frame.capture_time_ns, data, frame.frame_index)

    @_disk_errors_as_log_errors
    def write_state(self, sample: RobotStateSample) -> None:
        """Write one robot state sample as messages with the same stamp (and
        ``publish_time``): the robot topics and ``/tf`` (forward kinematics of its
        joints). The first sample is preceded by the robot description
        (``/robot_description``)."""
        self._check_open()
        log_ns = self._log_time(sample.time_ns)
        t = int(sample.time_ns)
        messages = [
            (TOPIC_JOINT_STATES, codec.encode_joint_state(sample)),
            (TOPIC_EE_POSE, codec.encode_pose(sample)),
            (TOPIC_EE_WRENCH, codec.encode_wrench(sample)),
            *codec.encode_float_arrays(sample),
        ]
        self._before_record(log_ns)  # once: the sample's messages share a chunk
        seq = self._counts[TOPIC_JOINT_STATES]
        if seq == 0:
            description = scene_codec.encode_string_cdr(self._robot_description)
            self._add(TOPIC_ROBOT_DESCRIPTION, log_ns, t, description, 0)
        for topic, data in messages:
            self._add(topic, log_ns, t, data, seq)
        self._write_tf(sample, log_ns, seq)

    def _write_tf(self, sample: RobotStateSample, log_ns: int, seq: int) -> None:
        """``/tf`` of one sample: forward kinematics of its joints, and the camera."""
        data = scene_codec.encode_frame_transforms(
            sample.time_ns, sample.joint_positions_rad, sample.finger_positions_m, self._tf_extra
        )
        self._add(TOPIC_TF, log_ns, int(sample.time_ns), data, seq)

    def write_camera_pose(
        self,
        time_ns: int,
        position_m: tuple[float, float, float],
        orientation_xyzw: tuple[float, float, float, float],
        camera: str | None = None,
    ) -> None:
        """Set the camera's pose in the base frame (its optical frame: x right, y down,
        z forward): from now on every ``/tf`` message holds ``panda_link0 → camera``
        (a further camera's: ``panda_link0 → camera_<name>``).

        Raises:
            LogError: a non-finite position or a quaternion that is not a rotation, or a
                camera this log does not record.
        """
        self._check_open()
        topics = self._camera(camera)
        values = np.asarray([*position_m, *orientation_xyzw], dtype=float)
        norm = float(np.linalg.norm(values[3:]))
        if values.shape != (7,) or not np.all(np.isfinite(values)) or abs(norm - 1.0) > 1e-3:
            raise LogError(
                f"camera pose {tuple(position_m)} m, {tuple(orientation_xyzw)} needs a "
                "finite position and a unit quaternion (x, y, z, w)"
            )
        quaternion = tuple(float(v) / norm for v in values[3:])
        transform = scene_codec.camera_transform(values[:3], quaternion, topics.frame)
        self._camera_poses[topics.name] = scene_codec.constant_transform_bytes(transform)
        self._tf_extra = tuple(
            self._camera_poses[n] for n in self.camera_names if n in self._camera_poses
        )

    @_disk_errors_as_log_errors
    def write_scene(
        self, time_ns: int, frame_index: int, points_m: np.ndarray, colors_rgba: np.ndarray
    ) -> None:
        """Write the simulated bottle and fluid surface as points (``/sim/scene``)."""
        self._check_open()
        log_ns = self._log_time(time_ns)
        data = scene_codec.encode_point_cloud(time_ns, points_m, colors_rgba)
        self._before_record(log_ns)
        self._add(TOPIC_SIM_SCENE, log_ns, time_ns, data, frame_index)

    @_disk_errors_as_log_errors
    def write_event(self, event: EpisodeEvent) -> None:
        """Write a phase marker or fault. Events are flushed at once: they are rare and
        the last thing one wants to lose in a crash."""
        self._check_open()
        log_ns = self._log_time(event.time_ns)
        data = codec.encode_event(event)
        self._before_record(log_ns)
        self._add(TOPIC_EVENTS, log_ns, event.time_ns, data, self._counts[TOPIC_EVENTS])
        self.flush()

    @_disk_errors_as_log_errors
    def write_calibration(
        self, time_ns: int, width: int, height: int, k: np.ndarray, camera: str | None = None
    ) -> None:
        """Write a camera's intrinsics (``k``: 3 × 3 pixel matrix; ``camera`` None: the
        primary camera's)."""
        self._check_open()
        topics = self._camera(camera)
        log_ns = self._log_time(time_ns)
        data = codec.encode_calibration(time_ns, width, height, k, frame_id=topics.frame)
        self._before_record(log_ns)
        self._add(topics.calibration, log_ns, time_ns, data, 0)

    @_disk_errors_as_log_errors
    def write_fluid_surface(
        self, time_ns: int, frame_index: int, x_m: np.ndarray, height_m: np.ndarray
    ) -> None:
        """Write the simulated lab's ground-truth free-surface profile for one frame."""
        self._check_open()
        log_ns = self._log_time(time_ns)
        data = codec.encode_fluid_surface(frame_index, x_m, height_m)
        self._before_record(log_ns)
        self._add(TOPIC_FLUID_SURFACE, log_ns, time_ns, data, frame_index)

    # -- lifecycle -------------------------------------------------------------------------

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    @_disk_errors_as_log_errors
    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (survives a SIGKILL)."""
        self._mcap.flush()
        self._chunk_bytes = 0
        self._chunk_first_log_ns = None

    @_disk_errors_as_log_errors
    def add_metadata(self, name: str, record: dict[str, str]) -> None:
        """Add a metadata record (e.g. ``visclab.episode.qa`` before the close)."""
        self._check_open()
        self._mcap.add_metadata(name, record)

    @_disk_errors_as_log_errors
    def close(self, *, status: str = "complete") -> Path:
        """Finalise the file and rename it to its final path. Idempotent.

        Args:
            status: stored in the ``visclab.episode.close`` metadata (``complete`` or
                ``aborted``).

        Returns:
            The final path of the log.

        Raises:
            LogExistsError: something created the final path while we were recording.
            LogError: the disk failed now or in an earlier write (the ``.partial`` file
                is kept for ``visclab recover``).
        """
        if self._closed:
            return self.path
        self._closed = True
        if self._failed:  # the file is in an unknown state: leave it as .partial
            self._stream.close()
            raise LogError(
                f"{self.partial_path} was not finalised after a failed write; repair it with "
                f"`visclab recover {self.partial_path} -o FIXED.mcap`"
            )
        record = {"status": status, **{f"count:{t}": str(n) for t, n in self._counts.items()}}
        self._mcap.add_metadata(CLOSE_METADATA_NAME, record)
        self._mcap.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        _rename_no_clobber(self.partial_path, self.path)
        return self.path

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(status="complete" if exc_type is None else "aborted")


def _rename_no_clobber(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst`` atomically, failing (never overwriting) if ``dst`` exists."""
    try:
        os.link(src, dst)  # atomic and refuses an existing dst
    except FileExistsError as error:
        raise LogExistsError(
            f"{dst} appeared while recording; the finished log is kept as {src} — rename it by hand"
        ) from error
    except OSError:  # a filesystem without hard links
        if dst.exists():
            raise LogExistsError(
                f"{dst} appeared while recording; the finished log is kept as {src}"
            ) from None
        os.replace(src, dst)
        return
    src.unlink()
