"""The clip head: per-video features, shrunk LDA, cross-validated selection that never
reads a test video, evaluate, predict, and refusal of a damaged or foreign head file."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from visclab.cli import app
from visclab.models import clip_head as clip_head_module
from visclab.models import evaluate, train_clip_head
from visclab.models.autoencoder_training import SNAPSHOT_EPOCHS
from visclab.models.batch import prediction_row, write_table
from visclab.models.clip_head import (
    CLIP_HEAD_FILE,
    FIRST_WINDOWS_GRID,
    clip_features,
    cross_validated,
    dataset_motion,
    feature_rows,
    fit_shrunk_lda,
)
from visclab.models.clip_head_training import REGRESSION_CANDIDATES
from visclab.models.errors import ModelError
from visclab.models.prediction import predict_clip
from visclab.models.run import Run, autoencoder_file
from visclab.processing import DatasetStore


def test_features_are_the_mean_and_std_of_the_chosen_window_starts() -> None:
    rows = np.array([(3, s) for s in (0, 2, 4, 6)] + [(1, s) for s in (0, 2)])
    latents = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 1.0], [100.0, 1.0], [5.0, -1.0], [7.0, 1.0]])
    videos, features = clip_features(latents, rows, first_windows=6)
    assert videos.tolist() == [1, 3]
    np.testing.assert_allclose(features[1], [2.0, 1.0, np.std([0, 2, 4]), 0.0])
    np.testing.assert_allclose(features[0], [6.0, 0.0, 1.0, 1.0])
    _, every = clip_features(latents, rows, first_windows=0)
    assert every[1][0] == pytest.approx(np.mean([0, 2, 4, 100]))
    # A video with no start below the span falls back to all of its windows.
    _, late = clip_features(latents[:4], rows[:4] + np.array([0, 10]), first_windows=6)
    assert late[0][0] == pytest.approx(np.mean([0, 2, 4, 100]))
    assert feature_rows(np.array([(0, s) for s in range(5)]))[:, 1].tolist() == [0, 2, 4]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.integers(0, 3), min_size=1, max_size=30),
    st.integers(0, 20),
    st.integers(1, 6),
)
def test_features_have_one_finite_row_per_video(videos: list[int], span: int, dim: int) -> None:
    rows = np.array([(v, 2 * i) for i, v in enumerate(videos)])
    latents = np.random.default_rng(len(videos)).normal(size=(len(rows), dim))
    out_videos, features = clip_features(latents, rows, span)
    assert out_videos.tolist() == sorted(set(videos))
    assert features.shape == (len(set(videos)), 2 * dim) and np.isfinite(features).all()
    assert (features[:, dim:] >= 0).all()


def _copy(run: Path, tmp_path: Path) -> Path:
    out = tmp_path / run.name
    shutil.copytree(run, out)
    return out


def test_classification_head_is_chosen_on_validation_and_evaluated_once_on_test(
    class_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run_path = _copy(class_run, tmp_path)
    store = DatasetStore.open(Run.open(run_path).dataset_path)
    test_videos = set(store.indices("test"))
    seen: list[int] = []
    real_features = clip_head_module.clip_features

    def spy(latents, rows, first_windows):
        seen.extend(int(v) for v in np.unique(rows[:, 0]))
        return real_features(latents, rows, first_windows)

    monkeypatch.setattr("visclab.models.clip_head_training.clip_features", spy)
    metrics = train_clip_head(run_path, device="cpu", num_threads=1)
    assert seen and not test_videos & set(seen)  # selection never read a test video
    assert metrics["val (fitted on train)"]["videos"] == len(store.indices("val"))
    fitted = len(store.indices("train")) + len(store.indices("val"))
    assert metrics["cross-validated"]["videos"] == metrics["train + val (fitted)"]["videos"]
    assert metrics["train + val (fitted)"]["videos"] == fitted
    record = Run.open(run_path).record.clip_head
    assert record is not None and record.task == "classification"
    assert record.selected_on == "cross-validation" and record.fitted_on == "train+val"
    assert len(record.search) == 3 and record.c is None and record.alpha is None
    best = max(e["cv_video_accuracy"] for e in record.search)
    chosen = [e for e in record.search if e["first_windows"] == record.first_windows]
    assert chosen[0]["cv_video_accuracy"] == best
    assert Run.open(run_path).sha256(CLIP_HEAD_FILE) is not None

    evaluate(run_path, device="cpu")
    stamp = Run.open(run_path).record.evaluation
    assert stamp is not None and stamp.clip_head is not None
    assert stamp.clip_head.videos == len(test_videos)
    assert sum(stamp.clip_head.videos_per_class.values()) == len(test_videos)
    assert "## Clip head" in (run_path / "report.md").read_text()

    prediction = predict_clip(run_path, store.video_frames(0), device="cpu")
    assert prediction.clip_head_fluid_class in store.classes
    assert prediction.to_dict()["clip_head"]["fluid_class"] == prediction.clip_head_fluid_class


def test_regression_head_gives_one_value_per_video_and_a_level_table(
    glycerol_run: Path, tmp_path: Path
) -> None:
    run_path = _copy(glycerol_run, tmp_path)
    result = CliRunner().invoke(app, ["train", "clip-head", str(run_path), "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert "mean |log10 error|" in result.output
    record = Run.open(run_path).record.clip_head
    assert record is not None and record.task == "regression"
    # Every span was tried with each ridge α, plain and read against the levels (mean and
    # median); the best was kept.
    assert {e["regressor"] for e in record.search} == {"ridge", "levels", "level-median"}
    # ... on the best checkpoint's encoder and on each other snapshot the run kept.
    run = Run.open(run_path)
    best_epoch = run.record.autoencoder.best_epoch
    kept = {e for e in SNAPSHOT_EPOCHS if run.has(autoencoder_file(e))}
    encoders = {int(e["encoder_epoch"]) for e in record.search}
    assert encoders == {best_epoch} | kept
    assert len(record.search) == (
        len(FIRST_WINDOWS_GRID) * len(REGRESSION_CANDIDATES) * len(encoders)
    )
    best = min(e["cv_mean_abs_log10_error"] for e in record.search)
    [chosen] = [
        e
        for e in record.search
        if e["first_windows"] == record.first_windows
        and e["regressor"] == record.regressor
        and e.get("alpha") == record.alpha
        and e["encoder_epoch"] == (record.encoder_epoch or best_epoch)
    ]
    assert chosen["cv_mean_abs_log10_error"] == best
    assert record.alpha is not None and record.regressor in ("ridge", "levels", "level-median")
    assert Run.open(run_path).clip_head().regressor == record.regressor
    evaluate(run_path, device="cpu")
    figures = Run.open(run_path).record.evaluation.clip_head  # type: ignore[union-attr]
    store = DatasetStore.open(Run.open(run_path).dataset_path)
    test_samples = {store.videos[i].sample for i in store.indices("test")}
    assert figures is not None and {level.sample for level in figures.levels} == test_samples
    assert figures.video_mae_cp is not None and figures.video_mae_cp >= 0
    prediction = predict_clip(run_path, store.video_frames(0), device="cpu")
    assert prediction.clip_head_viscosity_cp is not None and prediction.clip_head_viscosity_cp > 0
    # The batch table carries the clip head's value beside the paper's regressor's.
    table = tmp_path / "predictions.csv"
    write_table([prediction_row("video-0", "sha", prediction)], [], table)
    [line] = list(csv.DictReader(table.open()))
    assert float(line["clip_head_viscosity_cp"]) == pytest.approx(prediction.clip_head_viscosity_cp)
    assert float(line["viscosity_cp"]) == pytest.approx(prediction.viscosity_cp)
    assert line["clip_head_fluid_class"] == ""


@pytest.mark.filterwarnings("ignore:invalid value encountered in divide")  # PCA of zeros
def test_a_regression_head_reads_the_kept_encoder_that_cross_validates_best(
    glycerol_dataset: Path, tiny_config, tiny_arch, tmp_path: Path
) -> None:
    """The best checkpoint replaced by an encoder that carries nothing (all weights 0):
    the cross-validation takes a kept snapshot, and evaluate and predict read that
    snapshot; a damaged snapshot or a retrained one is refused, never read as another."""
    from visclab.models import train_autoencoder, train_regressor
    from visclab.models.architecture import Autoencoder
    from visclab.models.checkpoint import save_tensors
    from visclab.models.data import split_rows
    from visclab.models.latents import encode_rows

    run_path = tmp_path / "run"
    train_autoencoder(
        glycerol_dataset, run_path, tiny_config(epochs=4), arch=tiny_arch, show_progress=False
    )
    run = Run.open(run_path)
    assert all(run.has(autoencoder_file(e)) for e in SNAPSHOT_EPOCHS if e <= 4)
    assert not run.has(autoencoder_file(3))
    with pytest.raises(ModelError, match="kept no autoencoder of epoch 3"):
        run.autoencoder(epoch=3)
    blank = Autoencoder(run.arch)
    for tensor in blank.state_dict().values():
        tensor.zero_()
    sha = save_tensors(
        run.file("autoencoder.safetensors"), blank.state_dict(), kind="autoencoder", arch=run.arch
    )
    run.record_file("autoencoder.safetensors", sha)
    run.record.autoencoder.best_epoch = 1
    run.save()
    train_regressor(
        run_path,
        "frozen",
        tiny_config(epochs=1, augment=False),
        target="log_cp",
        show_progress=False,
    )
    train_clip_head(run_path, device="cpu", num_threads=1)
    run = Run.open(run_path)
    record = run.record.clip_head
    assert record is not None and record.encoder_epoch in SNAPSHOT_EPOCHS
    snapshot = autoencoder_file(record.encoder_epoch)
    assert record.autoencoder_sha256 == run.sha256(snapshot)
    assert f"after epoch {record.encoder_epoch}" in clip_head_module.choice_text(record)

    # evaluate's and predict's values are the head on the snapshot's latents.
    store = DatasetStore.open(glycerol_dataset)
    evaluate(run_path, device="cpu")
    clip_section = (run_path / "report.md").read_text().split("## Clip head")[1]
    assert f"encoder's latents (the encoder as it was after epoch {record.encoder_epoch})" in (
        clip_section
    )
    stamp = Run.open(run_path).record.evaluation
    assert stamp is not None and stamp.weights[snapshot] == run.sha256(snapshot)
    figures = stamp.clip_head
    encoder = run.autoencoder(epoch=record.encoder_epoch).encoder
    head = run.clip_head()

    def snapshot_values(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        latents = encode_rows(encoder, store, rows, torch.device("cpu"), 64)
        videos, features = head.features(latents, rows, dataset_motion(store))
        return videos, head.predict(features)

    videos, values = snapshot_values(feature_rows(split_rows(store, "test", None)))
    truth = np.array([store.videos[int(v)].viscosity_cp for v in videos])
    assert figures is not None and figures.video_mae_cp == pytest.approx(
        float(np.mean(np.abs(values - truth))), rel=1e-4
    )
    prediction = predict_clip(run_path, store.video_frames(0), device="cpu")
    starts = np.arange(store.window_count(0))
    _, [alone] = snapshot_values(feature_rows(np.stack([np.zeros_like(starts), starts], axis=1)))
    assert prediction.clip_head_viscosity_cp == pytest.approx(float(alone), rel=1e-4)

    # A damaged snapshot is refused by its digest; one replaced by a retraining, recorded
    # as the run's file, is not the one the head was fitted on.
    data = run.file(snapshot).read_bytes()
    run.file(snapshot).write_bytes(data[:-8] + bytes(8))
    with pytest.raises(ModelError):
        evaluate(run_path, device="cpu")
    run.file(snapshot).write_bytes(data)
    other = save_tensors(run.file(snapshot), blank.state_dict(), kind="autoencoder", arch=run.arch)
    run.record_file(snapshot, other)
    run.save()
    with pytest.raises(ModelError, match="fitted on another"):
        predict_clip(run_path, store.video_frames(0), device="cpu")


def test_a_damaged_or_foreign_clip_head_is_refused(
    class_run: Path, glycerol_run: Path, tmp_path: Path, tiny_arch
) -> None:
    run_path = _copy(class_run, tmp_path)
    train_clip_head(run_path, device="cpu", num_threads=1)
    head_file = run_path / CLIP_HEAD_FILE
    data = bytearray(head_file.read_bytes())
    data[-3] ^= 0xFF
    head_file.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="sha256"):
        evaluate(run_path, device="cpu")
    result = subprocess.run(
        [sys.executable, "-c", "from visclab.cli import main; main()", "evaluate", str(run_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "sha256" in result.stderr and len(result.stderr.strip().splitlines()) <= 2

    other = _copy(glycerol_run, tmp_path / "other")
    train_clip_head(other, device="cpu", num_threads=1)
    # The regression head's file in the classification run: a different task and shape.
    shutil.copy(other / CLIP_HEAD_FILE, head_file)
    with pytest.raises(ModelError):
        Run.open(run_path).clip_head()


def test_heads_refuse_a_class_validated_but_never_trained(class_dataset: Path) -> None:
    from visclab.models.head_data import check_heads_can_learn

    store = DatasetStore.open(class_dataset)
    by_class: dict[str, list[int]] = {}
    for i in store.indices("train"):
        by_class.setdefault(store.videos[i].fluid_class, []).append(i)
    water, soap = by_class["water"], by_class["dish_soap"]
    train = np.array([(v, 0) for v in water])
    check_heads_can_learn(store, train, np.array([(water[0], 0)]))
    with pytest.raises(ModelError, match=r"\['dish_soap'\] have no train videos"):
        check_heads_can_learn(store, train, np.array([(soap[0], 0)]))
    with pytest.raises(ModelError, match="train split is empty"):
        check_heads_can_learn(store, np.zeros((0, 2), dtype=np.int64), train)


@pytest.mark.parametrize("n_classes", [2, 4])
def test_shrunk_lda_as_stored_predicts_what_sklearn_predicts(n_classes: int) -> None:
    from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
    from sklearn.preprocessing import StandardScaler

    rng = np.random.default_rng(n_classes)
    labels = np.repeat(np.arange(n_classes), 8)
    # More features than videos, as in the demo: the shrinkage is what makes it fit.
    features = rng.normal(size=(len(labels), 40)) + labels[:, None] * rng.normal(size=40)
    classes = [f"class{i}" for i in range(n_classes)]
    head = fit_shrunk_lda(features, labels, classes)
    scaler = StandardScaler().fit(features)
    reference = LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto")
    reference.fit(scaler.transform(features), labels)
    fresh = rng.normal(size=(50, 40)) + rng.integers(0, n_classes, 50)[:, None]
    np.testing.assert_array_equal(
        head.predict(fresh.astype(np.float32)), reference.predict(scaler.transform(fresh))
    )
    assert head.classes == classes


@settings(max_examples=30, deadline=None)
@given(
    counts=st.lists(st.integers(2, 9), min_size=1, max_size=4),
    repeats=st.integers(1, 3),
)
def test_cross_validation_holds_every_video_out_once_per_repeat(
    counts: list[int], repeats: int
) -> None:
    strata = np.repeat(np.arange(len(counts)), counts)
    held: list[int] = []

    def fit_and_score(train_index: np.ndarray, held_index: np.ndarray) -> float:
        assert not set(train_index) & set(held_index)
        held.extend(int(i) for i in held_index)
        return float(len(held_index))  # one error per held-out video

    value = cross_validated(
        np.zeros((len(strata), 3)), strata, fit_and_score, seed=0, repeats=repeats
    )
    assert value == pytest.approx(1.0)
    assert sorted(held) == sorted(list(range(len(strata))) * repeats)


def test_cross_validation_refuses_a_class_with_one_video() -> None:
    with pytest.raises(ModelError, match="at least 2 train or validation videos"):
        cross_validated(np.zeros((5, 2)), np.array([0, 0, 0, 0, 1]), lambda a, b: 0.0)


@pytest.mark.parametrize("estimate", ["mean", "median"])
@pytest.mark.parametrize("n_levels", [2, 5])
def test_level_regressor_rises_with_the_ridge_score_and_survives_a_round_trip(
    n_levels: int, estimate: str, tmp_path: Path
) -> None:
    from visclab.models.clip_head import (
        MEDIAN_NUDGE_LOG10,
        ClipHead,
        ClipRegressor,
        LevelRegressor,
    )

    rng = np.random.default_rng(n_levels)
    cp = np.geomspace(1.0, 224.0, n_levels)
    labels = np.repeat(np.arange(n_levels), 7)
    direction = rng.normal(size=30)
    features = rng.normal(size=(len(labels), 30)) + labels[:, None] * direction
    model = LevelRegressor.fit(features, cp[labels], alpha=10.0, estimate=estimate)  # type: ignore[arg-type]
    assert (np.diff(model.score_means) >= 0).all() and model.score_std[0] > 0
    # Its ridge is the plain ridge fitted on the same videos.
    plain = ClipRegressor.fit(features, cp[labels], 10.0)
    fresh = rng.normal(size=(40, 30)) + rng.uniform(-2, n_levels + 2, 40)[:, None] * direction
    np.testing.assert_allclose(model.ridge.predict_cp(fresh), plain.predict_cp(fresh), rtol=1e-5)
    # Its estimate rises with the ridge's score and stays within the fitted levels.
    order = np.argsort(plain.predict_cp(fresh))
    estimates = model.predict_cp(fresh)
    assert (np.diff(estimates[order]) >= -1e-9 * estimates[order][1:]).all()
    if estimate == "mean":
        assert (estimates >= cp[0] * (1 - 1e-5)).all()
        assert (estimates <= cp[-1] * (1 + 1e-5)).all()
    else:  # a fitted level, nudged so that the order is the ridge score's, strictly
        distance = np.abs(np.log10(estimates)[:, None] - np.log10(cp)[None, :]).min(axis=1)
        assert (distance <= MEDIAN_NUDGE_LOG10 + 1e-6).all()
        assert (np.diff(estimates[order]) > 0).all()
    # Videos of a fitted level get close to its value.
    near = model.predict_cp(features)
    assert np.median(np.abs(np.log10(near) - np.log10(cp[labels]))) < 0.05

    head = ClipHead("regression", 40, model)
    path = tmp_path / CLIP_HEAD_FILE
    sha = head.save(path, latent_dim=15)
    loaded = ClipHead.load(path, latent_dim=15, sha256=sha)
    assert loaded.regressor == {"mean": "levels", "median": "level-median"}[estimate]
    assert loaded.first_windows == 40
    np.testing.assert_allclose(loaded.predict(fresh), head.predict(fresh), rtol=1e-6)
    with pytest.raises(ModelError, match="does not fit this run"):
        ClipHead.load(path, latent_dim=16, sha256=sha)


@pytest.mark.parametrize(
    "damage",
    [
        {"level_log10_cp": np.array([0.0, np.nan, 2.0])},
        {"level_log10_cp": np.array([0.0, 2.0, 1.0])},  # not rising
        {"score_means": np.array([0.5, 0.1, 2.0])},
        {"score_std": np.array([0.0])},
    ],
)
def test_a_level_head_with_damaged_levels_is_refused(damage: dict, tmp_path: Path) -> None:
    from dataclasses import replace

    from visclab.models.clip_head import ClipHead, LevelRegressor

    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(3), 6)
    features = rng.normal(size=(18, 8)) + labels[:, None]
    model = LevelRegressor.fit(features, np.array([1.0, 6.0, 224.0])[labels], alpha=1.0)
    damaged = replace(model, **{k: v.astype(np.float32) for k, v in damage.items()})
    path = tmp_path / CLIP_HEAD_FILE
    sha = ClipHead("regression", 0, damaged).save(path, latent_dim=4)
    with pytest.raises(ModelError, match="does not fit this run"):
        ClipHead.load(path, latent_dim=4, sha256=sha)


def test_a_level_head_needs_two_levels_and_a_repeated_one() -> None:
    from visclab.models.clip_head import LevelRegressor

    features = np.random.default_rng(1).normal(size=(5, 4))
    with pytest.raises(ModelError, match="at least 2 viscosity levels"):
        LevelRegressor.fit(features[:3], np.array([1.0, 6.0, 224.0]), alpha=1.0)
    with pytest.raises(ModelError, match="at least 2 viscosity levels"):
        LevelRegressor.fit(features, np.full(5, 6.0), alpha=1.0)
    # A level of a single video (a cross-validation fold of a small dataset) still fits.
    model = LevelRegressor.fit(features, np.array([1.0, 1.0, 6.0, 6.0, 224.0]), alpha=1.0)
    assert np.isfinite(model.predict_cp(features)).all()


@settings(max_examples=60, deadline=None)
@given(
    gaps=st.lists(st.floats(0.05, 1.0), min_size=1, max_size=7),
    std=st.floats(0.01, 1.0),
    scores=st.lists(st.floats(-5.0, 5.0), min_size=2, max_size=30, unique=True),
)
def test_the_median_level_estimate_keeps_the_score_order_near_a_level(
    gaps: list[float], std: float, scores: list[float]
) -> None:
    """For any levels and spread, the posterior-median estimate names a fitted level
    (within the nudge) and rises strictly with the ridge's score."""
    from visclab.models.clip_head import MEDIAN_NUDGE_LOG10, ClipRegressor, LevelRegressor

    levels = np.concatenate([[0.0], np.cumsum(gaps)])
    ridge = ClipRegressor(  # its score (log10 cP) is the first feature itself
        mean=np.zeros(1, np.float32),
        scale=np.ones(1, np.float32),
        coef=np.ones((1, 1), np.float32),
        intercept=np.zeros(1, np.float32),
    )
    model = LevelRegressor(
        ridge,
        score_means=levels.astype(np.float32),
        score_std=np.array([std], np.float32),
        level_log10_cp=levels.astype(np.float32),
        estimate="median",
    )
    ordered = np.sort(np.asarray(scores, dtype=np.float32))[:, None]
    estimates = np.log10(model.predict_cp(ordered))
    distance = np.abs(estimates[:, None] - levels[None, :]).min(axis=1)
    assert (distance <= MEDIAN_NUDGE_LOG10 + 1e-5).all()
    distinct = np.diff(ordered[:, 0]) > 1e-4  # float32 scores closer than that may tie
    assert (np.diff(estimates)[distinct] >= 0).all()


def _rocking_clip(frames: int, rocking: range, height: int = 20, width: int = 60) -> np.ndarray:
    """A fluid strip whose surface tilts back and forth only in the frames of ``rocking``."""
    masks = np.zeros((frames, height, width), np.uint8)
    x = np.arange(width) - width / 2
    for t in range(frames):
        slope = 0.1 * np.sin(2 * np.pi * t / 30) if t in rocking else 0.0
        top = np.round(height / 2 - slope * x).astype(int)
        for column, row in enumerate(top):
            masks[t, max(row, 0) :, column] = 1
    return masks


def test_the_surface_motion_is_the_first_waves_rocking_in_each_span() -> None:
    from visclab.masks.errors import MaskError
    from visclab.masks.surface import MOTION_FRAMES, MOTION_STARTS, surface_motion_percent

    motion = np.array(surface_motion_percent(_rocking_clip(MOTION_FRAMES, range(100, 150))))
    assert motion.shape == (len(MOTION_STARTS),) and np.isfinite(motion).all()
    # Only the spans that reach into frames 100–149 (75–124 and 100–149) see it move.
    assert motion[:3] == pytest.approx(0.0, abs=1e-9)
    assert motion[4] > motion[3] > 0.5
    with pytest.raises(MaskError, match=r"too short for the surface motion"):
        surface_motion_percent(_rocking_clip(MOTION_FRAMES - 1, range(0)))
    with pytest.raises(MaskError, match=r"no fluid"):
        surface_motion_percent(np.zeros((MOTION_FRAMES, 20, 60), np.uint8))


FLUIDS = {"water": ("water", 1.0), "oil": ("oil", 25.0), "dish_soap": ("dish_soap", 600.0)}


def _full_length_run(
    synthetic_writer, tiny_config, tiny_arch, tmp_path: Path, levels: dict = FLUIDS
):
    """(dataset, run): six clips per level, long enough for the surface motion, and an
    autoencoder trained on them; with a classifier when the levels are fluid classes."""
    from visclab.models import train_autoencoder, train_classifier
    from visclab.models.clip_head import MOTION_FRAMES

    dataset = tmp_path / "full-length"
    synthetic_writer(dataset, levels, videos_per_level=6, frames=MOTION_FRAMES)
    run_path = tmp_path / "run"
    train_autoencoder(
        dataset,
        run_path,
        tiny_config(epochs=1, windows_per_video=4),
        arch=tiny_arch,
        show_progress=False,
    )
    if len({fluid for fluid, _ in levels.values()}) > 1:
        train_classifier(run_path, device="cpu", num_threads=1)
    return dataset, run_path


def test_a_head_on_full_length_clips_chooses_whether_to_read_the_surface_motion(
    synthetic_writer, tiny_config, tiny_arch, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import visclab.models.clip_head_training as clip_head_training
    from visclab.models.clip_head import MOTION_GRID, MOTION_STARTS, ClipHead

    dataset, run_path = _full_length_run(synthetic_writer, tiny_config, tiny_arch, tmp_path)
    read: list[int] = []

    def spy(store):
        motion_of = dataset_motion(store)

        def read_motion(index: int):
            read.append(index)
            return motion_of(index)

        return read_motion

    monkeypatch.setattr(clip_head_training, "dataset_motion", spy)
    train_clip_head(run_path, device="cpu", num_threads=1)
    monkeypatch.undo()
    store = DatasetStore.open(dataset)
    assert read and not set(read) & set(store.indices("test"))  # no test video's motion
    record = Run.open(run_path).record.clip_head
    assert record is not None
    # Every span was tried with and without the surface motion; the best was kept.
    tried = {(e["first_windows"], e["motion_weight"]) for e in record.search}
    assert tried == {(span, weight) for span in FIRST_WINDOWS_GRID for weight in MOTION_GRID}
    best = max(e["cv_video_accuracy"] for e in record.search)
    [chosen] = [
        e
        for e in record.search
        if (e["first_windows"], e["motion_weight"]) == (record.first_windows, record.motion_weight)
    ]
    assert chosen["cv_video_accuracy"] == best
    head = Run.open(run_path).clip_head()
    assert head.motion_weight == record.motion_weight
    evaluate(run_path, device="cpu")
    prediction = predict_clip(
        run_path,
        store.video_frames(0),
        device="cpu",
        surface_motion_percent=store.videos[0].surface_motion_percent,
    )
    assert prediction.clip_head_fluid_class in store.classes

    # A head whose file claims another motion weight than its arrays hold is refused.
    moved = ClipHead(head.task, head.first_windows, head.model, head.motion_weight + 3)
    moved.save(tmp_path / CLIP_HEAD_FILE, latent_dim=tiny_arch.latent_dim)
    with pytest.raises(ModelError, match="does not fit"):
        ClipHead.load(tmp_path / CLIP_HEAD_FILE, latent_dim=tiny_arch.latent_dim, sha256=None)
    # A motion head from before the motion was measured ahead of the resize (its file
    # does not say where its motion came from) is refused, not fed figures of another scale.
    from safetensors import safe_open
    from safetensors.torch import save_file

    older = tmp_path / "older-clip-head.safetensors"
    weighted = ClipHead(head.task, head.first_windows, head.model, MOTION_GRID[-1])
    weighted.save(older, latent_dim=tiny_arch.latent_dim)
    with safe_open(str(older), "pt") as handle:
        metadata = dict(handle.metadata())
        tensors = {key: handle.get_tensor(key) for key in handle.keys()}  # noqa: SIM118
    del metadata["motion_source"]
    save_file(tensors, str(older), metadata=metadata)
    with pytest.raises(ModelError, match=r"measured on the stored frames.*build the dataset"):
        ClipHead.load(older, latent_dim=tiny_arch.latent_dim, sha256=None)
    # config.json edited to claim another weight than the head file holds: refused, not
    # reported as what the head read.
    config = run_path / "config.json"
    original = config.read_text()
    edited = json.loads(original)
    edited["clip_head"]["motion_weight"] = record.motion_weight + 7
    config.write_text(json.dumps(edited))
    with pytest.raises(ModelError, match=r"disagrees with clip-head\.safetensors"):
        Run.open(run_path).clip_head()
    config.write_text(original)

    # With the motion block the features grow by the weight per span, without it not at all.
    for weight in MOTION_GRID:
        weighted = ClipHead(head.task, head.first_windows, head.model, weight)
        _, features = weighted.features(
            np.zeros((2, tiny_arch.latent_dim)), np.array([(0, 0), (0, 2)]), dataset_motion(store)
        )
        assert features.shape == (1, 2 * tiny_arch.latent_dim + weight * len(MOTION_STARTS))


def test_a_regression_head_on_full_length_clips_is_offered_the_surface_motion(
    synthetic_writer, tiny_config, tiny_arch, tmp_path: Path
) -> None:
    """Glycerol clips long enough for the surface motion: the regression head's search
    covers every span with and without it, keeps the best, and evaluate reads it."""
    from visclab.models.clip_head import MOTION_GRID

    levels = {f"glycerol_{cp:g}": ("glycerol", cp) for cp in (1.0, 6.0, 60.0)}
    _, run_path = _full_length_run(synthetic_writer, tiny_config, tiny_arch, tmp_path, levels)
    train_clip_head(run_path, device="cpu", num_threads=1)
    record = Run.open(run_path).record.clip_head
    assert record is not None and record.task == "regression"
    tried = {(e["first_windows"], e["motion_weight"]) for e in record.search}
    assert tried == {(span, weight) for span in FIRST_WINDOWS_GRID for weight in MOTION_GRID}
    best = min(e["cv_mean_abs_log10_error"] for e in record.search)
    chosen = [
        e["cv_mean_abs_log10_error"]
        for e in record.search
        if (e["first_windows"], e["motion_weight"], e["regressor"], e.get("alpha"))
        == (record.first_windows, record.motion_weight, record.regressor, record.alpha)
    ]
    assert best in chosen
    evaluate(run_path, device="cpu")
    figures = Run.open(run_path).record.evaluation.clip_head
    assert figures is not None and np.isfinite(figures.video_mae_cp)


def test_a_clip_too_short_for_the_surface_motion_keeps_its_window_predictions(
    synthetic_writer, tiny_config, tiny_arch, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`predict` on a clip shorter than the motion's frames, with a head that reads the
    motion: the window vote stands and the clip head says why it made no call."""
    import visclab.models.clip_head_training as clip_head_training
    from visclab.models.clip_head import MOTION_WEIGHT

    dataset, run_path = _full_length_run(synthetic_writer, tiny_config, tiny_arch, tmp_path)
    monkeypatch.setattr(clip_head_training, "MOTION_GRID", (MOTION_WEIGHT,))
    train_clip_head(run_path, device="cpu", num_threads=1)
    assert Run.open(run_path).clip_head().motion_weight == MOTION_WEIGHT
    store = DatasetStore.open(dataset)
    motion = store.videos[0].surface_motion_percent
    whole = predict_clip(
        run_path,
        store.video_frames(0),
        source="whole.avi",
        device="cpu",
        surface_motion_percent=motion,
    )
    assert whole.clip_head_fluid_class in store.classes and whole.clip_head_skipped is None
    # A whole clip given without its motion: no call, and the reason says where it comes from.
    bare = predict_clip(run_path, store.video_frames(0), source="bare.avi", device="cpu")
    assert bare.fluid_class == whole.fluid_class and bare.clip_head_fluid_class is None
    assert "bare.avi came without the surface motion" in (bare.clip_head_skipped or "")
    short = predict_clip(run_path, store.video_frames(0)[:60], source="short.avi", device="cpu")
    assert short.fluid_class in store.classes  # the window vote
    assert short.clip_head_fluid_class is None
    assert short.clip_head_skipped is not None
    assert "short.avi" in short.clip_head_skipped and "60 frames" in short.clip_head_skipped
    assert short.to_dict()["clip_head"] == {"skipped": short.clip_head_skipped}
    table = tmp_path / "predictions.csv"
    write_table([prediction_row("short.avi", "sha", short)], store.classes, table)
    [line] = list(csv.DictReader(table.open()))
    assert line["clip_head_skipped"] == short.clip_head_skipped
    assert line["clip_head_fluid_class"] == "" and line["fluid_class"] == short.fluid_class


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.integers(4, 24),
    st.integers(8, 64),
    st.floats(0.0, 1.0),
)
def test_the_surface_motion_is_finite_or_refused_for_any_masks(
    seed: int, height: int, width: int, empty_share: float
) -> None:
    """Any 150-frame mask sequence (ragged surfaces, empty columns and frames) gives a
    finite, non-negative motion per span that a dataset entry accepts, or one
    MaskError, never another exception."""
    from visclab.masks.errors import MaskError
    from visclab.masks.surface import MOTION_FRAMES, MOTION_STARTS, surface_motion_percent
    from visclab.processing import VideoEntry

    rng = np.random.default_rng(seed)
    tops = rng.integers(0, height + 1, size=(MOTION_FRAMES, width))
    tops[rng.random((MOTION_FRAMES, width)) < empty_share] = height  # a column without fluid
    masks = (np.arange(height)[None, :, None] >= tops[:, None, :]).astype(np.uint8)
    try:
        motion = surface_motion_percent(masks)
    except MaskError:
        return
    assert len(motion) == len(MOTION_STARTS)
    assert np.isfinite(motion).all() and (np.array(motion) >= 0).all()
    entry = VideoEntry(
        id="v",
        sample="s",
        fluid_class="water",
        viscosity_cp=1.0,
        source="v.avi",
        sha256="0",
        surface_motion_percent=motion,
    )
    assert VideoEntry.from_json(entry.to_json()).surface_motion_percent == motion
