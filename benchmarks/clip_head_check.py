"""Cross-validated checks of the classification clip head on a trained run (issue 11).

Run after `make demo` (it reads a run, so `make bench` does not run it):

    .venv/bin/python benchmarks/clip_head_check.py ordinal runs/demo/classification
    .venv/bin/python benchmarks/clip_head_check.py autoencoder-time \
        datasets/demo-classification /tmp/ae-time 45 130

``ordinal`` compares the shrunk LDA the clip head fits against an ordinal head (one ridge
score of log10 cP, a Gaussian per class over its out-of-fold scores, the nearest class
mean), at every span and ridge α, by the same cross-validation over the train and
validation videos. ``autoencoder-time`` trains the demo's autoencoder for each budget
(seconds, fp32, 2 threads, channels_last_3d, seed 0) and fits the clip head on it.
Neither reads a test video.
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path

import numpy as np
from sklearn.model_selection import StratifiedKFold

from visclab.models.autoencoder_training import validation_rows
from visclab.models.clip_head import (
    ALPHA_GRID,
    CV_FOLDS,
    FIRST_WINDOWS_GRID,
    ClipRegressor,
    clip_features,
    cross_validated,
    feature_rows,
    fit_shrunk_lda,
)
from visclab.models.data import split_rows
from visclab.models.device import resolve_device
from visclab.models.head_training import class_labels, open_run_store, viscosity_labels
from visclab.models.latents import encode_rows
from visclab.models.run import Run


class OrdinalHead:
    """Classes read off one ridge score of log10 cP (their viscosities in the dataset)."""

    def __init__(self, x: np.ndarray, labels: np.ndarray, cp: np.ndarray, alpha: float):
        folds = min(CV_FOLDS, int(np.unique(labels, return_counts=True)[1].min()))
        scores = np.empty(len(labels))
        splitter = StratifiedKFold(max(folds, 2), shuffle=True, random_state=0)
        for fitted, held in splitter.split(x, labels):
            ridge = ClipRegressor.fit(x[fitted], cp[fitted], alpha)
            scores[held] = np.log10(ridge.predict_cp(x[held]))
        self.classes = np.unique(labels)
        self.means = np.array([scores[labels == c].mean() for c in self.classes])
        self.ridge = ClipRegressor.fit(x, cp, alpha)

    def predict(self, x: np.ndarray) -> np.ndarray:
        score = np.log10(self.ridge.predict_cp(x))
        return self.classes[np.argmin(np.abs(score[:, None] - self.means), axis=1)]


def ordinal(run_path: Path) -> None:
    run = Run.open(run_path)
    store = open_run_store(run)
    device = resolve_device("cpu")
    encoder = run.autoencoder(device).encoder
    splits = [
        split_rows(store, "train", run.fold),
        validation_rows(store, run.dataset_path, run.fold),
    ]
    encoded = []
    for rows in splits:
        rows = feature_rows(rows)
        encoded.append((rows, encode_rows(encoder, store, rows, device)))
    for first_windows in FIRST_WINDOWS_GRID:
        videos, x = (
            np.concatenate(parts)
            for parts in zip(
                *(clip_features(latents, rows, first_windows) for rows, latents in encoded),
                strict=True,
            )
        )
        labels = class_labels(store, videos[:, None], run.classes)
        cp = viscosity_labels(store, videos[:, None])
        accuracy = _accuracies(x, labels, cp, run.classes)
        print(
            f"span {first_windows} ({len(videos)} videos): "
            + ", ".join(f"{name} {value:.3f}" for name, value in accuracy.items()),
            flush=True,
        )


def _accuracies(
    x: np.ndarray, labels: np.ndarray, cp: np.ndarray, classes: list[str]
) -> dict[str, float]:
    """Cross-validated video accuracy of the shrunk LDA and of the ordinal head at each α."""

    def lda_misses(a: np.ndarray, b: np.ndarray) -> float:
        model = fit_shrunk_lda(x[a], labels[a], classes)
        named = np.array(model.classes)[model.predict(x[b].astype(np.float32))]
        return float((named != np.array(classes)[labels[b]]).sum())

    def ordinal_misses(a: np.ndarray, b: np.ndarray, alpha: float) -> float:
        head = OrdinalHead(x[a], labels[a], cp[a], alpha)
        return float((head.predict(x[b]) != labels[b]).sum())

    accuracy = {"lda": 1 - cross_validated(x, labels, lda_misses)}
    for alpha in ALPHA_GRID:
        misses = functools.partial(ordinal_misses, alpha=alpha)
        accuracy[f"ordinal α {alpha:g}"] = 1 - cross_validated(x, labels, misses)
    return accuracy


def autoencoder_time(dataset: Path, out: Path, budgets_s: list[float]) -> None:
    from visclab.demo import stages
    from visclab.demo.plan import DemoPlan, DemoSizing
    from visclab.models import train_autoencoder
    from visclab.models.architecture import named_architecture
    from visclab.models.head_training import train_clip_head

    plan = DemoPlan(device="cpu")
    sizing = DemoSizing({}, 0.0, 0.0, 0.0, 2, False, 0.0, "", channels_last=True)
    for budget_s in budgets_s:
        run = out / f"autoencoder-{budget_s:g}s"
        began = time.perf_counter()
        config = stages.training_config(plan, sizing, time_budget_s=budget_s, patience_epochs=25)
        train_autoencoder(dataset, run, config, arch=named_architecture("compact"))
        figures = train_clip_head(run, device="cpu")
        print(
            f"{budget_s:g} s of autoencoder training ({time.perf_counter() - began:.0f} s in "
            f"all): cross-validated {figures['cross-validated']}, validation when fitted on "
            f"train {figures['val (fitted on train)']}",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="check", required=True)
    ordinal_parser = commands.add_parser("ordinal")
    ordinal_parser.add_argument("run", type=Path)
    time_parser = commands.add_parser("autoencoder-time")
    time_parser.add_argument("dataset", type=Path)
    time_parser.add_argument("out", type=Path)
    time_parser.add_argument("budgets_s", type=float, nargs="+")
    args = parser.parse_args()
    if args.check == "ordinal":
        ordinal(args.run)
    else:
        autoencoder_time(args.dataset, args.out, args.budgets_s)


if __name__ == "__main__":
    main()
