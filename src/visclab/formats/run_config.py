"""A run's ``config.json``: its typed records.

Readers rely on the typed fields; training records more in each part (kept as written).
:class:`~visclab.models.run.Run` reads, validates and saves it.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

Regressor = Literal["ridge", "levels", "level-median"]
"""The clip head's regressor: a ridge, or one read against the levels (mean or median)."""

FORMAT_NAME = "visclab.run"

FORMAT_VERSION = 1

SCHEMES = ("frozen", "unfrozen", "unpretrained")

INPUT_NORMALIZATION = {
    "input": "binary masks as float32 0.0/1.0, no further scaling",
    "augmentation": "training only",
}

Digest = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]

Scheme = Literal["frozen", "unfrozen", "unpretrained"]

Count = Annotated[int, Field(ge=0)]

Positive = Annotated[int, Field(ge=1)]


class _Part(BaseModel):
    """A part of ``config.json``: the fields readers rely on are typed and validated;
    training records more (kept as written)."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)


class ArchitectureRecord(BaseModel):
    """``architecture``: what :class:`ArchitectureConfig` is built from (all of it typed)."""

    model_config = ConfigDict(extra="forbid")

    input_shape: tuple[Positive, Positive, Positive]
    channels: Annotated[list[Positive], Field(min_length=1)]
    kernels: Annotated[list[Positive], Field(min_length=1)]
    paddings: Annotated[list[Count], Field(min_length=1)]
    pool: Positive
    fc_hidden: list[Positive]
    latent_dim: Positive
    head_hidden: list[Positive]


class DatasetRef(_Part):
    path: str
    config: dict[str, Any]
    config_hash: str
    classes: Annotated[list[str], Field(min_length=1)]
    kind: Literal["logs", "mask_videos"] | None = None
    split_digest: str | None = None
    window: Positive | None = None
    frame_shape: tuple[Positive, Positive] | None = None
    videos: Count | None = None
    train_videos: Count | None = None
    val_videos: Count | None = None
    test_videos: Count | None = None


class TrainingRecord(_Part):
    fold: Count | None = None
    epochs: Count | None = None


class Progress(_Part):
    """A training loop's progress, as ``record_progress`` writes it."""

    epochs_done: Count | None = None
    windows_seen: Count | None = None
    train_s: Annotated[float, Field(ge=0)] | None = None
    stopped_by: str | None = None
    best_epoch: Count | None = None
    training: TrainingRecord


class AutoencoderRecord(Progress):
    augment: dict[str, Any] = Field(default_factory=dict)
    best_val_mse: float | None = None


class ClassifierRecord(_Part):
    """``classifier``: the C chosen on the validation split, how, and its figures."""

    classes: list[str] = Field(default_factory=list)
    c: Annotated[float, Field(gt=0)] | None = None
    c_search: list[dict[str, Any]] = Field(default_factory=list)
    selected_on: Literal["val", "train"] | None = None
    window_stride: Positive | None = None
    seed: int | None = None
    autoencoder_sha256: Digest | None = None
    metrics: dict[str, Any] = Field(default_factory=dict)


class NormalizationRecord(_Part):
    space: Literal["cp", "log_cp"]
    mean: float
    std: Annotated[float, Field(gt=0)]


class RegressorRecord(Progress):
    normalization: NormalizationRecord
    target: Literal["cp", "log_cp"] | None = None
    pretrained: bool | None = None
    autoencoder_sha256: Digest | None = None
    best_val_loss: Annotated[float, Field(ge=0)] | None = None
    best_val_mae_cp: Annotated[float, Field(ge=0)] | None = None


Fraction = Annotated[float, Field(ge=0, le=1)]


class ClassificationFigures(_Part):
    """The classifier's test figures (windows and majority-voted videos)."""

    window_accuracy: Fraction
    video_accuracy: Fraction
    windows: Count | None = None
    videos: Count | None = None
    videos_per_class: dict[str, Count] = Field(default_factory=dict)


class LevelFigures(_Part):
    """One viscosity level's test videos under one regressor."""

    sample: str
    label_cp: Annotated[float, Field(gt=0)]
    videos: Count
    median_relative_error: Annotated[float, Field(ge=0)]


class RegressionFigures(_Part):
    """One regressor scheme's test figures."""

    window_mae_cp: Annotated[float, Field(ge=0)]
    video_mae_cp: Annotated[float, Field(ge=0)]
    spearman_rho: Annotated[float, Field(ge=-1, le=1)] | None = None
    windows: Count | None = None
    videos: Count | None = None
    levels: list[LevelFigures] = Field(default_factory=list)


class ClipHeadRecord(_Part):
    """``clip_head``: the clip head's task, what chose it and on which videos, what it was
    fitted on, its figures."""

    task: Literal["classification", "regression"]
    first_windows: Count
    motion_weight: Count = 0  # the surface motion's weight beside the latents; 0: none
    encoder_epoch: Positive | None = None  # a kept snapshot's epoch; None: the best encoder
    c: Annotated[float, Field(gt=0)] | None = None  # a logistic head (before shrunk LDA)
    alpha: Annotated[float, Field(gt=0)] | None = None
    regressor: Regressor | None = None  # None: classification (or older)
    search: list[dict[str, float | str]] = Field(default_factory=list)
    selected_on: Literal["val", "cross-validation"] = "val"
    fitted_on: Literal["train", "train+val"] = "train"
    classes: list[str] = Field(default_factory=list)
    autoencoder_sha256: Digest | None = None
    metrics: dict[str, Any] = Field(default_factory=dict)


class VideoOutcome(_Part):
    """One test video under the classification clip head: its label and the answer."""

    fluid_class: str
    viscosity_cp: Annotated[float, Field(gt=0)]
    predicted: str


class ClipHeadFigures(_Part):
    """The clip head's test figures, one prediction per test video."""

    task: Literal["classification", "regression"]
    videos: Count
    video_accuracy: Fraction | None = None
    videos_per_class: dict[str, Count] = Field(default_factory=dict)
    outcomes: list[VideoOutcome] = Field(default_factory=list)  # classification, per video
    video_mae_cp: Annotated[float, Field(ge=0)] | None = None
    spearman_rho: Annotated[float, Field(ge=-1, le=1)] | None = None
    levels: list[LevelFigures] = Field(default_factory=list)


class EvaluationStamp(_Part):
    """What ``evaluate`` stored: headline figures and the sha256 of the weights it measured."""

    test_videos: Count
    reconstruction_mse: Annotated[float, Field(ge=0)]
    weights: dict[str, Digest]
    classification: ClassificationFigures | None = None
    regression: dict[Scheme, RegressionFigures] | None = None
    clip_head: ClipHeadFigures | None = None


class RunConfig(_Part):
    """The whole ``config.json`` (format ``visclab.run``, version 1)."""

    format: Literal["visclab.run"] = FORMAT_NAME
    format_version: Literal[1] = FORMAT_VERSION
    architecture: ArchitectureRecord
    input_shape: tuple[Positive, Positive, Positive]
    dataset: DatasetRef
    normalization: dict[str, str] = Field(default_factory=lambda: dict(INPUT_NORMALIZATION))
    files: dict[str, Digest] = Field(default_factory=dict)
    autoencoder: AutoencoderRecord
    classifier: ClassifierRecord | None = None
    regressors: dict[Scheme, RegressorRecord] = Field(default_factory=dict)
    clip_head: ClipHeadRecord | None = None
    evaluation: EvaluationStamp | None = None
