"""Experiment protocols: the YAML a lab user writes, validated before any motion.

A protocol says how to move (grasp, push, settle, return), how to film (fps, resolution,
JPEG quality) and what to record (samples and repetitions). :func:`load_protocol` parses
and validates one; every problem becomes one :class:`FormatError` that names the
field, the value and the limit.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import Field, PrivateAttr, ValidationError, model_validator

from visclab.documents import DocumentError, load_yaml, read_text
from visclab.formats.base import FrozenRecord, short_repr, validation_problems
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import DEFAULT_CAMERA_NAME
from visclab.formats.qa_limits import QaLimits
from visclab.formats.sim_faults import SimFault
from visclab.robot_model.safety import (
    DEFAULT_WORKSPACE_M,
    MAX_GRASP_FORCE_N,
    MAX_GRIPPER_SPEED_M_S,
    MAX_GRIPPER_WIDTH_M,
    VIRTUAL_WALLS_M,
    hand_down_frames,
    motion_violations,
    pose_violations,
    runtime_wall_violations,
)

MIN_SETTLE_FRAMES = 150
"""Frames after the push end that processing needs (D = 150 in the paper)."""

MIN_SETTLE_MARGIN_S = 0.1
"""Margin beyond 150 frames: covers push-end detection latency (hold time + a frame)."""

GLYCEROL = "glycerol"
SAMPLE_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
"""Sample and protocol names (they become file names): matched against the whole string
with ``fullmatch``, so a trailing newline is refused."""

MAX_SEED = 2**32 - 1
"""numpy's seeds are unsigned 32-bit integers."""


Vector3 = tuple[float, float, float]
MAX_PUSH_DURATION_S = 10.0
DEFAULT_PUSH_DURATION_S = 1.1
"""The default push's duration: with the sim's damping law, the push whose response matches
the paper's real videos (docs/sim.md, "The first swing keeps its energy")."""
MAX_REACH_M = 2.0
"""Bound on each coordinate of a position or displacement: a Panda reaches 0.855 m, so
anything beyond is a typo, refused before the safety planner's finer checks."""
Metres = Annotated[float, Field(ge=-MAX_REACH_M, le=MAX_REACH_M)]
BoundedVector3 = tuple[Metres, Metres, Metres]


class WorkspaceBox(FrozenRecord):
    """Where the hand may go, in the robot base frame; must lie inside the virtual walls.

    The default keeps franka-interface's runtime-wall margins on the wrist frames with the
    hand pointing down (:data:`visclab.robot_model.safety.DEFAULT_WORKSPACE_M`).
    """

    x_m: tuple[float, float] = DEFAULT_WORKSPACE_M[0]
    y_m: tuple[float, float] = DEFAULT_WORKSPACE_M[1]
    z_m: tuple[float, float] = DEFAULT_WORKSPACE_M[2]

    def bounds(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        return (self.x_m, self.y_m, self.z_m)


class MotionConfig(FrozenRecord):
    """Grasp, push, settle and return. SI units; the push is along the base +x axis."""

    start_position_m: BoundedVector3 = (0.31, 0.0, 0.49)
    """Hand position at the start of the push (frankapy's home pose by default)."""
    start_tolerance_m: float = Field(0.05, gt=0.0, le=0.2)
    """How far the real robot may be from ``start_position_m`` before an episode."""
    workspace: WorkspaceBox = WorkspaceBox()

    grasp_width_m: float = 0.0
    """Width commanded with the grasp; the fingers stop on the bottle before reaching it."""
    grasp_force_n: float = 60.0
    grasp_speed_m_s: float = 0.04
    open_width_m: float = 0.08
    min_grasped_width_m: float = Field(0.01, ge=0.0, le=MAX_GRIPPER_WIDTH_M)
    """A measured width below this after the grasp means the fingers closed on nothing."""
    grasp_timeout_s: float = Field(4.0, gt=0.0, le=30.0)

    push_displacement_m: BoundedVector3 = (0.30, 0.0, 0.0)
    push_duration_s: float = Field(DEFAULT_PUSH_DURATION_S, gt=0.0, le=MAX_PUSH_DURATION_S)
    profile: Literal["minimum_jerk"] = "minimum_jerk"
    pre_roll_s: float = Field(0.5, ge=0.0, le=10.0)
    settle_s: float = Field(5.5, gt=0.0, le=60.0)
    """Recording time after the detected push end (≥ 150 frames + margin)."""

    push_end_speed_m_s: float = Field(0.01, gt=0.0, le=0.5)
    """The push has ended when the measured hand speed stays below this..."""
    push_end_hold_s: float = Field(0.1, ge=0.0, le=2.0)
    """...for this long (the push end is the first sample below the threshold)."""
    push_end_timeout_s: float = Field(3.0, gt=0.0, le=30.0)
    """Fail the episode if no push end is seen this long after the planned push end."""

    return_to_start: bool = True
    return_duration_s: float = Field(1.5, gt=0.0, le=30.0)

    max_contact_force_n: float = Field(20.0, gt=0.0, le=100.0)
    """The contact force on the hand that stops a move (franky: a reaction in the robot's
    1 kHz loop); above the held bottle's weight and inertia, below a crash."""
    auto_error_recovery: bool = False
    """Let a backend that can (franky) clear a robot error by itself before moving; off,
    an error needs the operator (Desk)."""

    @property
    def push_end_position_m(self) -> Vector3:
        start, delta = self.start_position_m, self.push_displacement_m
        return (start[0] + delta[0], start[1] + delta[1], start[2] + delta[2])


class CameraIntrinsics(FrozenRecord):
    """Pinhole intrinsics in pixels, at the protocol's resolution."""

    fx: float = Field(gt=0.0, le=1e5)
    fy: float = Field(gt=0.0, le=1e5)
    cx: float = Field(ge=-1e5, le=1e5)
    cy: float = Field(ge=-1e5, le=1e5)


class CameraPose(FrozenRecord):
    """Where the camera is, in the robot base frame (``panda_link0``): the pose of its
    optical frame (x right, y down, z along the view), as docs/camera-pose.md measures it.
    Without it no base → camera transform is logged."""

    position_m: Vector3
    orientation_xyzw: tuple[float, float, float, float]

    @model_validator(mode="after")
    def _check(self) -> CameraPose:
        if any(abs(v) > 10.0 for v in self.position_m):
            raise ValueError(
                f"camera.pose.position_m {self.position_m} is more than 10 m from the robot "
                "base; give metres in panda_link0"
            )
        norm = sum(v * v for v in self.orientation_xyzw) ** 0.5
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(
                f"camera.pose.orientation_xyzw {self.orientation_xyzw} has length {norm:.4f}; "
                "give a unit quaternion (x, y, z, w)"
            )
        return self


class DepthStream(FrozenRecord):
    """A RealSense camera's depth stream, recorded beside its colour at the camera's rate:
    its own mode (depth sensors have other sizes than colour), not scaled by
    ``--resolution``."""

    width_px: int = Field(gt=0, le=4096, strict=True)
    height_px: int = Field(gt=0, le=4096, strict=True)


CAMERA_NAME_PATTERN = re.compile(r"[a-z][a-z0-9_]{0,31}")
"""Camera names: they become topic segments (``/camera/<name>/color``), ``/tf`` frames
(``camera_<name>``) and QA check names, so lower-case letters, digits and ``_``, starting
with a letter, at most 32 characters (matched with ``fullmatch``)."""
RESERVED_CAMERA_NAMES = frozenset({"color", "calibration", "timing", "depth"})
"""Names that would read as one of a camera's own topics (``/camera/color``…)."""
MAX_CAMERAS = 8
CAMERA_KINDS = ("sim", "opencv", "realsense")
SIM_CAMERA_VIEWS = ("side", "wide")
"""The simulated lab's cameras: ``sim`` (= ``sim:side``), the side view, and
``sim:wide``, the same side view from twice the distance (twice the field of view)."""


def camera_backend_problem(backend: str) -> str | None:
    """Why ``backend`` is not a camera backend (None when it is): ``sim``,
    ``sim:<view>``, ``opencv:<index|file|url>``, ``realsense`` or
    ``realsense:<serial|recording.bag>``."""
    kind, colon, source = backend.partition(":")
    if kind not in CAMERA_KINDS:
        return (
            f"backend {short_repr(backend)} is not a camera backend (use sim, sim:wide, "
            "opencv:<index|file|url>, realsense or realsense:<serial|recording.bag>)"
        )
    if kind == "sim" and colon and source not in SIM_CAMERA_VIEWS:
        return (
            f"backend {short_repr(backend)}: the simulated lab's views are "
            f"{', '.join(SIM_CAMERA_VIEWS)} (sim:side is plain sim)"
        )
    if kind == "opencv" and not source.strip():
        return f"backend {short_repr(backend)} needs a source: opencv:0, opencv:/path/video.avi"
    return None


class CameraConfig(FrozenRecord):
    """One camera: its name, its backend and how it films.

    A protocol's ``camera:`` mapping is one of these (its name defaults to ``main``);
    ``cameras:`` is a list of them, the first the primary camera (the one a dataset is
    built from unless ``build-dataset --camera`` names another)."""

    name: str = DEFAULT_CAMERA_NAME
    """Lower-case letters, digits and ``_`` (:data:`CAMERA_NAME_PATTERN`), unique."""
    backend: str | None = None
    """``sim``, ``sim:wide``, ``opencv:<source>``, ``realsense[:<serial|file>]``. The
    first camera's backend is ``visclab record --camera`` when given, else this, else
    ``sim``; every further camera names its own."""
    fps: float = Field(30.0, gt=0.0, le=240.0)
    width_px: int = Field(1920, gt=0, le=8192, strict=True)
    height_px: int = Field(1440, gt=0, le=8192, strict=True)
    jpeg_quality: int = Field(90, ge=1, le=100, strict=True)
    """Quality of the JPEG visclab encodes (frames not stored as the camera sent them)."""
    encoding: Literal["passthrough", "reencode"] = "passthrough"
    """passthrough: a camera that sends JPEG (MJPG) has its bytes stored as they are;
    reencode: every frame is decoded and encoded again at ``jpeg_quality``. A camera
    that sends raw pixels is always encoded."""
    exposure: Literal["fixed", "auto"] = "fixed"
    exposure_value: float | None = Field(None, ge=-1e6, le=1e6)
    """Device units (OpenCV ``CAP_PROP_EXPOSURE``); None keeps the device's value."""
    intrinsics: CameraIntrinsics | None = None
    pose: CameraPose | None = None
    max_frame_gap_s: float = Field(0.5, gt=0.0, le=5.0)
    """An episode fails when the camera delivers no frame for this long."""
    depth: DepthStream | None = None
    """RealSense only: also record its depth stream (``/camera/depth``, millimetres)."""

    @model_validator(mode="after")
    def _check_name(self) -> CameraConfig:
        if not isinstance(self.name, str) or not CAMERA_NAME_PATTERN.fullmatch(self.name):
            raise ValueError(
                f"camera name {short_repr(self.name)} must be 1-32 lower-case letters, digits "
                "or '_', starting with a letter (it becomes a topic name, /camera/<name>/color)"
            )
        if self.name in RESERVED_CAMERA_NAMES:
            raise ValueError(
                f"camera name {self.name!r} is one of a camera's own topic names "
                f"({', '.join(sorted(RESERVED_CAMERA_NAMES))}); choose another"
            )
        if self.backend is not None:
            problem = camera_backend_problem(self.backend)
            if problem is not None:
                raise ValueError(f"camera {self.name!r}: {problem}")
        kind = (self.backend or "realsense").partition(":")[0]
        if self.depth is not None and kind != "realsense":
            raise ValueError(
                f"camera {self.name!r}: depth is recorded only by a RealSense camera "
                f"(backend realsense[:<serial|recording>], not {short_repr(self.backend)})"
            )
        return self


class SampleSpec(FrozenRecord):
    """One physical sample (one bottle). Its viscosity label comes from the fluid catalog."""

    name: str
    fluid: str
    """A fluid class of the catalog (water, coffee, oil, mango_juice, dish_soap) or glycerol."""
    concentration_percent: float | None = Field(None, ge=0.0, le=100.0)
    concentration_basis: Literal["wt", "vol"] | None = None
    temperature_c: float = Field(20.0, ge=0.0, le=100.0)
    viscosity_cp: float | None = Field(None, gt=0.0, le=1e7)
    """A measured viscosity (e.g. rheometer) overriding the catalog's value."""
    fill_ml: float = Field(200.0, gt=0.0, le=250.0)
    repetitions: int | None = Field(None, ge=1, le=999, strict=True)
    notes: str = ""

    @model_validator(mode="after")
    def _check(self) -> SampleSpec:
        if not SAMPLE_NAME_PATTERN.fullmatch(self.name):
            raise ValueError(
                f"sample name {short_repr(self.name)} must be 1-64 letters, digits, '_' or '-' "
                "(it becomes a file name)"
            )
        # Lazy: `visclab --help` loads only what lists the commands.
        from visclab.fluids import FLUID_CLASSES

        if self.fluid != GLYCEROL and self.fluid not in FLUID_CLASSES:
            known = ", ".join([*sorted(FLUID_CLASSES), GLYCEROL])
            raise ValueError(f"unknown fluid {self.fluid!r} (known: {known})")
        if self.fluid == GLYCEROL and self.concentration_percent is None:
            raise ValueError(
                f"sample {self.name!r}: glycerol needs concentration_percent (and "
                "concentration_basis: wt or vol)"
            )
        return self

    @property
    def basis(self) -> str | None:
        if self.concentration_percent is None:
            return None
        return self.concentration_basis or "wt"


class Protocol(FrozenRecord):
    """A validated experiment protocol. Build it with :func:`load_protocol`."""

    name: str
    description: str = ""
    seed: int = Field(0, ge=0, le=MAX_SEED, strict=True)
    """Non-negative integer (not a bool): repetition order and per-sample draws."""
    repetitions: int = Field(30, ge=1, le=999, strict=True)
    order: Literal["blocked", "interleaved", "shuffled"] = "blocked"
    """blocked: all repetitions of a sample in a row; interleaved: round robin over
    samples; shuffled: a permutation drawn from ``seed``."""
    motion: MotionConfig = MotionConfig()
    camera: CameraConfig | None = None
    """One camera (the simple default). After validation: the primary camera,
    ``cameras[0]``, whichever of ``camera:`` and ``cameras:`` the file gave."""
    cameras: list[CameraConfig] | None = Field(None, min_length=1, max_length=MAX_CAMERAS)
    """Several cameras, the first the primary one; each names a unique ``name`` and every
    one after the first its ``backend``. After validation it always holds the cameras
    (one for a ``camera:`` protocol)."""
    samples: list[SampleSpec] = Field(min_length=1)
    qa: QaLimits = QaLimits()
    """Quality-control limits (``visclab.qa``); unset fields keep the defaults."""
    sim_faults: list[SimFault] = Field(default_factory=list)
    """Faults the simulated lab injects (:mod:`visclab.formats.sim_faults`); ignored on hardware."""

    _yaml_text: str | None = PrivateAttr(default=None)

    @model_validator(mode="after")
    def _check(self) -> Protocol:
        if not SAMPLE_NAME_PATTERN.fullmatch(self.name):
            raise ValueError(
                f"protocol name {short_repr(self.name)} must be 1-64 letters, digits, '_' or '-'"
            )
        problems = camera_list_problems(self.camera, self.cameras)
        if problems:
            raise ValueError("; ".join(problems))
        cameras = self.cameras if self.cameras is not None else [self.camera or CameraConfig()]
        object.__setattr__(self, "cameras", cameras)  # frozen: set once, here
        object.__setattr__(self, "camera", cameras[0])
        names = [s.name for s in self.samples]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"samples: duplicate sample names {duplicates}; names must be unique")
        problems = safety_problems(self)
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @property
    def yaml_text(self) -> str:
        """The protocol as YAML: the file's own text when loaded from a file."""
        if self._yaml_text is None:
            data = self.model_dump(mode="json", exclude={"camera"})
            return yaml.safe_dump(data, sort_keys=False)
        return self._yaml_text

    @property
    def primary_camera(self) -> CameraConfig:
        """The first camera (also :attr:`camera`)."""
        assert self.cameras is not None
        return self.cameras[0]

    @property
    def further_cameras(self) -> list[CameraConfig]:
        """The cameras after the primary one (empty for a one-camera protocol)."""
        assert self.cameras is not None
        return list(self.cameras[1:])

    def camera_named(self, name: str) -> CameraConfig:
        assert self.cameras is not None
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise FormatError(
            f"protocol {self.name!r} has no camera {name!r} "
            f"(cameras: {', '.join(c.name for c in self.cameras)})"
        )

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.yaml_text.encode("utf-8")).hexdigest()

    def sample(self, name: str) -> SampleSpec:
        for sample in self.samples:
            if sample.name == name:
                return sample
        raise FormatError(
            f"protocol {self.name!r} has no sample {name!r} "
            f"(samples: {', '.join(s.name for s in self.samples)})"
        )


def camera_list_problems(
    camera: CameraConfig | None, cameras: list[CameraConfig] | None
) -> list[str]:
    """What is wrong with a protocol's ``camera:`` / ``cameras:`` (empty when nothing):
    both given, names not unique, a further camera without a backend."""
    if camera is not None and cameras is not None:
        return [
            "camera and cameras are both given: use camera: for one camera or cameras: "
            "(a list, the first the primary camera) for several, not both"
        ]
    if cameras is None:
        return []
    problems = []
    names = [c.name for c in cameras]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        problems.append(
            f"cameras: duplicate camera names {duplicates}; give each camera its own name"
        )
    for position, entry in enumerate(cameras[1:], start=1):
        if entry.backend is None:
            problems.append(
                f"cameras[{position}] ({entry.name!r}) has no backend: every camera after the "
                "first names its own (sim:wide, opencv:<source>, realsense[:<serial>])"
            )
    return problems


def safety_problems(protocol: Protocol) -> list[str]:
    """Every safety-limit violation of a protocol (empty when it is safe)."""
    m = protocol.motion
    problems: list[str] = []
    if not 0.0 < m.grasp_force_n <= MAX_GRASP_FORCE_N:
        problems.append(
            f"motion.grasp_force_n = {m.grasp_force_n} N is outside (0, {MAX_GRASP_FORCE_N}] N "
            "(Franka Hand continuous grasp force)"
        )
    for field, width in (("grasp_width_m", m.grasp_width_m), ("open_width_m", m.open_width_m)):
        if not 0.0 <= width <= MAX_GRIPPER_WIDTH_M:
            problems.append(
                f"motion.{field} = {width} m is outside [0, {MAX_GRIPPER_WIDTH_M}] m "
                "(Franka Hand width range)"
            )
    if not 0.0 < m.grasp_speed_m_s <= MAX_GRIPPER_SPEED_M_S:
        problems.append(
            f"motion.grasp_speed_m_s = {m.grasp_speed_m_s} m/s is outside "
            f"(0, {MAX_GRIPPER_SPEED_M_S}] m/s (Franka Hand finger speed)"
        )
    for axis, (low, high), (wall_low, wall_high) in zip(
        "xyz", m.workspace.bounds(), VIRTUAL_WALLS_M, strict=True
    ):
        if low >= high or low < wall_low or high > wall_high:
            problems.append(
                f"motion.workspace.{axis}_m = [{low}, {high}] must be an interval inside the "
                f"frankapy virtual walls [{wall_low}, {wall_high}] m"
            )
    box = m.workspace.bounds()
    for field, position in (
        ("motion.start_position_m", m.start_position_m),
        ("motion.push_displacement_m (push end pose)", m.push_end_position_m),
    ):
        problems += pose_violations(field, position, box, "motion.workspace")
        problems += runtime_wall_violations(field, hand_down_frames(position))
    problems += motion_violations(
        "motion.push_duration_s", m.push_displacement_m, m.push_duration_s
    )
    if m.return_to_start:
        problems += motion_violations(
            "motion.return_duration_s", m.push_displacement_m, m.return_duration_s
        )
    cameras = protocol.cameras or [protocol.camera or CameraConfig()]
    slowest = min(cameras, key=lambda c: c.fps)  # any camera may be the one a dataset reads
    min_settle_s = MIN_SETTLE_FRAMES / slowest.fps + MIN_SETTLE_MARGIN_S
    if m.settle_s < min_settle_s:
        which = f" (camera {slowest.name!r})" if len(cameras) > 1 else ""
        problems.append(
            f"motion.settle_s = {m.settle_s} s is below the minimum {min_settle_s:.3g} s "
            f"({MIN_SETTLE_FRAMES} frames at {slowest.fps} fps{which} after the push end + "
            f"{MIN_SETTLE_MARGIN_S} s margin)"
        )
    return problems


def parse_protocol(yaml_text: str, source: str = "<text>") -> Protocol:
    """Parse and validate protocol YAML text; ``source`` names it in error messages."""
    try:
        data: Any = load_yaml(yaml_text)
    except DocumentError as error:
        raise FormatError(f"protocol {source} is refused: {error}; fix the protocol file") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(error, "problem", None) or str(error)
        raise FormatError(
            f"protocol {source} is not valid YAML{where}: {problem}; fix the syntax"
        ) from None
    if not isinstance(data, dict):
        raise FormatError(
            f"protocol {source} must be a YAML mapping with name, motion, camera and samples "
            f"(got {type(data).__name__}); `visclab protocols smoke --out FILE` writes an example"
        )
    try:
        protocol = Protocol.model_validate(data)
    except ValidationError as error:
        raise FormatError(
            f"protocol {source} is invalid: {validation_problems(error)}; fix the protocol file "
            "(`visclab protocols` lists examples)"
        ) from None
    protocol._yaml_text = yaml_text
    return protocol


def load_protocol(path: Path | str) -> Protocol:
    """Read and validate a protocol file.

    Raises:
        FormatError: the file is missing, not YAML, or breaks a rule or a safety limit
            (the message names the field, the value and the limit).
    """
    path = Path(path)
    try:
        text = read_text(path)
    except FileNotFoundError:
        raise FormatError(
            f"protocol file {path} does not exist; name a stock protocol instead (e.g. "
            "smoke; `visclab protocols` lists them) or pass a protocol YAML file"
        ) from None
    except (OSError, DocumentError) as error:
        raise FormatError(f"cannot read protocol file {path}: {error}") from None
    return parse_protocol(text, str(path))
