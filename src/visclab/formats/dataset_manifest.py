"""``datasets/<name>/manifest.json`` as a typed, validated record.

:class:`DatasetManifest` is the whole document and :class:`VideoEntry` one of its videos;
:func:`load_manifest` is the only code that reads the file and :func:`save_manifest` the
only code that writes it (through :mod:`visclab.atomic_file`: temp file, fsync, rename,
mode from the umask). The JSON layout is the one ``docs/dataset-format.md`` describes:
keys sorted, 2-space indent, no timestamps, so a rebuild gives identical bytes.

Loading validates everything a careless edit or a damaged disk can break: types
(strictly: ``"3"`` is not a frame count, ``'thick'`` is not a viscosity), finite numbers
(no ``NaN``/``Infinity`` anywhere in the file), known values (``split`` is ``train``,
``val`` or ``test``; encodings, kinds), frame offsets and counts inside ``frames_total``
and longer than the window, no row shared by two videos, fold numbers below
``split.folds``, unique ids, a
``classes`` list that is exactly the sorted classes of the videos, and ``frames_file``:
a plain file name inside the dataset folder (never an absolute path or ``..``). A
rejection is one :class:`FormatError` naming the file, the field and the value.

``frames_sha256`` (per video, added without a format-version bump: a manifest without it
is still read, but its frames are refused where they are used, being unverifiable) is
the sha256 of the video's
rows exactly as stored in ``frames.npy`` (packed bytes for ``packbits``).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path, PurePosixPath
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from visclab.atomic_file import write_text_atomic
from visclab.documents import MANIFEST_MAX_BYTES, DocumentError, load_json, read_text
from visclab.formats.base import StrictRecord, record_problem
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import TEMPERATURE_RANGE_C

FORMAT_NAME = "visclab.dataset"
FORMAT_VERSION = 1
FRAMES_FILE = "frames.npy"
MANIFEST_FILE = "manifest.json"
BUILD_FILE = "build.json"
SPLITS = ("train", "val", "test")
ENCODINGS = ("packbits", "uint8")
KINDS = ("logs", "mask_videos")
WINDOWS_PER_VIDEO = "frame_count - window (D - d, as in the paper)"


def _plain_file_name(value: str) -> str:
    """One path component: no folder, no ``..``, not absolute (stays in the dataset)."""
    path = PurePosixPath(value)
    if (
        not value
        or path.is_absolute()
        or len(path.parts) != 1
        or value in (".", "..")
        or "\\" in value
        or "\x00" in value
        or "\n" in value
    ):
        raise ValueError("must be a file name inside the dataset folder (no folder, no '..')")
    return value


MOTION_STARTS = (0, 25, 50, 75, 100)
"""A clip's surface motion (``surface_motion_percent``): the free surface's end-to-end
rocking over five overlapping 50-frame spans starting at these frames
(:mod:`visclab.masks.surface`)."""
SURFACE_MOTION_MEASURE = "surface mode 1"
"""What an entry's ``surface_motion_measure`` names: the surface's first standing wave
(:func:`~visclab.masks.surface.surface_motion_percent`). An entry with motion and no
measure was built by an older visclab, which took the half-to-half asymmetry instead."""

Count = Annotated[int, Field(ge=0)]
Positive = Annotated[int, Field(ge=1)]
FileName = Annotated[str, AfterValidator(_plain_file_name)]
Digest = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
MotionPercent = Annotated[
    tuple[Annotated[float, Field(ge=0)], ...],
    Field(min_length=len(MOTION_STARTS), max_length=len(MOTION_STARTS)),
]


class _Record(StrictRecord):
    """A part of the manifest."""


class VideoDetails(_Record):
    """Where a video came from and how its clip was found (``details`` of an entry).

    Episode logs fill the session, labels' provenance, backends and the push-end facts;
    mask videos fill the label source (``labels``: ``paper`` or a label file) and, for
    glycerol, the concentration. Everything is optional so either source fits.
    """

    session_id: str | None = None
    protocol_name: str | None = None
    robot_backend: str | None = None
    camera_backend: str | None = None
    viscosity_provenance: str | None = None
    labels: str | None = None
    concentration_percent: Annotated[float, Field(ge=0, le=100)] | None = None
    concentration_basis: Literal["wt", "vol"] | None = None
    glycerol_percent: Annotated[float, Field(ge=0, le=100)] | None = None
    temperature_c: (
        Annotated[float, Field(ge=TEMPERATURE_RANGE_C[0], le=TEMPERATURE_RANGE_C[1])] | None
    ) = None
    push_end_ns: Count | None = None
    push_end_method: Literal["robot_state", "event"] | None = None
    first_frame_index: Count | None = None
    dropped_frames_in_clip: Count | None = None
    clip_start_delay_s: Annotated[float, Field(ge=0)] | None = None
    decode_reduce: Positive | None = None


class VideoEntry(_Record):
    """One processed video of a dataset (one row of the manifest).

    ``crop_box`` is ``(x, y, w, h)`` in pixels of the segmented source image, whose size
    is ``source_size`` ``(w, h)``; ``fluid_kept_fraction`` is the share of the cleaned
    fluid pixels of the whole clip that fall inside the crop. ``surface_motion_percent``
    is the clip's surface motion (:func:`~visclab.masks.surface.surface_motion_percent`)
    measured on the segmented masks inside the crop before the resize; None for a clip too
    short for it or one it could not be measured on (the warnings then say why).
    ``surface_motion_measure`` says which measure that is (:data:`SURFACE_MOTION_MEASURE`;
    None in a dataset built before it was recorded).
    """

    def current_surface_motion(self) -> tuple[float, ...] | None:
        """The surface motion if it was taken with today's measure, else None."""
        if self.surface_motion_measure != SURFACE_MOTION_MEASURE:
            return None
        return self.surface_motion_percent

    id: Annotated[str, Field(min_length=1)]
    sample: str
    fluid_class: Annotated[str, Field(min_length=1)]
    viscosity_cp: Annotated[float, Field(gt=0)]
    source: str
    sha256: str
    frame_count: Count = 0
    frame_offset: Count = 0
    split: Literal["train", "val", "test"] = "train"
    fold: Count | None = None
    repetition: Count | None = None
    source_frame_start: Count | None = None
    source_size: tuple[Positive, Positive] | None = None
    crop_box: tuple[int, int, Positive, Positive] | None = None
    fluid_kept_fraction: Annotated[float, Field(ge=0, le=1)] | None = None
    surface_motion_percent: MotionPercent | None = None
    surface_motion_measure: Literal["surface mode 1"] | None = None
    details: VideoDetails = Field(default_factory=VideoDetails)
    warnings: list[str] = Field(default_factory=list)
    frames_sha256: Digest | None = None

    def to_json(self) -> dict[str, Any]:
        data = self.model_dump(mode="json")
        data["details"] = self.details.model_dump(mode="json", exclude_unset=True)
        for optional in ("frames_sha256", "surface_motion_percent", "surface_motion_measure"):
            if data[optional] is None:
                del data[optional]  # old manifests stay byte-identical when rewritten
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> VideoEntry:
        return cls.model_validate(data)


class SkippedInput(_Record):
    """An input that is not in the dataset, and why."""

    source: str
    reason: str
    qa_checks: list[str] = Field(default_factory=list)
    """The QA checks that failed, when QA left the input out (``--qa strict``)."""


class SplitRecord(_Record):
    """How the videos were split (``split`` in the manifest)."""

    test_fraction: Annotated[float, Field(ge=0, le=1)]
    val_fraction: Annotated[float, Field(ge=0, le=1)] = 0.0
    seed: Count
    folds: Annotated[int, Field(ge=2)] | None = None
    stratified_by: Literal["fluid_class", "sample"]


class DatasetManifest(_Record):
    """The whole ``manifest.json`` (format ``visclab.dataset``, version 1)."""

    format: Literal["visclab.dataset"] = FORMAT_NAME
    format_version: Literal[1] = FORMAT_VERSION
    kind: Literal["logs", "mask_videos"]
    software_version: str
    config: dict[str, Any]
    config_hash: Annotated[str, Field(pattern=r"^[0-9a-f]{16}$")]
    window: Positive
    frame_shape: tuple[Positive, Positive]
    frames_file: FileName = FRAMES_FILE
    frames_dtype: Literal["uint8"] = "uint8"
    frames_encoding: Literal["packbits", "uint8"] = "uint8"
    frames_total: Count
    windows_per_video: str = WINDOWS_PER_VIDEO
    classes: list[str]
    split: SplitRecord
    videos: Annotated[list[VideoEntry], Field(min_length=1)]
    skipped: list[SkippedInput] = Field(default_factory=list)

    @model_validator(mode="after")
    def _consistent(self) -> DatasetManifest:
        seen: set[str] = set()
        for i, video in enumerate(self.videos):
            where = f"videos[{i}]"
            if video.id in seen:
                raise ValueError(f"{where}.id {video.id!r} appears twice: ids must be unique")
            seen.add(video.id)
            if video.frame_count <= self.window:
                raise ValueError(
                    f"{where}.frame_count = {video.frame_count}: must be more than the window "
                    f"({self.window})"
                )
            end = video.frame_offset + video.frame_count
            if end > self.frames_total:
                raise ValueError(
                    f"{where}.frame_offset = {video.frame_offset}: rows {video.frame_offset}…"
                    f"{end - 1} lie outside frames_total ({self.frames_total})"
                )
            folds = self.split.folds
            if video.fold is not None and (folds is None or video.fold >= folds):
                raise ValueError(
                    f"{where}.fold = {video.fold}: the split has "
                    + ("no folds" if folds is None else f"folds 0…{folds - 1}")
                )
        _check_no_shared_rows(self.videos)
        expected = sorted({v.fluid_class for v in self.videos})
        if self.classes != expected:
            raise ValueError(
                f"classes = {self.classes!r}: must be the sorted classes of the videos "
                f"{expected!r} (a class index is a position in this list)"
            )
        return self

    def to_json(self) -> dict[str, Any]:
        data = self.model_dump(mode="json")
        data["videos"] = [v.to_json() for v in self.videos]
        return data

    def dumps(self) -> str:
        """The file's bytes (as text): keys sorted, 2-space indent, strict JSON."""
        return json.dumps(self.to_json(), indent=2, sort_keys=True, allow_nan=False) + "\n"


def _check_no_shared_rows(videos: list[VideoEntry]) -> None:
    """Each row of ``frames.npy`` belongs to one video: an entry copied under a new id
    (a train video listed again in test) would leak training data into the test split."""
    by_start = sorted(videos, key=lambda v: (v.frame_offset, v.frame_count))
    for before, after in itertools.pairwise(by_start):
        if after.frame_offset < before.frame_offset + before.frame_count:
            raise ValueError(
                f"videos {before.id!r} and {after.id!r} overlap in frames.npy (rows "
                f"{before.frame_offset}…{before.frame_offset + before.frame_count - 1} and "
                f"{after.frame_offset}…{after.frame_offset + after.frame_count - 1}): each row "
                "belongs to one video; the manifest was edited, rebuild the dataset"
            )


def parse_manifest(path: Path, text: str) -> DatasetManifest:
    """Validate ``text`` as the manifest at ``path`` (see :func:`load_manifest`)."""
    try:
        raw = load_json(text, MANIFEST_MAX_BYTES)
    except DocumentError as error:
        raise FormatError(f"{path}: {error}; restore it or rebuild the dataset") from None
    if not isinstance(raw, dict) or raw.get("format") != FORMAT_NAME:
        raise FormatError(f"{path} is not a visclab dataset manifest")
    version = raw.get("format_version")
    if version != FORMAT_VERSION:
        raise FormatError(
            f"{path.parent} has dataset format version {version!r}; this visclab reads version "
            f"{FORMAT_VERSION}: rebuild the dataset or upgrade visclab"
        )
    try:
        return DatasetManifest.model_validate_json(text, strict=True)
    except ValidationError as error:
        raise FormatError(record_problem(path, error)) from None


def load_manifest(folder: Path) -> DatasetManifest:
    """Read and validate ``folder/manifest.json``.

    Raises:
        FormatError: missing, unreadable, foreign, another version, or invalid (one
            message naming the file, the field and the value).
    """
    path = Path(folder) / MANIFEST_FILE
    if not path.is_file():
        raise FormatError(
            f"{folder} is not a dataset (no {MANIFEST_FILE}): build one with "
            "`visclab build-dataset` or `visclab import-masks`"
        )
    try:
        text = read_text(path, MANIFEST_MAX_BYTES)
    except (OSError, DocumentError) as error:
        raise FormatError(f"cannot read {path}: {error}; rebuild the dataset") from None
    return parse_manifest(path, text)


def save_manifest(folder: Path, manifest: DatasetManifest) -> None:
    """Write ``folder/manifest.json`` atomically (umask mode).

    Raises:
        FileWriteError: the folder is full, read-only or not permitted (nothing changed).
    """
    write_text_atomic(Path(folder) / MANIFEST_FILE, manifest.dumps())


def frames_path(folder: Path, manifest: DatasetManifest) -> Path:
    """``frames_file`` resolved, refusing a symlink that leads out of the dataset folder."""
    folder = Path(folder)
    path = folder / manifest.frames_file
    try:
        inside = path.resolve().is_relative_to(folder.resolve())
    except (OSError, RuntimeError) as error:  # RuntimeError: a symlink loop
        raise FormatError(f"{path} cannot be resolved ({error}); rebuild the dataset") from None
    if not inside:
        raise FormatError(
            f"{folder / MANIFEST_FILE}: field frames_file = {manifest.frames_file!r} leads "
            f"outside the dataset folder ({path.resolve()}): refusing it; rebuild the dataset"
        )
    return path


class BuildRecord(BaseModel):
    """``build.json``: when and how a dataset was built (outside the byte-identity promise)."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)

    built_at_unix_s: float | None = None
    duration_s: float | None = None
    workers: Annotated[int, Field(ge=1)] | None = None
    software_version: str | None = None
    reused_videos: list[str] = Field(default_factory=list)


def load_build_record(folder: Path) -> BuildRecord:
    """``folder/build.json``; an empty record when it is missing (it is informative only).

    Raises:
        FormatError: present but unreadable or invalid.
    """
    path = Path(folder) / BUILD_FILE
    if not path.is_file():
        return BuildRecord()
    try:
        return BuildRecord.model_validate_json(path.read_bytes(), strict=True)
    except (OSError, ValidationError) as error:
        raise FormatError(f"{path} is unreadable or invalid ({error})") from None
