"""Checks of the clip head on trained runs and throwaway datasets (issue 11).

Run after `make demo` (it reads a run, so `make bench` does not run it):

    .venv/bin/python benchmarks/clip_head_check.py ordinal runs/demo/classification
    .venv/bin/python benchmarks/clip_head_check.py autoencoder-time \
        datasets/demo-classification /tmp/ae-time 45 130
    .venv/bin/python benchmarks/clip_head_check.py videos-per-class \
        DATASET /tmp/per-class 120 16 24 0 --motion-weights 0 -1 5 20 50 200
    .venv/bin/python benchmarks/clip_head_check.py regression-motion DATASET /tmp/reg 150
    .venv/bin/python benchmarks/clip_head_check.py separation DATASET water coffee
    .venv/bin/python benchmarks/clip_head_check.py motion-cost runs/demo/classification /tmp/cost

``videos-per-class`` asks whether more classification videos would close the coffee /
water misses: on a larger session's dataset (``visclab record
src/visclab/protocols/classification-5-fluids.yaml --repetitions 48 --resolution 640x480
--fast --yes``, then ``visclab build-dataset`` with the demo's 0.2 / 0.2 test and
validation fractions) it trains one autoencoder as ``autoencoder-time`` does, then fits
the clip head (span by cross-validation, shrunk LDA) on ``draws`` random subsets of
``N`` train + validation videos per class and on all of them, and names the dataset's
own test videos with each: that throwaway dataset's test split is read once per fit.
``--motion-weights`` compares the clip head's inputs on the same draws: the latents alone
(0), with the surface motion weighted ``W`` times beside them, or the motion alone (-1);
the motion is the one the dataset's entries carry (measured by the build before the
resize), or with ``--stored-frames`` the one the stored frames give.

``regression-motion`` fits the regression clip head of one trained run twice (its kept
encoders among the candidates both times), with the latents alone and with the surface
motion offered to the cross-validation (``MOTION_TASKS`` widened), and evaluates each
once on that throwaway dataset's test split (``visclab record
src/visclab/protocols/regression-glycerol-8.yaml --repetitions 24 ...`` and its dataset).

``motion-cost`` fits a trained classification run's clip head the same two ways (on
copies) and prints the time and the cross-validated figure of each.

``separation`` gives d′ of two classes on the surface asymmetry over clip frames 0–49 and
50–99, on a dataset's stored frames and on true masks of the simulated lab.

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

from visclab.masks.surface import surface_motion_percent
from visclab.models.autoencoder_training import validation_rows
from visclab.models.clip_head import (
    ALPHA_GRID,
    CV_FOLDS,
    FIRST_WINDOWS_GRID,
    ClipRegressor,
    clip_features,
    cross_validated,
    dataset_motion,
    feature_rows,
    fit_shrunk_lda,
    motion_rows,
    with_motion,
)
from visclab.models.data import split_rows
from visclab.models.device import resolve_device
from visclab.models.head_data import class_labels, open_run_store, viscosity_labels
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
    from visclab.models.clip_head_training import train_clip_head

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


def videos_per_class(
    dataset: Path,
    out: Path,
    budget_s: float,
    per_class: list[int],
    draws: int,
    motion_weights: list[int],
    stored_frames: bool = False,
) -> None:
    """``motion_weights``: the surface motion's weight beside the latents (0: the latents
    alone, -1: the motion alone); ``stored_frames``: the motion measured on the stored
    frames, as before the build measured it on the masks ahead of the resize."""
    run_path = out / f"autoencoder-{budget_s:g}s"
    if not (run_path / "config.json").exists():  # a second call reuses the encoder
        autoencoder_time(dataset, out, [budget_s])
    run = Run.open(run_path)
    store = open_run_store(run)
    device = resolve_device("cpu")
    encoder = run.autoencoder(device).encoder
    parts = {}
    for name, rows in (
        ("fit", np.concatenate([split_rows(store, "train"), split_rows(store, "val")])),
        ("test", split_rows(store, "test")),
    ):
        rows = feature_rows(rows)
        parts[name] = (rows, encode_rows(encoder, store, rows, device))
    spans = {}
    for first_windows in FIRST_WINDOWS_GRID:
        spans[first_windows] = [
            clip_features(latents, rows, first_windows) for rows, latents in parts.values()
        ]
    fit_videos = spans[FIRST_WINDOWS_GRID[0]][0][0]
    test_videos = spans[FIRST_WINDOWS_GRID[0]][1][0]
    motion_of = (
        (lambda v: surface_motion_percent(store.video_frames(v)))
        if stored_frames
        else dataset_motion(store)
    )
    motion = [motion_rows(motion_of, videos) for videos in (fit_videos, test_videos)]
    fit_labels = class_labels(store, fit_videos[:, None], run.classes)
    test_labels = class_labels(store, test_videos[:, None], run.classes)
    truth = np.array(run.classes)[test_labels]

    def features(first_windows: int, weight: int) -> tuple[np.ndarray, np.ndarray]:
        if weight < 0:
            return motion[0], motion[1]
        (_, fit_x), (_, test_x) = spans[first_windows]
        return with_motion(fit_x, motion[0], weight), with_motion(test_x, motion[1], weight)

    rng = np.random.default_rng(0)
    for count in per_class:
        for draw in range(draws if count else 1):
            if count:
                chosen = np.concatenate(
                    [
                        rng.choice(np.flatnonzero(fit_labels == c), count, replace=False)
                        for c in np.unique(fit_labels)
                    ]
                )
            else:
                chosen = np.arange(len(fit_videos))
            labels = fit_labels[chosen]
            for weight in motion_weights:
                best = None
                for first_windows in FIRST_WINDOWS_GRID if weight >= 0 else [0]:
                    x = features(first_windows, weight)[0][chosen]

                    def misses(a, b, x=x, labels=labels) -> float:
                        model = fit_shrunk_lda(x[a], labels[a], run.classes)
                        named = np.array(model.classes)[model.predict(x[b].astype(np.float32))]
                        return float((named != np.array(run.classes)[labels[b]]).sum())

                    error = cross_validated(x, labels, misses)
                    if best is None or error < best[0]:
                        best = (error, first_windows)
                error, first_windows = best
                fit_x, test_x = features(first_windows, weight)
                model = fit_shrunk_lda(fit_x[chosen], labels, run.classes)
                named = np.array(model.classes)[model.predict(test_x.astype(np.float32))]
                wrong = [
                    f"{store.videos[int(v)].id} ({store.videos[int(v)].viscosity_cp:.2f} cP) as {n}"
                    for v, n, t in zip(test_videos, named, truth, strict=True)
                    if n != t
                ]
                reads = "motion alone" if weight < 0 else f"span {first_windows}, motion × {weight}"
                print(
                    f"{count or len(chosen) // len(run.classes)} videos per class (draw {draw}), "
                    f"{reads}: cross-validated {1 - error:.3f}; test "
                    f"{(named == truth).sum()} of {len(truth)}"
                    + (f"; missed {', '.join(wrong)}" if wrong else ""),
                    flush=True,
                )


def _with_and_without_motion(run: Path, out: Path) -> list[tuple[str, Path, float, dict]]:
    """Copies of ``run`` with the clip head fitted on the latents alone and with the
    surface motion offered to the cross-validation: (name, copy, seconds, figures)."""
    import shutil
    from unittest import mock

    from visclab.models.clip_head_training import train_clip_head

    fitted = []
    for name, grid in (("latents alone", (0,)), ("motion chosen by cross-validation", None)):
        copy = out / name.replace(" ", "-")
        shutil.rmtree(copy, ignore_errors=True)
        shutil.copytree(run, copy)
        began = time.perf_counter()
        if grid is None:  # offered to a regression head too
            with mock.patch(
                "visclab.models.clip_head_training.MOTION_TASKS", ("classification", "regression")
            ):
                figures = train_clip_head(copy, device="cpu")
        else:
            with mock.patch("visclab.models.clip_head_training.MOTION_GRID", grid):
                figures = train_clip_head(copy, device="cpu")
        fitted.append((name, copy, time.perf_counter() - began, figures))
    return fitted


def motion_cost(run: Path, out: Path) -> None:
    for name, copy, fit_s, figures in _with_and_without_motion(run, out):
        record = Run.open(copy).record.clip_head
        print(
            f"{name}: fitted in {fit_s:.1f} s, span {record.first_windows}, motion × "
            f"{record.motion_weight}; cross-validated {figures['cross-validated']}",
            flush=True,
        )


def regression_motion(dataset: Path, out: Path, budget_s: float) -> None:
    """The regression clip head fitted with and without the surface motion on one encoder,
    each evaluated once on that throwaway dataset's test split."""
    from visclab.models import evaluate

    encoder_run = out / f"autoencoder-{budget_s:g}s"
    if not (encoder_run / "config.json").exists():
        autoencoder_time(dataset, out, [budget_s])
    for name, run_path, fit_s, figures in _with_and_without_motion(encoder_run, out):
        evaluate(run_path, device="cpu")
        run = Run.open(run_path)
        record, test = run.record.clip_head, run.record.evaluation.clip_head
        within = sum(level.median_relative_error <= 0.10 for level in test.levels)
        print(
            f"{name}: fitted in {fit_s:.0f} s, span {record.first_windows}, motion × "
            f"{record.motion_weight}, {record.regressor} α {record.alpha:g}; cross-validated "
            f"{figures['cross-validated']['mean_abs_log10_error']:.4f} mean |log10 error|; "
            f"test: {within} of {len(test.levels)} levels within 10 %, ρ {test.spearman_rho:.3f}; "
            + ", ".join(
                f"{level.sample} {100 * level.median_relative_error:.1f} %" for level in test.levels
            ),
            flush=True,
        )


def separation_check(dataset: Path, first: str, second: str, repetitions: int) -> None:
    """d′ of two fluid classes on the asymmetry over clip frames 0–49 and 50–99: on the
    dataset's stored frames (every video of each class), on the motion its entries carry
    (measured by the build before the resize; those two spans and all five), and on true
    480 × 360 masks of the simulated lab at each class's viscosity in that dataset."""
    from visclab.masks.surface import MOTION_STARTS
    from visclab.processing import DatasetStore
    from visclab.sim.class_overlap import motion_features as true_mask_features
    from visclab.sim.class_overlap import separation

    store = DatasetStore.open(dataset)
    stored, built, viscosity = {}, {}, {}
    two = [MOTION_STARTS.index(0), MOTION_STARTS.index(50)]
    for name in (first, second):
        videos = [i for i, v in enumerate(store.videos) if v.fluid_class == name]
        stored[name] = np.array([surface_motion_percent(store.video_frames(i)) for i in videos])
        entries = [store.videos[i].surface_motion_percent for i in videos]
        built[name] = np.array(entries) if None not in entries else None
        viscosity[name] = float(np.median([store.videos[i].viscosity_cp for i in videos]))
    true = {
        name: true_mask_features(name, viscosity[name], repetitions=repetitions, seed=1000 * k)
        for k, name in enumerate((first, second))
    }

    def d(sample: dict, columns) -> str:
        if sample[first] is None or sample[second] is None:
            return "—"
        return f"{separation(sample[first][:, columns], sample[second][:, columns]):.2f}"

    every = list(range(len(MOTION_STARTS)))
    print(
        f"{first} ({viscosity[first]:.3g} cP) against {second} ({viscosity[second]:.3g} cP), "
        f"{len(stored[first])} and {len(stored[second])} videos: d′ over frames 0–49 and "
        f"50–99 {d(stored, two)} on the stored frames, {d(built, two)} as the build measured "
        f"it before the resize; over all {len(every)} spans {d(stored, every)} and "
        f"{d(built, every)}; {separation(true[first], true[second]):.2f} on true 480 × 360 "
        f"masks over the two spans ({repetitions} repetitions each)",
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
    per_class_parser = commands.add_parser("videos-per-class")
    per_class_parser.add_argument("dataset", type=Path)
    per_class_parser.add_argument("out", type=Path)
    per_class_parser.add_argument("budget_s", type=float)
    per_class_parser.add_argument("per_class", type=int, nargs="+")
    per_class_parser.add_argument("--draws", type=int, default=3)
    per_class_parser.add_argument("--motion-weights", type=int, nargs="+", default=[0])
    per_class_parser.add_argument("--stored-frames", action="store_true")
    regression_parser = commands.add_parser("regression-motion")
    regression_parser.add_argument("dataset", type=Path)
    regression_parser.add_argument("out", type=Path)
    regression_parser.add_argument("budget_s", type=float)
    cost_parser = commands.add_parser("motion-cost")
    cost_parser.add_argument("run", type=Path)
    cost_parser.add_argument("out", type=Path)
    separation_parser = commands.add_parser("separation")
    separation_parser.add_argument("dataset", type=Path)
    separation_parser.add_argument("first")
    separation_parser.add_argument("second")
    separation_parser.add_argument("--repetitions", type=int, default=24)
    args = parser.parse_args()
    if args.check == "ordinal":
        ordinal(args.run)
    elif args.check == "autoencoder-time":
        autoencoder_time(args.dataset, args.out, args.budgets_s)
    elif args.check == "motion-cost":
        motion_cost(args.run, args.out)
    elif args.check == "separation":
        separation_check(args.dataset, args.first, args.second, args.repetitions)
    elif args.check == "regression-motion":
        regression_motion(args.dataset, args.out, args.budget_s)
    else:
        videos_per_class(
            args.dataset,
            args.out,
            args.budget_s,
            args.per_class,
            args.draws,
            args.motion_weights,
            args.stored_frames,
        )


if __name__ == "__main__":
    main()
