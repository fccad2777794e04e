"""evaluate (report.md + plots) and the train / evaluate commands."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from visclab.cli import app
from visclab.cli_bounds import SEED_MAX, THREADS_MAX
from visclab.models import evaluate
from visclab.models.run import Run
from visclab.models.window_heads import missed_in_wrong_videos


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
    assert "- inference threads: 1 (as given)" in text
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


def test_evaluate_without_threads_runs_with_the_faster_it_measured(
    class_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os
    import re

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    run = tmp_path / "run"
    shutil.copytree(class_run, run)
    previous = torch.get_num_threads()
    try:
        text = evaluate(run, device="cpu", window_stride=8).read_text()
        (line,) = [x for x in text.splitlines() if x.startswith("- inference threads: ")]
        if (os.cpu_count() or 1) == 1:
            assert line == f"- inference threads: {torch.get_num_threads()} (one core)"
            return
        found = re.match(
            r"- inference threads: (\d+) threads? \((\d+) windows/s; (\d+) threads? (\d+)\)",
            line,
        )
        assert found is not None, line
        chosen, chosen_rate, other, other_rate = map(int, found.groups())
        assert chosen == torch.get_num_threads() and {chosen, other} == {1, os.cpu_count()}
        assert chosen_rate >= other_rate
        monkeypatch.setenv("OMP_NUM_THREADS", "1")  # the user's own setting is kept
        torch.set_num_threads(1)
        text = evaluate(run, device="cpu", window_stride=8).read_text()
        assert "- inference threads: 1 (as OMP_NUM_THREADS sets)" in text
        monkeypatch.setenv("OMP_NUM_THREADS", "abc")  # torch ignores it, so it is measured
        text = evaluate(run, device="cpu", window_stride=8).read_text()
        assert "measured before the test windows were read" in text
    finally:
        torch.set_num_threads(previous)


def test_the_thread_probe_times_every_option_and_keeps_the_fastest(tiny_arch) -> None:
    from visclab.models.architecture import Autoencoder
    from visclab.models.latents import ThreadChoice, fastest_inference_threads

    previous = torch.get_num_threads()
    try:
        model = Autoencoder(tiny_arch)
        choice = fastest_inference_threads(model.encoder, (12, 40, 100), [1, 2])
        assert set(choice.windows_per_s) == {1, 2} and min(choice.windows_per_s.values()) > 0
        assert choice.threads == max(choice.windows_per_s, key=choice.windows_per_s.get)
        assert torch.get_num_threads() == choice.threads
        assert model.encoder.training is False  # put in eval, as batch inference does
    finally:
        torch.set_num_threads(previous)
    text = ThreadChoice(1, {1: 312.4, 2: 190.0}).text()
    assert text == "1 thread (312 windows/s; 2 threads 190)"
    assert ThreadChoice(2, {2: 50.0}).text() == "2 threads (50 windows/s)"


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


# -- option bounds: refused as a usage error before any work -----------------------------

_TRAIN_AE = ["train", "autoencoder", "DATASET", "--out", "OUT"]
OUT_OF_BOUNDS = [
    [*_TRAIN_AE, "--seed", "-1"],
    [*_TRAIN_AE, "--seed", str(SEED_MAX + 1)],
    [*_TRAIN_AE, "--fold", "-1"],
    [*_TRAIN_AE, "--threads", "100000"],
    [*_TRAIN_AE, "--weight-decay", "inf"],
    [*_TRAIN_AE, "--lr", "inf"],
    [*_TRAIN_AE, "--lr", "0"],
    [*_TRAIN_AE, "--latent-dim", "100000000"],  # issue 38 item 7: an allocation error
    ["train", "regressor", "RUN", "--seed", "-1"],
    ["train", "regressor", "RUN", "--weight-decay", "inf"],
    ["train", "regressor", "RUN", "--threads", str(THREADS_MAX + 1)],
    ["train", "classifier", "RUN", "--threads", "100000"],
    ["train", "clip-head", "RUN", "--threads", "100000"],
    ["evaluate", "RUN", "--threads", "100000"],
]


@pytest.mark.parametrize(
    "args", OUT_OF_BOUNDS, ids=[" ".join(a[:2] + a[-2:]) for a in OUT_OF_BOUNDS]
)
def test_out_of_bounds_options_are_usage_errors(
    args: list[str], class_dataset: Path, class_run: Path, tmp_path: Path
) -> None:
    copy = tmp_path / "run"
    shutil.copytree(class_run, copy)
    before = sorted(p.name for p in copy.rglob("*"))
    names = {"DATASET": str(class_dataset), "OUT": str(tmp_path / "new"), "RUN": str(copy)}
    result = CliRunner().invoke(app, [names.get(a, a) for a in args])
    assert result.exit_code == 2, result.output  # click's usage error, no traceback
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in copy.rglob("*")) == before


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(-(2**70), 2**70),
    threads=st.none() | st.integers(-5, 10 * THREADS_MAX),
    weight_decay=st.floats(allow_nan=True, allow_infinity=True),
    lr=st.none() | st.floats(allow_nan=True, allow_infinity=True),
)
def test_train_config_takes_only_values_training_can_use(seed, threads, weight_decay, lr) -> None:
    import math

    from visclab.models import ModelError
    from visclab.models.training import TrainConfig

    usable = (
        0 <= seed <= SEED_MAX
        and (threads is None or 1 <= threads <= THREADS_MAX)
        and math.isfinite(weight_decay)
        and weight_decay >= 0
        and (lr is None or (math.isfinite(lr) and lr > 0))
    )
    values = {"seed": seed, "num_threads": threads, "weight_decay": weight_decay, "lr": lr}
    if usable:
        assert TrainConfig(**values).seed == seed
    else:
        with pytest.raises(ModelError, match="training config"):
            TrainConfig(**values)


def test_threads_beyond_the_bound_are_one_message() -> None:
    from visclab.models import ModelError
    from visclab.models.device import set_threads

    with pytest.raises(ModelError, match="--threads"):
        set_threads(THREADS_MAX + 1)


def test_predict_refuses_an_unknown_scheme_with_the_known_ones(class_run: Path, tmp_path: Path):
    from visclab.models import ModelError
    from visclab.models.inference import load_heads

    for sources in (["nothing.mcap"], [str(tmp_path)]):
        result = CliRunner().invoke(app, ["predict", str(class_run), *sources, "--scheme", "bogus"])
        assert isinstance(result.exception, ModelError)
        message = str(result.exception)
        assert "unknown regression scheme 'bogus'" in message
        assert "frozen, unfrozen, unpretrained" in message and "--scheme bogus" not in message
    with pytest.raises(ModelError, match="unknown regression scheme"):
        load_heads(class_run, scheme="bogus")


# -- evaluate on a full disk --------------------------------------------------------------


def _size_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def test_evaluate_on_a_full_disk_is_one_message_and_leaves_no_half_plot(
    class_run: Path, small_disk, fill_disk
) -> None:
    from visclab.models import ModelError

    disk = small_disk(_size_bytes(class_run) + (4 << 20))
    run = disk / "run"
    shutil.copytree(class_run, run)
    (run / "plots").mkdir()
    (run / "plots" / "pca.png").write_bytes(b"an older plot")
    fill_disk(disk)
    with pytest.raises(ModelError, match="disk full") as caught:
        evaluate(run, device="cpu", num_threads=1, window_stride=4)
    assert "reconstructions.png" in str(caught.value)
    assert sorted(p.name for p in (run / "plots").iterdir()) == ["pca.png"]
    assert (run / "plots" / "pca.png").read_bytes() == b"an older plot"
    assert not (run / "report.md").exists()


def test_predict_never_writes_over_an_existing_table_without_force(
    class_run: Path, tmp_path: Path
) -> None:
    """Issue 38 item 4: ``predict --out existing.csv`` replaced the user's file unasked."""
    table = tmp_path / "mine.csv"
    table.write_text("the user's own table\n")
    missing = tmp_path / "no-such-log.mcap"
    result = CliRunner().invoke(app, ["predict", str(class_run), str(missing), "--out", str(table)])
    assert result.exit_code != 0
    assert f"{table} already exists; pass --force" in str(result.exception)
    assert table.read_text() == "the user's own table\n"
    forced = CliRunner().invoke(
        app, ["predict", str(class_run), str(missing), "--out", str(table), "--force"]
    )
    assert "already exists" not in str(forced.exception)  # past the check: the input is missing
