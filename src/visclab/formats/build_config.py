"""The processing configuration: every knob that changes a dataset's bytes.

A dataset stores its *resolved* configuration (with the crop scale filled in), so the
same object given to :func:`visclab.processing.clip_from_log` later reproduces the
dataset's processing exactly (the models' ``predict`` relies on that).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Literal

import yaml
from pydantic import ConfigDict, Field, ValidationError, model_validator

from visclab.documents import DocumentError, load_yaml, read_text
from visclab.formats.base import FrozenRecord, validation_problems
from visclab.formats.errors import FormatError
from visclab.formats.qa_limits import QaLimits

SegmenterName = Literal["color", "torchscript", "onnx"]
MAX_FRAME_SIDE_PX = 1024
"""Largest stored frame side: 10× the paper's 100 px; a 150-frame video at 1024 × 1024
is already 20 MB packed, and beyond it a typo (100000) would fill the disk or the memory."""

MAX_SCENE_CM = 1000.0
"""Largest bottle or crop width: 10 m (a typo such as 1e308 would overflow the crop)."""
MAX_PIXELS_PER_CM = 10_000.0
MAX_IMAGE_SIDE_PX = 65_536


class ProcessingConfig(FrozenRecord):
    """How logs and mask videos become stored clips.

    Geometry: the crop is ``crop_width_cm`` wide in the scene (the 20 cm bottle plus a
    margin) and ``crop_width_cm * height / width`` tall, so every video of a dataset has
    the same pixels per cm. ``pixels_per_cm`` is measured in pixels of an image
    ``scale_reference_width_px`` wide; images of another width (the same camera at
    another resolution) are scaled proportionally. When ``pixels_per_cm`` is ``None``
    the build derives it from the first video (sorted by source path): the width of the
    fluid over the clip divided by ``bottle_length_cm``.
    """

    # protected_namespaces: the segmentation model fields (model_path, ...) are not pydantic's
    model_config = ConfigDict(protected_namespaces=())

    frames: int = Field(150, ge=2, description="D: frames per video after the push ends")
    offset_frames: int = Field(0, ge=0, description="frames skipped after the push end")
    window: int = Field(12, ge=1, description="d: frames per sliding window")
    height: int = Field(40, ge=4, le=MAX_FRAME_SIDE_PX, description="h of a stored frame, pixels")
    width: int = Field(100, ge=4, le=MAX_FRAME_SIDE_PX, description="w of a stored frame, pixels")

    # Trim (logs only).
    push_speed_threshold_m_s: float = Field(
        0.01, gt=0, description="the push has ended once the measured ee speed stays below this"
    )
    push_still_s: float = Field(
        0.3, gt=0, description="how long the speed must stay below the threshold"
    )

    # Segmentation (logs only).
    segmenter: SegmenterName = "color"
    model_path: str | None = Field(None, description="torchscript / onnx model file")
    model_threshold: float = Field(0.5, description="probability threshold of a model's output")
    model_output: Literal["logits", "probabilities"] = "logits"
    segment_min_width_px: int = Field(
        400, ge=32, description="decode JPEGs reduced (1/2, 1/4, 1/8) down to at least this width"
    )
    color_piece_fraction: float = Field(
        0.02, ge=0, le=1, description="color: keep strip pieces ≥ this share of the largest"
    )

    # Crop.
    bottle_length_cm: float = Field(20.0, gt=0, le=MAX_SCENE_CM)
    crop_width_cm: float = Field(
        22.0, gt=0, le=MAX_SCENE_CM, description="scene width of the crop, cm"
    )
    pixels_per_cm: float | None = Field(None, gt=0, le=MAX_PIXELS_PER_CM)
    scale_reference_width_px: int | None = Field(None, ge=1, le=MAX_IMAGE_SIDE_PX)
    min_kept_fraction: float = Field(
        0.99, ge=0, le=1, description="below this, the manifest flags the video"
    )

    # Quality control (logs only).
    qa: Literal["strict", "warn", "off"] = Field(
        "strict", description="strict: leave out episodes failing QA; warn: keep them; off"
    )
    qa_limits: QaLimits | None = Field(
        None, description="QA limits for every log (None: each log's protocol qa: block)"
    )

    # Mask videos.
    mask_threshold: int = Field(128, ge=1, le=254, description="8-bit threshold of mask videos")
    mask_piece_fraction: float = Field(
        0.2, ge=0, le=1, description="mask videos: keep strip pieces ≥ this share of the largest"
    )

    @model_validator(mode="after")
    def _check(self) -> ProcessingConfig:
        if self.window >= self.frames:
            raise ValueError(f"window ({self.window}) must be smaller than frames ({self.frames})")
        if self.segmenter != "color" and not self.model_path:
            raise ValueError(f"segmenter {self.segmenter!r} needs model_path (the model file)")
        if (self.pixels_per_cm is None) != (self.scale_reference_width_px is None):
            raise ValueError("set pixels_per_cm and scale_reference_width_px together")
        return self

    @property
    def crop_height_cm(self) -> float:
        return self.crop_width_cm * self.height / self.width

    @property
    def windows_per_video(self) -> int:
        """D − d, as in the paper (150 − 12 = 138)."""
        return self.frames - self.window

    def scale_for_width(self, image_width_px: int) -> float:
        """Pixels per cm in an image ``image_width_px`` wide (needs a resolved scale)."""
        if self.pixels_per_cm is None or self.scale_reference_width_px is None:
            raise FormatError(
                "the processing config has no crop scale yet: set pixels_per_cm and "
                "scale_reference_width_px, or build a dataset (which derives them)"
            )
        return self.pixels_per_cm * image_width_px / self.scale_reference_width_px

    def for_another_camera(self) -> ProcessingConfig:
        """The same processing with the crop scale left open: a video from another camera
        is then scaled by its own fluid span (the bottle's length), so its stored frames
        have the same pixels per cm of scene as this config's dataset."""
        return self.model_copy(update={"pixels_per_cm": None, "scale_reference_width_px": None})

    def canonical_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))

    def config_hash(self) -> str:
        """sha256 of the canonical JSON form (first 16 hex digits)."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:16]


def load_config(path: Path | str | None) -> ProcessingConfig:
    """Read a YAML or JSON processing config (``None``: defaults)."""
    if path is None:
        return ProcessingConfig()
    path = Path(path)
    try:
        data = load_yaml(read_text(path)) or {}
    except (OSError, DocumentError) as error:
        raise FormatError(f"cannot read processing config {path}: {error}") from None
    except yaml.YAMLError as error:
        raise FormatError(f"processing config {path} is not valid YAML/JSON: {error}") from error
    if not isinstance(data, dict):
        raise FormatError(f"processing config {path} must be a mapping of field: value")
    return parse_config(data, source=str(path))


def parse_config(data: dict, source: str = "config") -> ProcessingConfig:
    try:
        return ProcessingConfig.model_validate(data)
    except ValidationError as error:
        problems = validation_problems(error)
        raise FormatError(f"invalid processing config in {source}: {problems}") from None
