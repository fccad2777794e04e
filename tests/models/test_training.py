"""Autoencoder and head training on tiny synthetic datasets (the real dataset store)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from visclab.models import ModelError, train_autoencoder, train_regressor
from visclab.models.autoencoder_training import load_autoencoder
from visclab.models.data import open_store
from visclab.models.run import Run
from visclab.models.window_heads import load_classifier, load_regressor


def _metrics(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_reconstruction_loss_falls_in_a_few_epochs(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    run = train_autoencoder(
        class_dataset,
        tmp_path / "run",
        tiny_config(epochs=4, augment=False),
        arch=tiny_arch,
        show_progress=False,
    )
    rows = _metrics(run / "metrics-autoencoder.csv")
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4]
    train = [float(r["train_loss"]) for r in rows]
    val = [float(r["val_loss"]) for r in rows]
    assert train[-1] < 0.7 * train[0]
    assert min(val) < 0.8 * val[0]
    config = json.loads((run / "config.json").read_text())
    assert config["input_shape"] == [12, 16, 32]
    assert config["autoencoder"]["best_val_mse"] == pytest.approx(min(val), rel=1e-4)
    assert config["dataset"]["config_hash"] == open_store(class_dataset).config_hash


def test_resume_continues_where_training_stopped(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    out = tmp_path / "run"
    train_autoencoder(
        class_dataset, out, tiny_config(epochs=2), arch=tiny_arch, show_progress=False
    )
    with pytest.raises(ModelError, match="--resume"):
        train_autoencoder(
            class_dataset, out, tiny_config(epochs=2), arch=tiny_arch, show_progress=False
        )
    train_autoencoder(class_dataset, out, tiny_config(epochs=3), resume=True, show_progress=False)
    rows = _metrics(out / "metrics-autoencoder.csv")
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert Run.open(out).record.autoencoder.epochs_done == 3


def test_time_budget_stops_early_and_keeps_the_best(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    out = tmp_path / "run"
    train_autoencoder(
        class_dataset,
        out,
        tiny_config(epochs=500, time_budget_s=3.0),
        arch=tiny_arch,
        show_progress=False,
    )
    record = Run.open(out).record.autoencoder
    assert record.stopped_by == "time budget"
    assert 1 <= record.epochs_done < 500
    assert (out / "autoencoder.safetensors").is_file()
    # Stops before a step + validation would overrun (tiny steps: well under a second).
    assert float(_metrics(out / "metrics-autoencoder.csv")[-1]["elapsed_s"]) <= 3.0 + 1.0


def test_window_caps_limit_an_epoch(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    out = tmp_path / "run"
    train_autoencoder(
        class_dataset,
        out,
        tiny_config(epochs=1, window_stride=2, max_windows_per_epoch=20),
        arch=tiny_arch,
        show_progress=False,
    )
    assert int(_metrics(out / "metrics-autoencoder.csv")[0]["train_windows"]) == 20


def test_classifier_separates_two_clearly_different_fluids(class_run: Path) -> None:
    run = Run.open(class_run)
    metrics = run.record.classifier.metrics
    assert set(metrics) == {"train", "val"}  # the test videos are left to `evaluate`
    assert metrics["val"]["window_accuracy"] >= 0.9
    assert metrics["val"]["video_accuracy"] == 1.0
    assert metrics["val"]["videos"] == len(open_store(run.dataset_path).indices("val"))
    record = run.record.classifier
    assert record.selected_on == "val" and record.c in [r["c"] for r in record.c_search]
    assert load_classifier(run).classes == ["dish_soap", "water"]


def test_all_three_regression_schemes_run_end_to_end(glycerol_run: Path) -> None:
    run = Run.open(glycerol_run)
    assert run.regressor_schemes() == ["frozen", "unfrozen", "unpretrained"]
    autoencoder = load_autoencoder(run)
    for scheme in ("frozen", "unfrozen", "unpretrained"):
        record = run.record.regressors[scheme]
        assert record.epochs_done == 3 and np.isfinite(record.best_val_mae_cp)
        assert len(_metrics(glycerol_run / f"metrics-regressor-{scheme}.csv")) == 3
        model, norm = load_regressor(run, scheme)
        assert norm.space == "log_cp"
        same = [
            torch.equal(a, b)
            for a, b in zip(
                model.encoder.state_dict().values(),
                autoencoder.encoder.state_dict().values(),
                strict=True,
            )
        ]
        if scheme == "frozen":
            assert all(same)  # weights and BatchNorm statistics untouched
        else:
            assert not all(same)


def test_regressor_needs_a_known_scheme(glycerol_run: Path, tiny_config) -> None:
    with pytest.raises(ModelError, match="unknown regression scheme"):
        train_regressor(glycerol_run, "thawed", tiny_config(), show_progress=False)


def test_bf16_autocast_trains(class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config) -> None:
    out = train_autoencoder(
        class_dataset,
        tmp_path / "run",
        tiny_config(epochs=1, amp=True),
        arch=tiny_arch,
        show_progress=False,
    )
    assert np.isfinite(Run.open(out).record.autoencoder.best_val_mse)


def test_channels_last_trains_the_same_model_and_saves_plain_weights(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    """channels_last_3d is a memory layout: the same seed gives the same losses (to float
    rounding), the saved weights load into a plain model, and batch inference (which
    always runs channels_last) gives the latents a plain model gives."""
    from visclab.models.data import split_rows
    from visclab.models.latents import encode_and_reconstruct, encode_rows

    runs = {}
    for channels_last in (False, True):
        runs[channels_last] = train_autoencoder(
            class_dataset,
            tmp_path / f"run-{channels_last}",
            tiny_config(epochs=2, channels_last=channels_last),
            arch=tiny_arch,
            show_progress=False,
        )
    plain, last = (Run.open(runs[flag]).record.autoencoder for flag in (False, True))
    assert last.training.channels_last is True
    assert last.best_val_mse == pytest.approx(plain.best_val_mse, rel=1e-3)
    model = load_autoencoder(Run.open(runs[True]))
    assert all(p.is_contiguous() for p in model.state_dict().values())
    store = open_store(class_dataset)
    rows = split_rows(store, "test", None, 4)
    x = torch.from_numpy(store.window_batch(rows[:, 0], rows[:, 1])).float().unsqueeze(1)
    with torch.no_grad():
        expected = model.eval().encoder(x).numpy()
    assert np.allclose(
        encode_rows(model.encoder, store, rows, torch.device("cpu")), expected, atol=1e-4
    )
    every = 3
    latents, mse = encode_and_reconstruct(model, store, rows, torch.device("cpu"), 4, every)
    assert np.allclose(latents, expected, atol=1e-4)
    sampled = torch.cat([x[start : start + 4][::every] for start in range(0, len(x), 4)])
    with torch.no_grad():
        wanted = torch.mean((model.decoder(model.encoder(sampled)) - sampled) ** 2).item()
    assert mse == pytest.approx(wanted, rel=1e-4)


def test_store_batches_equal_the_window_dataset(class_dataset: Path) -> None:
    from visclab.models.data import split_rows, windows_tensor
    from visclab.processing import WindowDataset

    store = open_store(class_dataset)
    dataset = WindowDataset(store, "train")
    rows = split_rows(store, "train")
    assert len(rows) == len(dataset)
    picked = np.array([0, 5, len(rows) - 1])
    batch = windows_tensor(store, rows[picked], torch.device("cpu"))
    for k, item in enumerate(picked):
        window, _, video = dataset[int(item)]
        assert video == rows[item, 0]
        assert torch.equal(batch[k], window)


def test_resume_after_an_interruption_before_the_first_epoch(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config
) -> None:
    out = tmp_path / "run"
    train_autoencoder(
        class_dataset, out, tiny_config(epochs=1), arch=tiny_arch, show_progress=False
    )
    for name in ("train-state-autoencoder.json", "autoencoder.safetensors"):
        (out / name).unlink()  # as if killed during epoch 1
    train_autoencoder(class_dataset, out, resume=True, show_progress=False)
    assert Run.open(out).record.autoencoder.epochs_done == 1
    assert (out / "autoencoder.safetensors").is_file()
    assert [r["epoch"] for r in _metrics(out / "metrics-autoencoder.csv")] == ["1"]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(str(path))


def test_a_resumed_regressor_ends_exactly_where_an_uninterrupted_one_does(
    glycerol_run: Path, tmp_path: Path, tiny_config
) -> None:
    import shutil

    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    for run in (straight, resumed):
        shutil.copytree(glycerol_run, run)
    config = tiny_config(epochs=3, augment=False)
    train_regressor(straight, "unfrozen", config, force=True, show_progress=False)
    train_regressor(
        resumed, "unfrozen", tiny_config(epochs=2, augment=False), force=True, show_progress=False
    )  # as if stopped after epoch 2
    train_regressor(resumed, "unfrozen", config, resume=True, show_progress=False)
    assert [r["epoch"] for r in _metrics(resumed / "metrics-regressor-unfrozen.csv")] == [
        "1",
        "2",
        "3",
    ]
    a = _weights(straight / "regressor-unfrozen-last.safetensors")
    b = _weights(resumed / "regressor-unfrozen-last.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    record = Run.open(resumed).record.regressors["unfrozen"]
    expected = Run.open(straight).record.regressors["unfrozen"]
    assert record == expected.model_copy(update={"train_s": record.train_s})


def test_regressor_training_refuses_to_overwrite_or_resume_nothing(
    glycerol_run: Path, class_run: Path, tmp_path: Path, tiny_config
) -> None:
    import shutil

    with pytest.raises(ModelError, match=r"already has a frozen regressor.*--resume.*--force"):
        train_regressor(glycerol_run, "frozen", tiny_config(), show_progress=False)
    bare = tmp_path / "bare"
    shutil.copytree(class_run, bare)  # autoencoder and classifier, no regressor
    with pytest.raises(ModelError, match="no unfrozen regressor training to resume"):
        train_regressor(bare, "unfrozen", resume=True, show_progress=False)
    retrained = tmp_path / "retrained"
    shutil.copytree(glycerol_run, retrained)
    run = Run.open(retrained)
    run.record.regressors["frozen"].autoencoder_sha256 = "0" * 64  # started on another AE
    run.save()
    with pytest.raises(ModelError, match=r"autoencoder .* was retrained.*--force"):
        train_regressor(retrained, "frozen", resume=True, show_progress=False)
