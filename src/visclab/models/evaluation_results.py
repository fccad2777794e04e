"""The results of one evaluation, as typed records: what ``report.md`` renders and
what ``config.json``'s ``evaluation`` stamp keeps (:meth:`Evaluation.stamp`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from visclab.formats.range_verdict import RangeVerdict
from visclab.formats.run_config import ClipHeadRecord, RunConfig


@dataclass(frozen=True)
class LevelResult:
    """One level's (one sample's) figures from its test videos' predictions."""

    sample: str
    label_cp: float
    videos: int
    mean_cp: float
    std_cp: float
    median_relative_error: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "sample": self.sample,
            "label_cp": self.label_cp,
            "videos": self.videos,
            "mean_cp": self.mean_cp,
            "std_cp": self.std_cp,
            "median_relative_error": self.median_relative_error,
        }


@dataclass(frozen=True)
class Header:
    """What was evaluated: the run, its record, the test windows and the threads."""

    run_name: str
    record: RunConfig
    latent_dim: int
    windows: int
    window_stride: int
    threads: str


@dataclass(frozen=True)
class AutoencoderResult:
    reconstruction_mse: float
    reconstruct_every: int
    every_window: bool  # False: the windows at every other start
    training_curves: bool  # a training-curves figure was drawn


@dataclass(frozen=True)
class ClassificationResult:
    """The window classifier on the test windows of the classes it knows."""

    classes: list[str]
    matrix: np.ndarray  # windows, true class × predicted class
    windows: int
    window_accuracy: float
    videos: int
    video_accuracy: float
    missed_windows: int
    missed_windows_in_wrong_videos: int
    wrong_videos: int
    left_out_windows: int  # test windows of classes absent from training
    by_third: list[tuple[str, float, int]]  # (third of the clip, accuracy, windows)
    videos_per_class: dict[str, int]

    def stamp(self) -> dict[str, Any]:
        return {
            "windows": self.windows,
            "window_accuracy": self.window_accuracy,
            "videos": self.videos,
            "video_accuracy": self.video_accuracy,
            "missed_windows_in_wrong_videos": self.missed_windows_in_wrong_videos,
            "wrong_videos": self.wrong_videos,
            "confusion": self.matrix.tolist(),
            "classes": self.classes,
            "videos_per_class": self.videos_per_class,
        }


@dataclass(frozen=True)
class SchemeResult:
    """One window regressor (one training scheme) on the test windows and videos."""

    window_mae_cp: float
    video_mae_cp: float
    spearman_rho: float | None
    windows: int
    videos: int
    levels: list[LevelResult]

    def stamp(self) -> dict[str, Any]:
        return {
            "window_mae_cp": self.window_mae_cp,
            "video_mae_cp": self.video_mae_cp,
            "spearman_rho": self.spearman_rho,
            "windows": self.windows,
            "videos": self.videos,
            "levels": [level.as_dict() for level in self.levels],
        }


@dataclass(frozen=True)
class RegressionResult:
    schemes: dict[str, SchemeResult]
    levels: list[tuple[str, float]]  # (sample, label cP), in label order

    def stamp(self) -> dict[str, Any]:
        return {scheme: figures.stamp() for scheme, figures in self.schemes.items()}


@dataclass(frozen=True)
class ClipOutcome:
    """One test video the clip head classified."""

    video_id: str
    fluid_class: str
    viscosity_cp: float
    predicted: str


@dataclass(frozen=True)
class ClipHeadResult:
    """The clip head on the test videos: one prediction per video."""

    task: str  # "classification" or "regression"
    record: ClipHeadRecord | None
    first_windows: int
    motion_weight: int
    regressor: str | None
    encoder_epoch: int | None  # a kept snapshot's epoch; None: the best encoder
    videos: int
    classes: list[str] = field(default_factory=list)
    outcomes: list[ClipOutcome] = field(default_factory=list)
    levels: list[LevelResult] = field(default_factory=list)
    video_mae_cp: float | None = None
    spearman_rho: float | None = None

    @property
    def right(self) -> int:
        return sum(o.predicted == o.fluid_class for o in self.outcomes)

    @property
    def accuracy(self) -> float:
        return self.right / len(self.outcomes)

    def stamp(self) -> dict[str, Any]:
        if self.task == "classification":
            return {
                "task": "classification",
                "videos": self.videos,
                "video_accuracy": self.accuracy,
                "videos_per_class": {
                    name: sum(o.fluid_class == name for o in self.outcomes) for name in self.classes
                },
                "outcomes": [
                    {
                        "fluid_class": o.fluid_class,
                        "viscosity_cp": o.viscosity_cp,
                        "predicted": o.predicted,
                    }
                    for o in self.outcomes
                ],
            }
        return {
            "task": "regression",
            "videos": self.videos,
            "video_mae_cp": self.video_mae_cp,
            "spearman_rho": self.spearman_rho,
            "levels": [level.as_dict() for level in self.levels],
        }


@dataclass(frozen=True)
class HeadRange:
    """One head's training range over the test videos (video ids beside their verdicts)."""

    head: str
    video_ids: list[str]
    verdicts: list[RangeVerdict]

    @property
    def known(self) -> list[RangeVerdict]:
        return [v for v in self.verdicts if v.in_range is not None]

    @property
    def inside(self) -> int:
        return sum(bool(v.in_range) for v in self.known)

    @property
    def outside(self) -> list[tuple[str, float]]:
        """(video id, distance) of each test video outside the range."""
        return [
            (video, float(verdict.distance))
            for video, verdict in zip(self.video_ids, self.verdicts, strict=True)
            if verdict.in_range is False and verdict.distance is not None
        ]

    def stamp(self) -> dict[str, Any]:
        known = self.known
        if not known:
            return {"videos": len(self.verdicts), "in_range": None}
        return {
            "videos": len(self.verdicts),
            "in_range": self.inside,
            "threshold": known[0].threshold,
        }


@dataclass(frozen=True)
class Selection:
    """What chose what: the validation videos chose; the test videos were only seen here."""

    val_videos: int | None
    test_videos: int
    classifier_c: float | None
    has_classifier: bool
    has_regressors: bool
    clip: ClipHeadRecord | None  # None: no clip head in the run


@dataclass(frozen=True)
class Evaluation:
    """Every figure of one evaluation."""

    header: Header
    autoencoder: AutoencoderResult
    test_videos: int
    classification: ClassificationResult | None
    regression: RegressionResult | None
    clip_head: ClipHeadResult | None
    training_range: list[HeadRange]
    selection: Selection

    def stamp(self, weights: dict[str, str]) -> dict[str, Any]:
        """``config.json``'s ``evaluation``: the figures readers compare runs by."""
        stamp: dict[str, Any] = {
            "test_windows": self.header.windows,
            "test_videos": self.test_videos,
            "reconstruction_mse": self.autoencoder.reconstruction_mse,
        }
        if self.classification is not None:
            stamp["classification"] = self.classification.stamp()
        if self.regression is not None:
            stamp["regression"] = self.regression.stamp()
        if self.clip_head is not None:
            stamp["clip_head"] = self.clip_head.stamp()
        stamp["training_range"] = {r.head: r.stamp() for r in self.training_range}
        stamp["weights"] = weights
        return stamp
