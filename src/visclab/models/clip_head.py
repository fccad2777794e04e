"""The clip head: one linear model per video on the statistics of its window latents.

The paper's heads read one 12-frame window at a time and vote. In the simulated lab a
single window says little about the fluid: 0.4 s of a ~1 Hz slosh whose phase and decay
the window cannot place, while the per-video nuisances (the bottle's tilt in the hand, its
fill) are as large as the differences between fluids. What tells the fluids apart is how
much the surface moves over the clip, and the encoder's latents carry that in how they
*vary* from window to window. The clip head therefore describes a video by the mean and
the standard deviation, latent by latent, of the latents of its first ``first_windows``
window starts (every other start), and fits on those features:

- classification: linear discriminant analysis with Ledoit–Wolf shrinkage of the shared
  covariance (a few dozen videos against hundreds of features: the shrinkage is what
  makes the covariance usable, and it is computed, not tuned), stored as a
  :class:`LatentClassifier` (the same standardiser + softmax as the paper's classifier);
- regression: either ridge regression of log10 cP on standardised features, or the same
  shrunk LDA over the viscosity levels the head was fitted on, whose estimate is the
  posterior mean of log10 cP (a video between two levels gets a value between them; one
  beyond the fitted range gets at most its end). Cross-validation chooses between them:
  the ridge ranks fluids it never saw more smoothly, the level LDA names the fitted
  levels closely (on the demo's glycerol levels, 2026-12-21: 0.055 mean |log10 error|
  cross-validated against the ridge's 0.070, benchmarks/README.md).

The encoder stays the run's, frozen. The span (and the regressor: ridge α or level LDA) is
chosen by repeated
k-fold cross-validation over the train and validation videos, and the chosen head is
then fitted on all of them: with a few videos per class a single validation split
cannot tell the settings apart, and every video the head sees helps it. The test videos
stay out of both; only ``evaluate`` reads them. ``clip-head.safetensors`` holds plain
arrays, never a pickle; ``config.json``'s ``clip_head`` says what was chosen and on what.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from visclab.models.checkpoint import load_tensors, save_tensors
from visclab.models.classifier import (
    LINEAR_ARRAYS,
    LatentClassifier,
    linear_shapes_fit,
    linear_tensors,
)
from visclab.models.errors import ModelError

CLIP_HEAD_FILE = "clip-head.safetensors"
FEATURE_STRIDE = 2
FIRST_WINDOWS_GRID = (40, 70, 0)  # 0: every window start of the clip
ALPHA_GRID = (1.0, 10.0, 100.0, 1000.0)
Regressor = Literal["ridge", "levels"]
CV_FOLDS = 5
CV_REPEATS = 3
Task = Literal["classification", "regression"]


def span_text(first_windows: int) -> str:
    """The window starts a head reads, in words ("the first 40 window starts")."""
    return f"the first {first_windows} window starts" if first_windows else "all window starts"


def selection_text(record) -> str:
    """How a clip head (its ``ClipHeadRecord``) was chosen and fitted, in words."""
    if record is None or record.selected_on == "val":
        return "span and regularisation chosen on the validation videos, fitted on the train videos"
    chosen = "span and regressor" if record.task == "regression" else "span"
    return (
        f"{chosen} chosen by {CV_FOLDS}-fold cross-validation ({CV_REPEATS} shuffles) over "
        "the train and validation videos, then fitted on all of them"
    )


def choice_text(record) -> str:
    """What a clip head (its ``ClipHeadRecord``) reads and fits, in words ("the first 40
    window starts, ridge α 10")."""
    span = span_text(record.first_windows)
    if record.c is not None:
        return f"{span}, C {record.c:g}"
    if record.regressor == "levels":
        return f"{span}, shrunk LDA over the fitted levels"
    return span if record.alpha is None else f"{span}, ridge α {record.alpha:g}"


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


def fit_shrunk_lda(
    features: np.ndarray, labels: np.ndarray, classes: list[str]
) -> LatentClassifier:
    """Ledoit–Wolf-shrunk linear discriminant analysis on standardised ``features``, as a
    :class:`LatentClassifier` (its decision function is linear: coefficients and
    intercepts, argmax over classes; sklearn's binary form for two classes)."""
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.preprocessing import StandardScaler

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
    from sklearn.model_selection import StratifiedKFold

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
        from sklearn.linear_model import Ridge
        from sklearn.preprocessing import StandardScaler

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
    """Shrunk LDA over the viscosity levels it was fitted on; the estimate is the posterior
    mean of log10 cP. ``levels`` holds the standardiser and discriminant arrays."""

    levels: LatentClassifier  # class k is the level of viscosity 10 ** level_log10_cp[k]
    level_log10_cp: np.ndarray  # (K,)

    @classmethod
    def fit(cls, features: np.ndarray, viscosity_cp: np.ndarray) -> LevelRegressor:
        values, labels = np.unique(viscosity_cp, return_inverse=True)
        names = [f"{value:g} cP" for value in values]
        model = fit_shrunk_lda(features, labels, names)
        return cls(levels=model, level_log10_cp=np.log10(values).astype(np.float32))

    def predict_cp(self, features: np.ndarray) -> np.ndarray:
        posterior = self.levels.predict_proba(np.asarray(features, dtype=np.float32))
        return 10.0 ** (posterior.astype(np.float64) @ self.level_log10_cp.astype(np.float64))


Model = LatentClassifier | ClipRegressor | LevelRegressor


@dataclass
class ClipHead:
    """A fitted clip head: the task, the window span it reads, and its linear model."""

    task: Task
    first_windows: int
    model: Model

    @property
    def regressor(self) -> Regressor | None:
        if isinstance(self.model, LevelRegressor):
            return "levels"
        return "ridge" if isinstance(self.model, ClipRegressor) else None

    @property
    def classes(self) -> list[str]:
        return self.model.classes if isinstance(self.model, LatentClassifier) else []

    def features(self, latents: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return clip_features(latents, rows, self.first_windows)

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
        }
        if isinstance(self.model, LevelRegressor):
            extra["regressor"] = "levels"
            tensors = linear_tensors(self.model.levels)
            tensors["level_log10_cp"] = torch.from_numpy(self.model.level_log10_cp.copy())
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
            arrays = {k: tensors[k].numpy() for k in LINEAR_ARRAYS}
            level_log10_cp = (
                tensors["level_log10_cp"].numpy() if regressor == "levels" else np.zeros(0)
            )
        except (KeyError, ValueError) as error:
            raise ModelError(f"clip head {path} is incomplete ({error}): retrain it") from error
        levels = len(level_log10_cp)
        if task == "classification":
            outputs = 1 if len(classes) == 2 else len(classes)
        else:
            outputs = 1 if regressor == "ridge" or levels == 2 else levels
        if (
            task not in ("classification", "regression")
            or regressor not in ("ridge", "levels")
            or first_windows < 0
            or not linear_shapes_fit(arrays, 2 * latent_dim, outputs)
            or (regressor == "levels" and (levels < 2 or not np.isfinite(level_log10_cp).all()))
        ):
            raise ModelError(
                f"clip head {path} does not fit this run (latent size {latent_dim}): it "
                "belongs to another run; retrain it with `visclab train clip-head`"
            )
        model: Model
        if task == "classification":
            model = LatentClassifier(classes=classes, **arrays)
        elif regressor == "levels":
            names = [f"{10.0**value:g} cP" for value in level_log10_cp]
            model = LevelRegressor(LatentClassifier(classes=names, **arrays), level_log10_cp)
        else:
            model = ClipRegressor(**arrays)
        return cls(task=task, first_windows=first_windows, model=model)  # type: ignore[arg-type]
