"""Model selection on validation only, windows drawn per video, early stopping, named
architectures."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from visclab.models import train_autoencoder
from visclab.models.architecture import (
    ARCHITECTURES,
    Autoencoder,
    multiply_accumulates,
    named_architecture,
)
from visclab.models.errors import ModelError
from visclab.models.run import Run
from visclab.models.training import epoch_rows
from visclab.processing import DatasetStore
from visclab.processing.store import resplit


def test_epoch_rows_draw_k_distinct_windows_of_every_video() -> None:
    rows = np.array([(v, s) for v in (0, 3, 7) for s in range(10)] + [(9, 0), (9, 1)])
    rng = np.random.default_rng(0)
    drawn = epoch_rows(rows, 4, rng)
    videos, counts = np.unique(drawn[:, 0], return_counts=True)
    assert videos.tolist() == [0, 3, 7, 9] and counts.tolist() == [4, 4, 4, 2]
    assert len({tuple(r) for r in drawn.tolist()}) == len(drawn)  # without replacement
    again = epoch_rows(rows, 4, np.random.default_rng(1))
    assert {tuple(r) for r in again.tolist()} != {tuple(r) for r in drawn.tolist()}
    assert len(epoch_rows(rows, None, rng)) == len(rows)


def test_selection_uses_validation_videos_and_never_the_test_ones(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    store = DatasetStore.open(class_dataset)
    val, test = set(store.indices("val")), set(store.indices("test"))
    assert val and test and not val & test
    out = tmp_path / "run"
    train_autoencoder(
        class_dataset, out, tiny_config(epochs=2), arch=tiny_arch, show_progress=False
    )
    record = Run.open(out).record
    assert record.dataset.val_videos == len(val)
    assert record.dataset.test_videos == len(test)


def test_a_dataset_without_validation_videos_is_refused_with_the_fix(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    import shutil

    dataset = tmp_path / "data"
    shutil.copytree(class_dataset, dataset)
    resplit(dataset, test_fraction=0.25, seed=0, val_fraction=0.0)
    with pytest.raises(ModelError, match=r"no validation videos.*--val-fraction"):
        train_autoencoder(
            dataset, tmp_path / "run", tiny_config(), arch=tiny_arch, show_progress=False
        )


def test_patience_stops_when_validation_stops_improving(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    out = tmp_path / "run"
    # A learning rate this small barely moves the model: validation stops improving soon.
    train_autoencoder(
        class_dataset,
        out,
        tiny_config(epochs=200, lr=1e-9, patience_epochs=2, windows_per_video=2),
        arch=tiny_arch,
        show_progress=False,
    )
    autoencoder = Run.open(out).record.autoencoder
    assert autoencoder.stopped_by == "early stopping"
    assert autoencoder.epochs_done - autoencoder.best_epoch == 2
    with (out / "metrics-autoencoder.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == autoencoder.epochs_done < 200
    videos = len(DatasetStore.open(class_dataset).indices("train"))
    assert {int(r["train_windows"]) for r in rows} == {2 * videos}


def test_named_architectures() -> None:
    assert named_architecture("paper") == ARCHITECTURES["paper"]
    compact = named_architecture("compact")
    paper_macs = multiply_accumulates(ARCHITECTURES["paper"])
    compact_macs = multiply_accumulates(compact)
    assert paper_macs["encoder"] == 135_872_512  # 1 × 12 × 40 × 100 → 64 × 1 × 4 × 12
    assert compact_macs["autoencoder"] < 0.4 * paper_macs["autoencoder"]
    assert compact.feature_shape[1:] == ARCHITECTURES["paper"].feature_shape[1:]
    model = Autoencoder(compact)
    import torch

    x = torch.zeros(2, 1, 12, 40, 100)
    assert model(x).shape == x.shape
    with pytest.raises(ModelError, match=r"unknown architecture 'huge'.*paper, compact"):
        named_architecture("huge")
