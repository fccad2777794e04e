"""What both head families read: the run's checked dataset, its labels, the trained
encoder they sit on, and the window heads' training range."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from visclab.models.autoencoder_training import (
    SNAPSHOT_EPOCHS,
    load_autoencoder,
    split_digest,
    validation_rows,
)
from visclab.models.clip_head import (
    feature_rows,
)
from visclab.models.data import open_store, split_rows
from visclab.models.device import resolve_device, set_threads
from visclab.models.errors import ModelError
from visclab.models.feature_range import (
    WINDOW_RANGE_FILE,
    FeatureRange,
    fit_feature_range,
    save_range,
    window_range_features,
)
from visclab.models.latents import encode_rows
from visclab.models.run import AUTOENCODER_FILE, Run, autoencoder_file


def open_run_store(run: Run):
    """The run's dataset, checked to be the one it was trained on."""
    store = open_store(run.dataset_path)
    trained_on = run.record.dataset
    if store.config_hash != trained_on.config_hash:
        raise ModelError(
            f"dataset {run.dataset_path} now has processing config {store.config_hash}, the run "
            f"was trained on {trained_on.config_hash}: the dataset was rebuilt; "
            "retrain the run on it"
        )
    recorded = trained_on.split_digest
    if recorded is not None and recorded != split_digest(store):
        raise ModelError(
            f"dataset {run.dataset_path} was re-split after this run was trained: its test "
            "videos may have been training videos; train a new run on the new split"
        )
    return store


def class_labels(store, rows: np.ndarray, classes: list[str]) -> np.ndarray:
    per_video = {
        int(v): classes.index(store.videos[int(v)].fluid_class) for v in np.unique(rows[:, 0])
    }
    return np.array([per_video[int(v)] for v in rows[:, 0]], dtype=np.int64)


def viscosity_labels(store, rows: np.ndarray) -> np.ndarray:
    return np.array([store.videos[int(v)].viscosity_cp for v in rows[:, 0]], dtype=np.float64)


def check_heads_can_learn(store, train_rows: np.ndarray, val_rows: np.ndarray) -> None:
    """A head needs train videos, and train videos of every class it is validated on."""
    if len(train_rows) == 0:
        raise ModelError("no training windows: the dataset's train split is empty")
    names = {store.videos[int(v)].fluid_class for v in np.unique(val_rows[:, 0])}
    train_names = {store.videos[int(v)].fluid_class for v in np.unique(train_rows[:, 0])}
    if names - train_names:
        raise ModelError(
            f"validation videos of class {sorted(names - train_names)} have no train videos: "
            "re-split the dataset so every class is in the train split"
        )


def frozen_encoder(run_path: Path | str, device: str, num_threads: int | None):
    """The run, its (checked) dataset, the device and the trained encoder a head reads."""
    run = Run.open(run_path)
    store = open_run_store(run)
    set_threads(num_threads)
    torch_device = resolve_device(device)
    return run, store, torch_device, load_autoencoder(run, torch_device).encoder


def save_window_range(
    run: Run,
    train_latents: np.ndarray,
    train_rows: np.ndarray,
    val_latents: np.ndarray,
    val_rows: np.ndarray,
) -> None:
    """Fit and store the window heads' training range on the best encoder's latents of
    the train videos, its threshold on the validation videos' (the caller saves
    ``config.json``)."""
    _, train_x = window_range_features(train_latents, train_rows)
    _, val_x = window_range_features(val_latents, val_rows)
    fitted = fit_feature_range(
        train_x,
        val_x,
        features="window latents",
        encoder_sha256=run.sha256(AUTOENCODER_FILE),
    )
    save_range(run, WINDOW_RANGE_FILE, fitted)


def ensure_window_range(run: Run, store, device: torch.device) -> None:
    """The window range, fitted on the best encoder unless the run holds one fitted on it
    already (a run without an autoencoder has none: its verdicts stay unknown)."""
    if not run.has(AUTOENCODER_FILE):
        return
    if run.has(WINDOW_RANGE_FILE):
        try:
            stored = FeatureRange.load(
                run.file(WINDOW_RANGE_FILE),
                dim=2 * run.arch.latent_dim,
                sha256=run.sha256(WINDOW_RANGE_FILE),
            )
        except ModelError:  # damaged or edited: fitted again below
            stored = None
        if stored is not None and stored.record.encoder_sha256 == run.sha256(AUTOENCODER_FILE):
            return
    encoder = load_autoencoder(run, device).encoder
    train_rows = feature_rows(split_rows(store, "train", run.fold))
    val_rows = feature_rows(validation_rows(store, run.dataset_path, run.fold))
    save_window_range(
        run,
        encode_rows(encoder, store, train_rows, device),
        train_rows,
        encode_rows(encoder, store, val_rows, device),
        val_rows,
    )
    run.save()


def snapshot_epochs(run: Run) -> list[int]:
    """The epochs of the autoencoder snapshots the run kept, less the best epoch's (the
    best checkpoint holds the same weights)."""
    best_epoch = run.record.autoencoder.best_epoch
    return [
        epoch
        for epoch in SNAPSHOT_EPOCHS
        if epoch != best_epoch and run.has(autoencoder_file(epoch))
    ]
