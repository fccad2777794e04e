"""Checkpoints: identical outputs after a round trip; clear errors for damaged or foreign files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from visclab.models import ModelError, predict_clip
from visclab.models.architecture import Autoencoder
from visclab.models.autoencoder_training import load_autoencoder
from visclab.models.checkpoint import save_tensors
from visclab.models.data import open_store, windows_tensor
from visclab.models.run import Run
from visclab.models.window_heads import load_classifier, load_regressor


@pytest.fixture
def run_copy(class_run: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(class_run, copy)
    return copy


def test_round_trip_gives_identical_outputs(class_run: Path, tmp_path: Path) -> None:
    run = Run.open(class_run)
    store = open_store(run.dataset_path)
    x = windows_tensor(store, store.window_index("test")[:8], torch.device("cpu"))
    model = load_autoencoder(run)
    with torch.no_grad():
        reference = model(x)
    # Save the loaded weights into another file, load them into a fresh model: same bytes out.
    path = tmp_path / "again.safetensors"
    save_tensors(path, model.state_dict(), kind="autoencoder", arch=run.arch)
    from safetensors.torch import load_file

    fresh = Autoencoder(run.arch)
    fresh.load_state_dict(load_file(str(path)))
    with torch.no_grad():
        assert torch.equal(fresh.eval()(x), reference)
        assert torch.equal(load_autoencoder(run)(x), reference)
    clip = store.video_frames(store.indices("test")[0])
    first = predict_clip(class_run, clip, device="cpu")
    second = predict_clip(class_run, clip, device="cpu")
    assert np.array_equal(first.window_class_probs, second.window_class_probs)


def test_regressor_and_classifier_round_trip(glycerol_run: Path, class_run: Path) -> None:
    run = Run.open(glycerol_run)
    x = torch.rand(4, 1, *run.record.input_shape)
    a, _ = load_regressor(run, "unfrozen")
    b, _ = load_regressor(run, "unfrozen")
    with torch.no_grad():
        assert torch.equal(a(x), b(x))
    classifier = load_classifier(Run.open(class_run))
    latents = np.random.default_rng(0).normal(size=(5, classifier.mean.shape[0]))
    assert np.allclose(classifier.predict_proba(latents).sum(axis=1), 1.0)


def test_truncated_checkpoint_is_a_clear_error(run_copy: Path) -> None:
    path = run_copy / "autoencoder.safetensors"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ModelError, match="cannot be read as safetensors"):
        load_autoencoder(Run.open(run_copy))


def test_bad_header_is_a_clear_error(run_copy: Path) -> None:
    path = run_copy / "autoencoder.safetensors"
    data = bytearray(path.read_bytes())
    data[8:16] = b"\xff" * 8  # the JSON header starts at byte 8
    path.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="damaged"):
        load_autoencoder(Run.open(run_copy))


def test_changed_weights_fail_the_checksum(run_copy: Path) -> None:
    path = run_copy / "autoencoder.safetensors"
    data = bytearray(path.read_bytes())
    data[-3] ^= 0x40  # inside the last tensor's data: still parses
    path.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="sha256"):
        load_autoencoder(Run.open(run_copy))


def test_wrong_architecture_in_config_is_a_clear_error(run_copy: Path) -> None:
    config = json.loads((run_copy / "config.json").read_text())
    config["architecture"]["latent_dim"] = 32
    (run_copy / "config.json").write_text(json.dumps(config))
    with pytest.raises(ModelError, match="architecture"):
        load_autoencoder(Run.open(run_copy))


def test_checkpoint_of_another_architecture_is_a_clear_error(run_copy: Path) -> None:
    run = Run.open(run_copy)
    # Weights of another shape labelled with this run's architecture: shape mismatch.
    other = Autoencoder(type(run.arch)(**{**run.arch.__dict__, "latent_dim": 8}))
    sha = save_tensors(
        run.file("autoencoder.safetensors"), other.state_dict(), kind="autoencoder", arch=run.arch
    )
    run.record_file("autoencoder.safetensors", sha)
    run.save()
    with pytest.raises(ModelError, match="does not fit the model architecture"):
        load_autoencoder(Run.open(run_copy))


def test_classifier_file_in_place_of_the_autoencoder_is_refused(run_copy: Path) -> None:
    run = Run.open(run_copy)
    shutil.copy(run.file("classifier.safetensors"), run.file("autoencoder.safetensors"))
    run.record_file("autoencoder.safetensors", run.sha256("classifier.safetensors") or "")
    run.save()
    with pytest.raises(ModelError, match="expected 'autoencoder'"):
        load_autoencoder(Run.open(run_copy))


def test_not_a_run_folder(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="not a run folder"):
        Run.open(tmp_path)


def test_a_re_split_dataset_is_refused(class_run: Path, tmp_path: Path) -> None:
    from visclab.models import evaluate
    from visclab.processing import resplit

    dataset = tmp_path / "dataset"
    shutil.copytree(Run.open(class_run).dataset_path, dataset)
    run = tmp_path / "run"
    shutil.copytree(class_run, run)
    config = json.loads((run / "config.json").read_text())
    config["dataset"]["path"] = str(dataset)
    (run / "config.json").write_text(json.dumps(config))
    resplit(dataset, test_fraction=0.5, seed=7)
    with pytest.raises(ModelError, match="re-split"):
        evaluate(run, device="cpu")
