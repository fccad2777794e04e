"""predict (sim log, clips), OnlineEstimator and its streaming encoder."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from visclab.cli import app
from visclab.collection.session import SessionOptions
from visclab.models import ModelError, OnlineEstimator, predict, predict_clip
from visclab.models.architecture import ArchitectureConfig, Encoder
from visclab.models.data import open_store
from visclab.models.online import StreamingEncoder
from visclab.processing.options import BuildOptions

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory, tiny_arch_session, tiny_config_session):
    """Smoke protocol in the simulated lab → dataset → tiny autoencoder + classifier."""
    from visclab.collection import record_session
    from visclab.models import train_autoencoder, train_classifier
    from visclab.processing import build_dataset

    root = tmp_path_factory.mktemp("sim")
    session = record_session(
        PROTOCOLS / "smoke.yaml",
        SessionOptions(
            fast=True, yes=True, resolution=(320, 240), out=root / "sessions", repetitions=2
        ),
    )
    store = build_dataset(
        [session.session_dir], root / "dataset", options=BuildOptions(test_fraction=0.25)
    )
    run = root / "run"
    train_autoencoder(
        store.path,
        run,
        tiny_config_session(epochs=1, window_stride=4),
        arch=tiny_arch_session,
        show_progress=False,
    )
    train_classifier(run, window_stride=2, device="cpu", num_threads=1)
    return run, store


def test_predict_on_a_sim_log(sim_run) -> None:
    run, store = sim_run
    from visclab.processing import clip_from_log

    test_video = store.videos[store.indices("test")[0]]
    prediction = predict(run, test_video.source, device="cpu")
    assert prediction.frames == 150 and len(prediction.window_starts) == 138
    assert prediction.fluid_class in store.classes
    assert prediction.window_class_probs.shape == (138, len(store.classes))
    assert prediction.viscosity_cp is None  # no regressor in this run
    # The log is processed exactly as the dataset was: same frames, same prediction.
    assert np.array_equal(
        clip_from_log(test_video.source, store.config), store.video_frames(store.indices("test")[0])
    )
    again = predict_clip(run, store.video_frames(store.indices("test")[0]), device="cpu")
    assert np.allclose(again.window_class_probs, prediction.window_class_probs, atol=1e-6)
    result = CliRunner().invoke(
        app, ["predict", str(run), test_video.source, "--json", "--device", "cpu"]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["classification"]["fluid_class"] == prediction.fluid_class
    assert len(data["classification"]["window_classes"]) == 138


def test_predict_refuses_unknown_inputs(class_run: Path, tmp_path: Path) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    with pytest.raises(ModelError, match="unknown input type"):
        predict(class_run, bad)
    with pytest.raises(ModelError, match="expects"):
        predict_clip(class_run, np.zeros((30, 8, 8), dtype=np.uint8), device="cpu")


def test_online_estimator_matches_offline_windows(class_run: Path, glycerol_run: Path) -> None:
    for run, task in ((class_run, "class"), (glycerol_run, "viscosity")):
        store = open_store(json.loads((run / "config.json").read_text())["dataset"]["path"])
        clip = store.video_frames(store.indices("test")[0])
        offline = predict_clip(run, clip, device="cpu")
        estimator = OnlineEstimator(run, task=task)
        estimates = [estimator.push(frame) for frame in clip]
        assert all(e is None for e in estimates[: estimator.window - 1])
        live = [e for e in estimates if e is not None]
        assert len(live) == len(clip) - estimator.window + 1  # one per full window
        assert [e.window_start for e in live[:3]] == [0, 1, 2]
        n = len(offline.window_starts)
        if task == "class":
            probs = np.array([[e.class_probs[c] for c in offline.classes] for e in live[:n]])
            assert np.allclose(probs, offline.window_class_probs, atol=1e-4)
        else:
            values = np.array([e.viscosity_cp for e in live[:n]])
            assert np.allclose(values, offline.window_viscosity_cp, rtol=1e-4)
            assert live[n - 1].running_viscosity_cp == pytest.approx(offline.viscosity_cp, rel=1e-4)
        estimator.reset()
        assert estimator.push(clip[0]) is None
        with pytest.raises(ModelError, match="shape"):
            estimator.push(np.zeros((3, 3), dtype=np.uint8))


def test_no_window_spans_a_skipped_frame(class_run: Path) -> None:
    """Frame 20 of two test clips end to end skipped: the windows after it are the offline
    windows of frames 21 on, and the running vote goes on over both stretches."""
    store = open_store(json.loads((class_run / "config.json").read_text())["dataset"]["path"])
    clip = np.concatenate([store.video_frames(v) for v in store.indices("test")[:2]])
    estimator = OnlineEstimator(class_run, task="class")
    before = [e for e in (estimator.push(f) for f in clip[:20]) if e is not None]
    estimator.skip()
    after = [e for e in (estimator.push(f) for f in clip[21:]) if e is not None]
    offline = predict_clip(class_run, clip[21:], device="cpu")
    classes = offline.classes
    probs = np.array([[e.class_probs[c] for c in classes] for e in after])
    assert len(after) == len(clip) - 21 - estimator.window + 1
    assert np.allclose(probs[: len(offline.window_starts)], offline.window_class_probs, atol=1e-4)
    assert after[0].window_start == 21 and after[0].windows == len(before) + 1


@pytest.mark.parametrize("paddings", [(0, 1, 1), (1, 1, 1)])
def test_streaming_encoder_equals_the_batch_encoder(paddings) -> None:
    torch.manual_seed(0)
    arch = ArchitectureConfig(
        input_shape=(12, 20, 40),
        channels=(4, 8, 8),
        paddings=paddings,
        fc_hidden=(32,),
        latent_dim=8,
    )
    encoder = Encoder(arch)
    for module in encoder.modules():  # trained-looking BatchNorm statistics
        if isinstance(module, torch.nn.BatchNorm3d):
            module.running_mean.uniform_(-0.5, 0.5)
            module.running_var.uniform_(0.5, 2.0)
            module.bias.data.uniform_(-0.2, 0.2)
    encoder.eval()
    stream = StreamingEncoder(encoder)
    assert stream.incremental == (paddings[0] == 0)
    frames = (torch.rand(20, 20, 40) > 0.5).float()
    streamed = [stream.push(frame) for frame in frames]
    with torch.no_grad():
        for end in range(11, 20):
            expected = encoder(frames[end - 11 : end + 1][None, None])[0]
            assert torch.allclose(streamed[end], expected, atol=1e-5)


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    result = subprocess.run(
        [
            str(Path(sys.executable).parent / "visclab"),
            "train",
            "classifier",
            str(tmp_path / "nope"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 1
    assert "not a run folder" in result.stderr and "Traceback" not in result.stderr


def test_frozen_regressor_shares_the_classifiers_encoder(
    class_run: Path, tmp_path: Path, tiny_config
) -> None:
    from visclab.models import train_regressor

    run = tmp_path / "run"
    shutil.copytree(class_run, run)
    train_regressor(run, "frozen", tiny_config(epochs=1, augment=False), show_progress=False)
    store = open_store(json.loads((run / "config.json").read_text())["dataset"]["path"])
    clip = store.video_frames(store.indices("test")[0])
    offline = predict_clip(run, clip, device="cpu")
    estimator = OnlineEstimator(run, task="auto")
    assert estimator._shared and estimator.scheme == "frozen"
    live = [e for e in (estimator.push(frame) for frame in clip) if e is not None]
    n = len(offline.window_starts)
    assert np.allclose([e.viscosity_cp for e in live[:n]], offline.window_viscosity_cp, rtol=1e-4)
    assert all(e.fluid_class in offline.classes for e in live)


def test_predict_on_a_real_mask_video(class_run: Path, mask_videos_dir: Path) -> None:
    video = mask_videos_dir / "water_10_Masks.avi"
    prediction = predict(class_run, video, device="cpu")
    config = json.loads((class_run / "config.json").read_text())["dataset"]["config"]
    assert prediction.frames == config["frames"]
    assert len(prediction.window_starts) == config["frames"] - config["window"]
    assert prediction.fluid_class in ("water", "dish_soap")
