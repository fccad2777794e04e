"""The clip heads: one call per video from its windows' latents (and the surface motion),
selected on the validation videos."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from visclab.formats.run_config import ClipHeadRecord
from visclab.models.autoencoder_training import (
    validation_rows,
)
from visclab.models.clip_head import (
    ALPHA_GRID,
    CLIP_HEAD_FILE,
    FIRST_WINDOWS_GRID,
    LEVEL_ESTIMATES,
    LEVEL_REGRESSORS,
    MOTION_GRID,
    ClipHead,
    ClipRegressor,
    LevelRegressor,
    clip_features,
    cross_validated,
    dataset_motion,
    feature_rows,
    fit_shrunk_lda,
    motion_rows,
    with_motion,
)
from visclab.models.data import split_rows
from visclab.models.feature_range import (
    CLIP_HEAD_RANGE_FILE,
    WINDOW_RANGE_FILE,
    fit_feature_range,
    save_range,
)
from visclab.models.head_data import (
    check_heads_can_learn,
    class_labels,
    ensure_window_range,
    frozen_encoder,
    snapshot_epochs,
    viscosity_labels,
)
from visclab.models.latents import INFERENCE_BATCH_SIZE, encode_rows
from visclab.models.run import AUTOENCODER_FILE, Run, autoencoder_file

MOTION_TASKS = ("classification", "regression")
"""The clip heads offered the surface motion; regression too since the build measures it
before the resize (docs/models.md, "The surface motion")."""

REGRESSION_CANDIDATES = [
    (regressor, a) for regressor in ("ridge", *LEVEL_REGRESSORS) for a in ALPHA_GRID
]


def train_clip_head(
    run_path: Path | str,
    *,
    device: str = "auto",
    batch_size: int = INFERENCE_BATCH_SIZE,
    num_threads: int | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Fit the clip head (:mod:`visclab.models.clip_head`) on the latents of the run's
    train and validation videos; return its figures: cross-validated (what chose it), on
    the validation videos when fitted on the train videos alone, and on the videos it was
    finally fitted on.

    Classification runs (two or more classes) get a shrunk LDA per video, its span chosen
    by cross-validated video accuracy; regression runs a log10-cP ridge (each α of
    :data:`ALPHA_GRID`, plain or read against the levels), span and regressor chosen by
    the cross-validated mean absolute log10 error (ties: the shorter span, then the first
    of :data:`REGRESSION_CANDIDATES`). A regression head is also offered the autoencoder
    snapshots the run kept (:data:`SNAPSHOT_EPOCHS`): the cross-validation chooses which
    encoder it reads (ties: the best checkpoint's).

    Raises:
        ModelError: no autoencoder, dataset changed, no validation videos, a validation
            class with no train videos, a class or level with a single video.
    """
    run, store, torch_device, best_encoder = frozen_encoder(run_path, device, num_threads)
    fold = run.fold
    train_rows = split_rows(store, "train", fold)
    val_rows = validation_rows(store, run.dataset_path, fold)
    check_heads_can_learn(store, train_rows, val_rows)
    train_rows, val_rows = feature_rows(train_rows), feature_rows(val_rows)
    kind = _HeadKind(run, store, seed)
    # Which encoder a classification head would rather read is not measured: it reads the
    # best checkpoint's, and the search stays as long as it was.
    encoder_epochs = [None] if kind.classification else [None, *snapshot_epochs(run)]
    found = _Search(kind, _offers_motion(kind, store, train_rows, val_rows))
    for encoder_epoch in encoder_epochs:
        encoder = (
            best_encoder
            if encoder_epoch is None
            else run.autoencoder(torch_device, epoch=encoder_epoch).encoder
        )
        train_latents = encode_rows(encoder, store, train_rows, torch_device, batch_size)
        val_latents = encode_rows(encoder, store, val_rows, torch_device, batch_size)
        found.try_encoder(encoder_epoch, train_latents, train_rows, val_latents, val_rows)
    assert found.best is not None
    _, choice, chosen = found.best
    encoder_epoch, first_windows, motion_weight, candidate = choice
    train_videos, train_x, val_videos, val_x = found.features[choice]
    train_labels, val_labels = kind.labels_of(train_videos), kind.labels_of(val_videos)
    held_out = ClipHead(
        kind.task, first_windows, kind.fit(train_x, train_labels, candidate), motion_weight
    )
    all_videos = np.concatenate([train_videos, val_videos])
    all_x = np.concatenate([train_x, val_x])
    head = ClipHead(
        kind.task,
        first_windows,
        kind.fit(all_x, np.concatenate([train_labels, val_labels]), candidate),
        motion_weight,
    )
    metric = kind.metric
    metrics = {
        "cross-validated": {"videos": len(all_videos), metric: chosen[f"cv_{metric}"]},
        "val (fitted on train)": kind.figures(held_out, val_videos, val_x),
        "train + val (fitted)": kind.figures(head, all_videos, all_x),
    }
    sha = head.save(run.file(CLIP_HEAD_FILE), run.arch.latent_dim)
    run.record_file(CLIP_HEAD_FILE, sha)
    _save_ranges(run, store, torch_device, head, encoder_epoch, (train_x, val_x), found.window_x)
    run.record.clip_head = ClipHeadRecord(
        task=head.task,
        first_windows=head.first_windows,
        motion_weight=head.motion_weight,
        alpha=None if candidate is None else candidate[1],
        regressor=head.regressor,
        search=found.search,
        selected_on="cross-validation",
        fitted_on="train+val",
        classes=head.classes,
        encoder_epoch=encoder_epoch,
        autoencoder_sha256=run.sha256(autoencoder_file(encoder_epoch)),
        metrics=metrics,
    )
    run.save()
    return metrics


Candidate = tuple[str, float] | None
"""A regression head's (regressor, α); None for a classification head."""
Choice = tuple[int | None, int, int, Candidate]
"""(encoder epoch or None for the best, first windows, motion weight, candidate)."""


class _HeadKind:
    """What differs between a classification and a regression clip head: labels, the
    model fitted, the error counted and the figures reported."""

    def __init__(self, run: Run, store: Any, seed: int) -> None:
        self.run, self.store, self.seed = run, store, seed
        self.classification = len(run.classes) >= 2
        self.task = "classification" if self.classification else "regression"
        self.metric = "video_accuracy" if self.classification else "mean_abs_log10_error"

    def labels_of(self, videos: np.ndarray) -> np.ndarray:
        if self.classification:
            return class_labels(self.store, videos[:, None], self.run.classes)
        return viscosity_labels(self.store, videos[:, None])

    def strata(self, labels: np.ndarray) -> np.ndarray:
        """The cross-validation's strata: the class, or the viscosity level."""
        if self.classification:
            return labels
        return np.round(np.log10(labels) * 1000).astype(int)

    def candidates(self) -> list[Candidate]:
        return [None] if self.classification else list(REGRESSION_CANDIDATES)

    def fit(self, x: np.ndarray, labels: np.ndarray, candidate: Candidate) -> Any:
        """The head's model: ``candidate`` (regressor, α) for regression."""
        if self.classification or candidate is None:
            return fit_shrunk_lda(x, labels, self.run.classes)
        regressor, alpha = candidate
        if regressor in LEVEL_REGRESSORS:
            estimate = LEVEL_ESTIMATES[regressor]
            return LevelRegressor.fit(x, labels, alpha, seed=self.seed, estimate=estimate)
        return ClipRegressor.fit(x, labels, alpha)

    def error_sum(self, model: Any, x: np.ndarray, labels: np.ndarray) -> float:
        if self.classification:  # by name: a head knows only the classes it was fitted on
            predicted = np.array(model.classes)[model.predict(x.astype(np.float32))]
            return float((predicted != np.array(self.run.classes)[labels]).sum())
        return float(np.abs(np.log10(model.predict_cp(x)) - np.log10(labels)).sum())

    def figures(self, head: ClipHead, videos: np.ndarray, x: np.ndarray) -> dict[str, Any]:
        figure_of = _clip_class_figures if self.classification else _clip_regression_figures
        return figure_of(head, self.store, videos, x)


def _offers_motion(
    kind: _HeadKind, store: Any, train_rows: np.ndarray, val_rows: np.ndarray
) -> Callable[[int], Any] | None:
    """The videos' surface motion where every train and validation video carries it (not:
    a clip too short for it, masks it could not be measured on, a dataset built before it
    was measured); None: the search holds the latents alone."""
    motion_of = dataset_motion(store)
    videos = np.unique(np.concatenate([train_rows[:, 0], val_rows[:, 0]]))
    if kind.task in MOTION_TASKS and all(motion_of(int(v)) is not None for v in videos):
        return motion_of
    return None


class _Search:
    """The cross-validated search over encoders, first windows, motion weights and (for
    regression) regressors; the lowest error wins, the first of equals kept."""

    def __init__(self, kind: _HeadKind, motion_of: Callable[[int], Any] | None) -> None:
        self.kind, self.motion_of = kind, motion_of
        self.search: list[dict[str, float | str]] = []
        self.best: tuple[float, Choice, dict[str, float | str]] | None = None
        self.features: dict[Choice, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.window_x: tuple[np.ndarray, np.ndarray] | None = None

    def _with_motion(self, x: np.ndarray, videos: np.ndarray, weight: int) -> np.ndarray:
        if not weight or self.motion_of is None:
            return x
        return with_motion(x, motion_rows(self.motion_of, videos), weight)

    def try_encoder(
        self,
        encoder_epoch: int | None,
        train_latents: np.ndarray,
        train_rows: np.ndarray,
        val_latents: np.ndarray,
        val_rows: np.ndarray,
    ) -> None:
        kind = self.kind
        for first_windows in FIRST_WINDOWS_GRID:
            train_videos, train_latent_x = clip_features(train_latents, train_rows, first_windows)
            val_videos, val_latent_x = clip_features(val_latents, val_rows, first_windows)
            if encoder_epoch is None and first_windows == 0:  # what the window range reads
                self.window_x = (train_latent_x, val_latent_x)
            labels = np.concatenate([kind.labels_of(train_videos), kind.labels_of(val_videos)])
            strata = kind.strata(labels)
            for motion_weight in MOTION_GRID if self.motion_of is not None else (0,):
                train_x = self._with_motion(train_latent_x, train_videos, motion_weight)
                val_x = self._with_motion(val_latent_x, val_videos, motion_weight)
                x = np.concatenate([train_x, val_x])
                for candidate in kind.candidates():
                    choice = (encoder_epoch, first_windows, motion_weight, candidate)
                    self.features[choice] = (train_videos, train_x, val_videos, val_x)
                    self._score(choice, x, labels, strata)

    def _score(self, choice: Choice, x: np.ndarray, labels: np.ndarray, strata: np.ndarray) -> None:
        kind = self.kind
        encoder_epoch, first_windows, motion_weight, candidate = choice

        def fit_and_score(a: np.ndarray, b: np.ndarray) -> float:
            return kind.error_sum(kind.fit(x[a], labels[a], candidate), x[b], labels[b])

        error = cross_validated(x, strata, fit_and_score, seed=kind.seed)
        value = 1.0 - error if kind.classification else error
        entry: dict[str, float | str] = {
            "encoder_epoch": encoder_epoch or kind.run.record.autoencoder.best_epoch,
            "first_windows": first_windows,
            "motion_weight": motion_weight,
            f"cv_{kind.metric}": value,
        }
        if candidate is not None:
            entry["regressor"], entry["alpha"] = candidate
        self.search.append(entry)
        if self.best is None or error < self.best[0]:
            self.best = (error, choice, entry)


def _save_ranges(
    run: Run,
    store: Any,
    torch_device: Any,
    head: ClipHead,
    encoder_epoch: int | None,
    head_x: tuple[np.ndarray, np.ndarray],
    window_x: tuple[np.ndarray, np.ndarray] | None,
) -> None:
    """Both training ranges, fitted on the train videos alone, their thresholds on the
    validation videos: the clip head's on its own features, the window heads' on the
    best encoder's latents."""
    clip_range = fit_feature_range(
        head.range_features(head_x[0]),
        head.range_features(head_x[1]),
        features="clip head",
        encoder_sha256=run.sha256(autoencoder_file(encoder_epoch)),
    )
    save_range(run, CLIP_HEAD_RANGE_FILE, clip_range)
    if window_x is None:
        ensure_window_range(run, store, torch_device)
    else:
        window_range = fit_feature_range(
            *window_x, features="window latents", encoder_sha256=run.sha256(AUTOENCODER_FILE)
        )
        save_range(run, WINDOW_RANGE_FILE, window_range)


def _clip_class_figures(head: ClipHead, store, videos: np.ndarray, x: np.ndarray) -> dict[str, Any]:
    predicted = head.predict(x)
    true = class_labels(store, videos[:, None], head.classes)
    return {"videos": len(videos), "video_accuracy": float((predicted == true).mean())}


def _clip_regression_figures(
    head: ClipHead, store, videos: np.ndarray, x: np.ndarray
) -> dict[str, Any]:
    predicted = head.predict(x)
    true = viscosity_labels(store, videos[:, None])
    return {
        "videos": len(videos),
        "mean_abs_log10_error": float(np.mean(np.abs(np.log10(predicted) - np.log10(true)))),
        "video_mae_cp": float(np.mean(np.abs(predicted - true))),
    }
