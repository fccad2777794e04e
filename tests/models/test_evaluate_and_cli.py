"""evaluate (report.md + plots) and the train / evaluate commands."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from visclab.cli import app
from visclab.models import evaluate
from visclab.models.head_training import missed_in_wrong_videos
from visclab.models.run import Run


def _flat(text: str) -> str:
    return " ".join(text.split())


def _png_ok(path: Path) -> bool:
    image = cv2.imread(str(path))
    return image is not None and image.shape[0] > 100 and image.shape[1] > 100 and image.std() > 5


def test_evaluate_classification_run(class_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(class_run, run)
    report = evaluate(run, device="cpu", num_threads=1)
    text = report.read_text()
    for name in ("confusion", "pca", "reconstructions", "training"):
        assert _png_ok(run / "plots" / f"{name}.png"), name
        assert f"plots/{name}.png" in text
    summary = Run.open(run).record.evaluation
    accuracy = summary.classification.window_accuracy
    assert f"{accuracy:.1%}" in text
    assert sum(map(sum, summary.classification.confusion)) == summary.test_windows
    missed = round((1 - accuracy) * summary.test_windows)
    assert 0 <= summary.classification.missed_windows_in_wrong_videos <= missed
    assert summary.classification.wrong_videos <= summary.test_videos
    assert "Regression" not in text


def test_misses_are_counted_in_the_videos_whose_vote_is_wrong() -> None:
    # video 0: 3 of 4 windows wrong (vote wrong); video 1: 1 of 4 wrong (vote right).
    rows = np.array([(0, s) for s in range(4)] + [(1, s) for s in range(4)])
    true = np.array([0] * 4 + [1] * 4)
    predicted = np.array([1, 1, 1, 0, 1, 1, 0, 1])
    assert missed_in_wrong_videos(rows, predicted, true, 2) == (3, 1)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 2), st.integers(0, 2)), min_size=1))
def test_misses_in_wrong_videos_never_exceed_the_misses(windows) -> None:
    videos = np.array([v for v, _, _ in windows])
    true_of = {v: t for v, t, _ in windows}  # one class per video
    true = np.array([true_of[v] for v in videos])
    predicted = np.array([p for _, _, p in windows])
    rows = np.stack([videos, np.arange(len(videos))], axis=1)
    in_wrong, wrong = missed_in_wrong_videos(rows, predicted, true, 3)
    assert 0 <= in_wrong <= int((predicted != true).sum())
    assert 0 <= wrong <= len(set(videos.tolist()))
    assert (in_wrong == 0) == (wrong == 0)


def test_evaluate_regression_run_has_the_papers_table(glycerol_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(glycerol_run, run)
    text = evaluate(run, device="cpu", num_threads=1).read_text()
    assert (
        "| Level | Label (cP) | frozen (mean ± std) | unfrozen (mean ± std) | "
        "unpretrained (mean ± std) |" in text
    )
    for sample, label in (
        ("glycerol_0", "1.01"),
        ("glycerol_50", "6.05"),
        ("glycerol_90", "234.60"),
    ):
        assert f"| {sample} | {label} |" in text
    assert "MAE, videos (cP)" in text and "Median relative error" in text
    assert _png_ok(run / "plots" / "viscosity.png")
    regression = Run.open(run).record.evaluation.regression
    assert set(regression) == {"frozen", "unfrozen", "unpretrained"}


def test_train_commands_end_to_end(class_dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "cli-run"
    common = ["--batch-size", "16", "--threads", "1", "--device", "cpu", "--quiet"]
    result = runner.invoke(
        app,
        [
            "train",
            "autoencoder",
            str(class_dataset),
            "--out",
            str(out),
            "--epochs",
            "1",
            "--latent-dim",
            "16",
            "--window-stride",
            "3",
            *common,
        ],
    )
    assert result.exit_code == 0, result.output
    assert "best validation MSE" in _flat(result.output)
    result = runner.invoke(
        app,
        [
            "train",
            "autoencoder",
            str(class_dataset),
            "--out",
            str(out),
            "--epochs",
            "2",
            "--resume",
            *common,
        ],
    )
    assert result.exit_code == 0, result.output
    assert json.loads((out / "config.json").read_text())["autoencoder"]["epochs_done"] == 2
    result = runner.invoke(app, ["train", "classifier", str(out), "--threads", "1"])
    assert result.exit_code == 0, result.output
    assert "video acc." in _flat(result.output)
    result = runner.invoke(
        app,
        [
            "train",
            "regressor",
            str(out),
            "--scheme",
            "frozen",
            "--epochs",
            "2",
            "--log-target",
            *common,
        ],
    )
    assert result.exit_code == 0, result.output
    assert "best validation MAE" in _flat(result.output)
    result = runner.invoke(app, ["evaluate", str(out), "--threads", "1", "--window-stride", "2"])
    assert result.exit_code == 0, result.output
    assert (out / "report.md").is_file()


def test_predict_refuses_an_unknown_table_before_any_work(class_run: Path, tmp_path: Path) -> None:
    missing = tmp_path / "no-such-log.mcap"  # would fail later; the --out check comes first
    result = CliRunner().invoke(
        app, ["predict", str(class_run), str(missing), "--out", str(tmp_path / "out.txt")]
    )
    assert result.exit_code != 0
    assert "give a .csv or .parquet file" in str(result.exception)
    assert not (tmp_path / "out.txt").exists()
