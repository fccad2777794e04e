"""The clip head: one linear model per video on the statistics of its window latents.

A video is described by the mean and the standard deviation, latent by latent, of the
latents of its first ``first_windows`` window starts (every other start), and, where the
cross-validation chooses it, by its surface motion (the surface's first-wave rocking over five
50-frame spans, measured by processing before the resize, weighted :data:`MOTION_WEIGHT`):

- classification: linear discriminant analysis with Ledoit–Wolf shrinkage of the shared
  covariance, stored as a :class:`LatentClassifier`;
- regression: ridge regression of log10 cP on standardised features, as it is or read
  against the levels it was fitted on (:class:`LevelRegressor`: the posterior mean of
  log10 cP, or its median level nudged by at most :data:`MEDIAN_NUDGE_LOG10`).

The encoder stays the run's, frozen: its best checkpoint or, for a regression head, a
snapshot the autoencoder's training kept. The span, α, motion and encoder are chosen by
repeated k-fold cross-validation over the train and validation videos, and the chosen head
is then fitted on all of them; the test videos stay out, only ``evaluate`` reads them.
``clip-head.safetensors`` holds plain arrays, never a pickle; ``config.json``'s
``clip_head`` says what was chosen and on what. Why each choice: docs/models.md, "The clip
head".
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.isotonic import IsotonicRegression
from sklearn.linear_model import Ridge
from sklearn.model_selection import StratifiedKFold
from sklearn.preprocessing import StandardScaler

from visclab.formats.run_config import Regressor
from visclab.masks.surface import MOTION_FRAMES, MOTION_SPAN_FRAMES, MOTION_STARTS
from visclab.models.checkpoint import load_tensors, save_tensors
from visclab.models.classifier import (
    LINEAR_ARRAYS,
    LatentClassifier,
    linear_shapes_fit,
    linear_tensors,
)
from visclab.models.errors import ModelError

__all__ = ["MOTION_FRAMES", "MOTION_SPAN_FRAMES", "MOTION_STARTS"]  # re-exported

CLIP_HEAD_FILE = "clip-head.safetensors"
FEATURE_STRIDE = 2
FIRST_WINDOWS_GRID = (40, 70, 0)  # 0: every window start of the clip
ALPHA_GRID = (1.0, 10.0, 100.0, 1000.0)
Estimate = Literal["mean", "median"]
LEVEL_ESTIMATES: dict[Regressor, Estimate] = {"levels": "mean", "level-median": "median"}
LEVEL_REGRESSORS = tuple(LEVEL_ESTIMATES)
MEDIAN_NUDGE_LOG10 = 0.005  # ±1.2 %: far below the 0.15 log10 between adjacent levels
LEVEL_ARRAYS = ("score_means", "score_std", "level_log10_cp")
MOTION_WEIGHT = 50  # docs/models.md, "The surface motion"
MOTION_GRID = (0, MOTION_WEIGHT)  # 0: the latents alone
MAX_MOTION_WEIGHT = 1000  # what a loaded head may claim
MOTION_SOURCE = "segmented masks before the resize, surface mode 1"
"""What a head file says its surface motion was measured on; a motion head without it
read another measure (an older visclab's: the stored frames, or the half-to-half
asymmetry) and is refused."""
CV_FOLDS = 5
CV_REPEATS = 3
Task = Literal["classification", "regression"]


def span_text(first_windows: int) -> str:
    """The window starts a head reads, in words ("the first 40 window starts")."""
    return f"the first {first_windows} window starts" if first_windows else "all window starts"


def motion_text(motion_weight: int) -> str:
    """What a head reads beside the latents, in words ("" for the latents alone)."""
    if not motion_weight:
        return ""
    return (
        f", and the surface's end-to-end rocking over {len(MOTION_STARTS)} spans of "
        f"{MOTION_SPAN_FRAMES} frames, measured on the masks before the resize "
        f"(weighted × {motion_weight})"
    )


def selection_text(record) -> str:
    """How a clip head (its ``ClipHeadRecord``) was chosen and fitted, in words."""
    if record is None or record.selected_on == "val":
        return "span and regularisation chosen on the validation videos, fitted on the train videos"
    chosen = (
        "encoder, span and regressor" if record.task == "regression" else "span and surface motion"
    )
    return (
        f"{chosen} chosen by {CV_FOLDS}-fold cross-validation ({CV_REPEATS} shuffles) over "
        "the train and validation videos, then fitted on all of them"
    )


def choice_text(record) -> str:
    """What a clip head (its ``ClipHeadRecord``) reads and fits, in words ("the first 40
    window starts, ridge α 10")."""
    span = span_text(record.first_windows) + motion_text(record.motion_weight)
    if record.encoder_epoch is not None:
        span += f", the encoder as it was after epoch {record.encoder_epoch}"
    if record.c is not None:
        return f"{span}, C {record.c:g}"
    if record.alpha is None:
        return span
    if record.regressor == "levels":
        return f"{span}, ridge α {record.alpha:g} read against the fitted levels"
    if record.regressor == "level-median":
        return f"{span}, ridge α {record.alpha:g} read as the median fitted level"
    return f"{span}, ridge α {record.alpha:g}"


def feature_rows(rows: np.ndarray) -> np.ndarray:
    """The window rows a clip head reads: every :data:`FEATURE_STRIDE`-th window start."""
    return rows[rows[:, 1] % FEATURE_STRIDE == 0]


def clip_features(
    latents: np.ndarray, rows: np.ndarray, first_windows: int
) -> tuple[np.ndarray, np.ndarray]:
    """(videos, (V, 2L) features): per video, the mean and std of the latents of its window
    starts below ``first_windows`` (0: all of them). ``rows`` are :func:`feature_rows`."""
    videos = np.unique(rows[:, 0])
    features = np.empty((len(videos), 2 * latents.shape[1]), dtype=np.float64)
    for i, video in enumerate(videos):
        keep = rows[:, 0] == video
        if first_windows:
            early = keep & (rows[:, 1] < first_windows)
            keep = early if early.any() else keep
        chosen = latents[keep].astype(np.float64)
        features[i] = np.concatenate([chosen.mean(axis=0), chosen.std(axis=0)])
    return videos, features


MotionOf = Callable[[int], "tuple[float, ...] | None"]
"""A video's surface motion by its index (None where it carries none)."""


def dataset_motion(store) -> MotionOf:
    """The surface motion the dataset's entries carry, by video index (None for an entry
    measured the way an older visclab did)."""
    return lambda video: store.videos[video].current_surface_motion()


def motion_rows(
    motion_of: MotionOf,
    videos: np.ndarray,
    name_of: Callable[[int], str] = lambda video: f"video {video}",
) -> np.ndarray:
    """(V, len(MOTION_STARTS)) the surface motion of each of ``videos``.

    Raises:
        ModelError: a video (named by ``name_of``) carries no surface motion.
    """
    rows = []
    for video in videos:
        value = motion_of(int(video))
        if value is None:
            raise ModelError(
                f"{name_of(int(video))} carries no surface motion, which this clip head "
                f"reads: its clip is shorter than {MOTION_FRAMES} frames, its masks could "
                "not be measured (its warnings say why), or its dataset was built before "
                "visclab measured it (build the dataset again)"
            )
        rows.append(value)
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), len(MOTION_STARTS))


def with_motion(features: np.ndarray, motion: np.ndarray, weight: int) -> np.ndarray:
    """The latent features with the (V, k) motion block beside them, ``weight`` times."""
    if not weight:
        return features
    return np.hstack([features, np.repeat(motion, weight, axis=1)])


def fit_shrunk_lda(
    features: np.ndarray, labels: np.ndarray, classes: list[str]
) -> LatentClassifier:
    """Ledoit–Wolf-shrunk linear discriminant analysis on standardised ``features``, as a
    :class:`LatentClassifier` (its decision function is linear: coefficients and
    intercepts, argmax over classes; sklearn's binary form for two classes)."""

    present = np.unique(labels)
    if len(present) < 2:
        raise ModelError(
            "the clip head needs train videos of at least two fluid classes; this run's "
            f"train and validation videos hold only {[classes[int(i)] for i in present]}"
        )
    scaler = StandardScaler().fit(features)
    model = LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto")
    with warnings.catch_warnings():  # a class of one video: its scatter is zero, not an error
        warnings.filterwarnings("ignore", "Only one sample available", UserWarning)
        model.fit(scaler.transform(features), labels)
    return LatentClassifier(
        classes=[classes[int(i)] for i in model.classes_],
        mean=scaler.mean_.astype(np.float32),
        scale=scaler.scale_.astype(np.float32),
        coef=np.asarray(model.coef_, dtype=np.float32),
        intercept=np.asarray(model.intercept_, dtype=np.float32),
    )


def cross_validated(
    features: np.ndarray,
    strata: np.ndarray,
    fit_and_score,
    *,
    seed: int = 0,
    folds: int = CV_FOLDS,
    repeats: int = CV_REPEATS,
) -> float:
    """Mean over ``repeats`` shuffles of ``fit_and_score(train_index, held_index)`` summed
    over stratified folds and divided by the videos: every video is held out once per
    repeat. ``strata`` (class or level per video) keeps each fold's mix; the folds are at
    most the smallest stratum's size (at least 2).

    Raises:
        ModelError: a stratum with a single video (it could never be held out and learnt).
    """
    smallest = int(np.unique(strata, return_counts=True)[1].min())
    if smallest < 2:
        raise ModelError(
            "the clip head's cross-validation needs at least 2 train or validation videos "
            "of every class or level; record more repetitions"
        )
    splitter_folds = min(folds, smallest)
    totals = []
    for repeat in range(repeats):
        splitter = StratifiedKFold(splitter_folds, shuffle=True, random_state=seed + repeat)
        total = sum(fit_and_score(a, b) for a, b in splitter.split(features, strata))
        totals.append(total / len(features))
    return float(np.mean(totals))


@dataclass
class ClipRegressor:
    """Ridge regression of log10 cP on standardised clip features."""

    mean: np.ndarray  # (F,)
    scale: np.ndarray  # (F,)
    coef: np.ndarray  # (1, F)
    intercept: np.ndarray  # (1,)

    @classmethod
    def fit(cls, features: np.ndarray, viscosity_cp: np.ndarray, alpha: float) -> ClipRegressor:

        scaler = StandardScaler().fit(features)
        model = Ridge(alpha=alpha).fit(scaler.transform(features), np.log10(viscosity_cp))
        return cls(
            mean=scaler.mean_.astype(np.float32),
            scale=scaler.scale_.astype(np.float32),
            coef=np.asarray(model.coef_, dtype=np.float32).reshape(1, -1),
            intercept=np.asarray([model.intercept_], dtype=np.float32),
        )

    def predict_cp(self, features: np.ndarray) -> np.ndarray:
        standardised = (features - self.mean) / self.scale
        return 10.0 ** (standardised @ self.coef[0] + self.intercept[0])


@dataclass
class LevelRegressor:
    """A ridge score read against the viscosity levels it was fitted on.

    Each level's videos give out-of-fold ridge scores (log10 cP); their means (made to
    rise with the level) and pooled standard deviation make one Gaussian per level, and
    the estimate is the posterior mean of the levels' log10 cP given a video's score.
    Equal variances and rising means make that mean rise with the score, and the median
    level too (a step; ``estimate="median"`` adds a bounded rising nudge so it rises
    strictly)."""

    ridge: ClipRegressor
    score_means: np.ndarray  # (K,) per level, rising with the level
    score_std: np.ndarray  # (1,)
    level_log10_cp: np.ndarray  # (K,) rising
    estimate: Estimate = "mean"

    @classmethod
    def fit(
        cls,
        features: np.ndarray,
        viscosity_cp: np.ndarray,
        alpha: float,
        *,
        seed: int = 0,
        estimate: Estimate = "mean",
    ) -> LevelRegressor:

        values, labels, counts = np.unique(viscosity_cp, return_inverse=True, return_counts=True)
        if len(values) < 2 or counts.max() < 2:
            raise ModelError(
                "reading the clip regressor against its levels needs at least 2 viscosity "
                "levels and 2 videos of one of them; record more repetitions"
            )
        scores = np.empty(len(labels))
        folds = StratifiedKFold(
            min(CV_FOLDS, max(2, int(counts.min()))), shuffle=True, random_state=seed
        )
        with warnings.catch_warnings():  # a level of one video is held out once, as any
            warnings.filterwarnings("ignore", "The least populated class", UserWarning)
            splits = list(folds.split(features, labels))
        for fitted, held in splits:
            model = ClipRegressor.fit(features[fitted], viscosity_cp[fitted], alpha)
            scores[held] = np.log10(model.predict_cp(features[held]))
        level_index = np.arange(len(values))
        means = np.array([scores[labels == k].mean() for k in level_index])
        means = IsotonicRegression().fit_transform(level_index, means, sample_weight=counts)
        std = max(float(np.sqrt(np.mean((scores - means[labels]) ** 2))), 1e-6)
        return cls(
            ridge=ClipRegressor.fit(features, viscosity_cp, alpha),
            score_means=np.asarray(means, dtype=np.float32),
            score_std=np.array([std], dtype=np.float32),
            level_log10_cp=np.log10(values).astype(np.float32),
            estimate=estimate,
        )

    def predict_cp(self, features: np.ndarray) -> np.ndarray:
        score = np.log10(self.ridge.predict_cp(features))
        z = (score[:, None] - self.score_means.astype(np.float64)) / float(self.score_std[0])
        log_likelihood = -0.5 * z**2
        log_likelihood -= log_likelihood.max(axis=1, keepdims=True)
        posterior = np.exp(log_likelihood)
        posterior /= posterior.sum(axis=1, keepdims=True)
        levels = self.level_log10_cp.astype(np.float64)
        if self.estimate == "mean":
            return 10.0 ** (posterior @ levels)
        median = np.argmax(np.cumsum(posterior, axis=1) >= 0.5, axis=1)
        nudge = MEDIAN_NUDGE_LOG10 * np.tanh(z[np.arange(len(z)), median])
        return 10.0 ** (levels[median] + nudge)


Model = LatentClassifier | ClipRegressor | LevelRegressor


@dataclass
class ClipHead:
    """A fitted clip head: the task, the window span it reads, and its linear model."""

    task: Task
    first_windows: int
    model: Model
    motion_weight: int = 0  # 0: the latents alone

    @property
    def regressor(self) -> Regressor | None:
        if isinstance(self.model, LevelRegressor):
            return next(r for r, e in LEVEL_ESTIMATES.items() if e == self.model.estimate)
        return "ridge" if isinstance(self.model, ClipRegressor) else None

    @property
    def classes(self) -> list[str]:
        return self.model.classes if isinstance(self.model, LatentClassifier) else []

    def features(
        self,
        latents: np.ndarray,
        rows: np.ndarray,
        motion_of: MotionOf,
        name_of: Callable[[int], str] = lambda video: f"video {video}",
    ) -> tuple[np.ndarray, np.ndarray]:
        """(videos, features) of the videos in ``rows``; ``motion_of(video)`` gives a
        video's surface motion, asked only when the head reads it.

        Raises:
            ModelError: a video (named by ``name_of``) carries no surface motion.
        """
        videos, features = clip_features(latents, rows, self.first_windows)
        if not self.motion_weight:
            return videos, features
        return videos, with_motion(
            features, motion_rows(motion_of, videos, name_of), self.motion_weight
        )

    def range_features(self, features: np.ndarray) -> np.ndarray:
        """What the head's training range (:mod:`visclab.models.feature_range`) reads of
        its ``features``: the latents' statistics and, where the head reads it, the surface
        motion once, not weighted."""
        if not self.motion_weight:
            return features
        latent = features.shape[1] - self.motion_weight * len(MOTION_STARTS)
        return np.hstack([features[:, :latent], features[:, latent :: self.motion_weight]])

    def range_dim(self, latent_dim: int) -> int:
        """How many features :meth:`range_features` gives."""
        return 2 * latent_dim + (len(MOTION_STARTS) if self.motion_weight else 0)

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Class indices (classification) or viscosities in cP (regression), per video."""
        if isinstance(self.model, LatentClassifier):
            return self.model.predict(features.astype(np.float32))
        return self.model.predict_cp(features)

    def save(self, path: Path, latent_dim: int) -> str:
        extra = {
            "task": self.task,
            "first_windows": str(self.first_windows),
            "classes": json.dumps(self.classes),
            "latent_dim": str(latent_dim),
            "motion_weight": str(self.motion_weight),
            "motion_source": MOTION_SOURCE,
        }
        if isinstance(self.model, LevelRegressor):
            extra["regressor"] = str(self.regressor)
            tensors = linear_tensors(self.model.ridge)
            for name in LEVEL_ARRAYS:
                tensors[name] = torch.from_numpy(np.ascontiguousarray(getattr(self.model, name)))
        else:
            tensors = linear_tensors(self.model)
        return save_tensors(path, tensors, kind="clip-head", arch=None, extra=extra)

    @classmethod
    def load(cls, path: Path, *, latent_dim: int, sha256: str | None) -> ClipHead:
        tensors, metadata = load_tensors(path, kind="clip-head", arch=None, sha256=sha256)
        try:
            task = metadata["task"]
            first_windows = int(metadata["first_windows"])
            classes = json.loads(metadata["classes"])
            regressor = metadata.get("regressor", "ridge")
            motion_weight = int(metadata.get("motion_weight", "0"))
            arrays = {k: tensors[k].numpy() for k in LINEAR_ARRAYS}
            level_arrays = (
                {k: tensors[k].numpy() for k in LEVEL_ARRAYS}
                if regressor in LEVEL_REGRESSORS
                else {}
            )
        except (KeyError, ValueError) as error:
            raise ModelError(f"clip head {path} is incomplete ({error}): retrain it") from error
        if motion_weight and metadata.get("motion_source") != MOTION_SOURCE:
            raise ModelError(
                f"clip head {path} read a surface motion measured on the stored frames (an "
                "older visclab); the motion is now measured before the resize: build the "
                "dataset again and retrain the head with `visclab train clip-head`"
            )
        outputs = 1 if task == "regression" or len(classes) == 2 else len(classes)
        if (
            task not in ("classification", "regression")
            or regressor not in ("ridge", *LEVEL_REGRESSORS)
            or first_windows < 0
            or not 0 <= motion_weight <= MAX_MOTION_WEIGHT
            or not linear_shapes_fit(
                arrays, 2 * latent_dim + motion_weight * len(MOTION_STARTS), outputs
            )
            or (regressor in LEVEL_REGRESSORS and not _levels_fit(level_arrays))
        ):
            raise ModelError(
                f"clip head {path} does not fit this run (latent size {latent_dim}): it "
                "belongs to another run; retrain it with `visclab train clip-head`"
            )
        model: Model
        if task == "classification":
            model = LatentClassifier(classes=classes, **arrays)
        elif regressor in LEVEL_REGRESSORS:
            model = LevelRegressor(
                ClipRegressor(**arrays), **level_arrays, estimate=LEVEL_ESTIMATES[regressor]
            )
        else:
            model = ClipRegressor(**arrays)
        return cls(task=task, first_windows=first_windows, model=model, motion_weight=motion_weight)  # type: ignore[arg-type]


def _levels_fit(arrays: dict[str, np.ndarray]) -> bool:
    """Whether loaded :data:`LEVEL_ARRAYS` are levels a :class:`LevelRegressor` can read:
    at least two, finite, rising, a positive spread."""
    means, std, levels = (arrays[k] for k in LEVEL_ARRAYS)
    finite = np.isfinite(means).all() and np.isfinite(levels).all() and np.isfinite(std).all()
    return bool(
        levels.ndim == 1
        and len(levels) >= 2
        and means.shape == levels.shape
        and std.shape == (1,)
        and finite
        and std[0] > 0
        and (np.diff(levels) > 0).all()
        and (np.diff(means) >= 0).all()
    )
