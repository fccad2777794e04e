"""The training range: fitted on train videos, its threshold set on validation videos,
stored beside its head and refused when edited; every answer carries its verdict, and a
run saved before ranges were stored still predicts, its verdict unknown."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from visclab.formats.range_verdict import NO_RANGE, RangeVerdict
from visclab.formats.session_record import LiveEstimateRecord
from visclab.models import train_clip_head
from visclab.models.batch import prediction_row, write_table
from visclab.models.checkpoint import save_tensors
from visclab.models.errors import ModelError
from visclab.models.feature_range import (
    CLIP_HEAD_RANGE_FILE,
    KIND,
    RECORD_KEY,
    WINDOW_RANGE_FILE,
    FeatureRange,
    fit_feature_range,
)
from visclab.models.prediction import Predictor
from visclab.models.run import Run
from visclab.processing import DatasetStore


def _fitted(dim: int, train: int, val: int, seed: int = 0) -> FeatureRange:
    rng = np.random.default_rng(seed)
    scales = np.linspace(0.5, 3.0, dim)
    return fit_feature_range(
        rng.normal(size=(train, dim)) * scales,
        rng.normal(size=(val, dim)) * scales,
        features="window latents",
        encoder_sha256=None,
    )


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 12), st.integers(2, 30), st.integers(1, 10), st.integers(0, 1000))
def test_a_range_survives_its_round_trip(dim: int, train: int, val: int, seed: int) -> None:
    import tempfile

    fitted = _fitted(dim, train, val, seed)
    assert np.isfinite(fitted.record.threshold) and fitted.record.threshold > 0
    probe = np.random.default_rng(seed + 1).normal(size=(5, dim)) * 4
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "range.safetensors"
        sha = fitted.save(path)
        loaded = FeatureRange.load(path, dim=dim, sha256=sha)
    assert loaded.record == fitted.record
    np.testing.assert_allclose(loaded.distances(probe), fitted.distances(probe), rtol=1e-6)


def test_far_inputs_are_out_of_range_and_validation_like_ones_in_it() -> None:
    rng = np.random.default_rng(3)
    dim = 40
    train, val, fresh = (rng.normal(size=(n, dim)) for n in (60, 30, 200))
    fitted = fit_feature_range(train, val, features="clip head", encoder_sha256=None)
    inside = [v.in_range for v in fitted.verdicts(fresh)]
    assert np.mean(inside) >= 0.9  # drawn as the validation videos were
    far = fresh[:20] + 6.0  # every feature six standard deviations off
    assert not any(v.in_range for v in fitted.verdicts(far))
    verdict = fitted.verdicts(far[:1])[0]
    assert verdict.distance is not None and verdict.distance > fitted.record.threshold
    assert verdict.text().startswith("outside the training range: distance ")
    assert verdict.column == "no"
    # The threshold is the validation videos' 99th percentile, not the train videos'.
    assert fitted.record.threshold == pytest.approx(np.quantile(fitted.distances(val), 0.99))


def _write_edited(path: Path, fitted: FeatureRange, record: str | None = None, **arrays) -> None:
    tensors = {
        name: torch.from_numpy(np.ascontiguousarray(arrays.get(name, getattr(fitted, name))))
        for name in ("mean", "scale", "precision")
    }
    save_tensors(
        path,
        tensors,
        kind=KIND,
        arch=None,
        extra={RECORD_KEY: record if record is not None else fitted.record.model_dump_json()},
    )


@pytest.mark.parametrize(
    "edit",
    [
        {"record": {"threshold": "NaN"}},
        {"record": {"threshold": -1.0}},
        {"record": {"threshold": "2.0"}},  # strict: a string is not a number
        {"record": {"dim": 5}},
        {"record": {"measure": "euclidean"}},
        {"record": {"train_videos": 1}},
        {"arrays": {"mean": np.full(4, np.nan)}},
        {"arrays": {"scale": np.zeros(4)}},
        {"arrays": {"precision": np.eye(3)}},
        {"arrays": {"precision": np.full((4, 4), np.inf)}},
    ],
)
def test_an_edited_range_is_refused_with_one_message(edit: dict, tmp_path: Path) -> None:
    fitted = _fitted(4, 12, 6)
    path = tmp_path / "range.safetensors"
    record = None
    if "record" in edit:
        data = json.loads(fitted.record.model_dump_json())
        data.update(edit["record"])
        record = json.dumps(data).replace('"NaN"', "NaN")
    _write_edited(path, fitted, record, **edit.get("arrays", {}))
    with pytest.raises(ModelError, match="training range") as caught:
        FeatureRange.load(path, dim=4, sha256=None)
    assert "\n" not in str(caught.value)


def test_a_damaged_or_changed_range_file_is_refused(tmp_path: Path) -> None:
    fitted = _fitted(3, 10, 4)
    path = tmp_path / "range.safetensors"
    sha = fitted.save(path)
    with pytest.raises(ModelError, match="features"):  # another head's width
        FeatureRange.load(path, dim=7, sha256=sha)
    with pytest.raises(ModelError, match="renamed or copied"):  # the other range's file
        FeatureRange.load(path, dim=3, sha256=sha, features="clip head")
    data = bytearray(path.read_bytes())
    data[-2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="sha256"):
        FeatureRange.load(path, dim=3, sha256=sha)
    path.write_bytes(b"not a safetensors file")
    with pytest.raises(ModelError, match="cannot be read"):
        FeatureRange.load(path, dim=3, sha256=None)


def test_a_range_needs_train_and_validation_videos() -> None:
    with pytest.raises(ModelError, match="2 train videos and 1 validation"):
        fit_feature_range(
            np.zeros((1, 3)), np.zeros((2, 3)), features="clip head", encoder_sha256=None
        )
    with pytest.raises(ModelError):
        fit_feature_range(
            np.zeros((4, 3)), np.zeros((0, 3)), features="clip head", encoder_sha256=None
        )


@pytest.fixture(scope="module")
def ranged_run(class_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The two-class run with its clip head (and so both training ranges)."""
    out = tmp_path_factory.mktemp("ranged") / "run"
    shutil.copytree(class_run, out)
    train_clip_head(out, device="cpu", num_threads=1)
    return out


def test_every_answer_carries_its_verdict_and_the_table_its_columns(
    ranged_run: Path, tmp_path: Path
) -> None:
    run = Run.open(ranged_run)
    assert run.has(WINDOW_RANGE_FILE) and run.has(CLIP_HEAD_RANGE_FILE)
    store = DatasetStore.open(run.dataset_path)
    predictor = Predictor(ranged_run, device="cpu")
    # The train videos lie where the range was fitted; an inverted clip lies far away.
    video = store.indices("train")[0]
    frames = store.video_frames(video)
    motion = store.videos[video].surface_motion_percent
    inside = predictor.predict_clip(frames, surface_motion_percent=motion)
    far = predictor.predict_clip(1 - frames, source="inverted", surface_motion_percent=motion)
    assert inside.window_range is not None and inside.window_range.in_range is True
    assert far.window_range is not None and far.window_range.in_range is False
    assert far.clip_head_fluid_class is not None  # the answer is still there...
    assert far.clip_head_range is not None and far.clip_head_range.in_range is False
    assert far.to_dict()["clip_head"]["range"]["in_range"] is False
    table = tmp_path / "classes.csv"
    write_table(
        [prediction_row("train", "0" * 64, inside), prediction_row("inverted", "0" * 64, far)],
        run.classes,
        table,
    )
    rows = list(csv.DictReader(table.open()))
    assert [r["in_range"] for r in rows] == ["yes", "no"]
    assert rows[1]["clip_head_in_range"] == "no"
    assert float(rows[1]["clip_head_ood_distance"]) > float(rows[1]["clip_head_ood_threshold"])
    assert rows[1]["clip_head_fluid_class"] == far.clip_head_fluid_class  # ...beside it


def test_the_live_estimate_says_an_answer_is_out_of_range(ranged_run: Path) -> None:
    store = DatasetStore.open(Run.open(ranged_run).dataset_path)
    frames = store.video_frames(0)
    far = Predictor(ranged_run, device="cpu").predict_clip(
        1 - frames, surface_motion_percent=store.videos[0].surface_motion_percent
    )
    fields = prediction_row("log", "", far).model_dump(
        exclude={"source", "run_sha256", "error", "frames", "scheme"}
    )
    record = LiveEstimateRecord(run=str(ranged_run), frames_skipped=0, **fields)
    record.answer, record.answer_head = far.clip_head_fluid_class, "clip head"
    assert "not a sound answer" in record.short()
    assert "outside the training range: distance" in record.short()


def test_a_run_saved_before_ranges_predicts_with_an_unknown_verdict(
    ranged_run: Path, tmp_path: Path
) -> None:
    old = tmp_path / "old"
    shutil.copytree(ranged_run, old)
    config = json.loads((old / "config.json").read_text())
    for name in (WINDOW_RANGE_FILE, CLIP_HEAD_RANGE_FILE):
        del config["files"][name]
        (old / name).unlink()
    (old / "config.json").write_text(json.dumps(config))
    store = DatasetStore.open(Run.open(old).dataset_path)
    prediction = Predictor(old, device="cpu").predict_clip(
        store.video_frames(0), surface_motion_percent=store.videos[0].surface_motion_percent
    )
    assert prediction.clip_head_fluid_class is not None
    assert prediction.window_range == RangeVerdict.unknown()
    assert prediction.clip_head_range == RangeVerdict.unknown()
    row = prediction_row("old", "0" * 64, prediction)
    assert row.in_range == NO_RANGE == "unknown (no range stored; retrain)"
    assert row.ood_distance is None and row.clip_head_in_range == NO_RANGE
    from typer.testing import CliRunner

    from visclab.cli import app

    video = _mask_video(tmp_path / "water_00_Masks.avi")
    printed = CliRunner().invoke(app, ["predict", str(old), str(video)])
    assert printed.exit_code == 0, printed.output
    assert "training range unknown (no range stored; retrain)" in " ".join(printed.output.split())


def test_an_edited_range_in_a_run_fails_predict_with_one_message(
    ranged_run: Path, tmp_path: Path
) -> None:
    edited = tmp_path / "edited"
    shutil.copytree(ranged_run, edited)
    path = edited / CLIP_HEAD_RANGE_FILE
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="sha256"):
        Predictor(edited, device="cpu")


def _mask_video(path: Path, frames: int = 40) -> Path:
    """A small binary mask video: a white band (the fluid) that sways."""
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    for index in range(frames):
        image = np.zeros((120, 160, 3), np.uint8)
        image[60 + index % 5 : 90, 20:140] = 255
        writer.write(image)
    writer.release()
    return path


def test_predict_prints_the_verdict_and_its_table_has_the_columns(
    ranged_run: Path, tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from visclab.cli import app

    video = _mask_video(tmp_path / "water_00_Masks.avi")
    printed = CliRunner().invoke(app, ["predict", str(ranged_run), str(video)])
    assert printed.exit_code == 0, printed.output
    text = " ".join(printed.output.split())
    assert "clip head: " in text and "the training range: distance " in text
    table = tmp_path / "classes.csv"
    batch = CliRunner().invoke(
        app, ["predict", str(ranged_run), str(tmp_path), "--out", str(table)]
    )
    assert batch.exit_code == 0, batch.output
    # the console is 80 columns wide: the file name is shown whole, its folder below
    assert "water_00_Masks.avi" in batch.output and "in " in batch.output
    [row] = list(csv.DictReader(table.open()))
    assert row["in_range"] in ("yes", "no") and row["clip_head_in_range"] in ("yes", "no")
    assert float(row["ood_threshold"]) > 0 and float(row["clip_head_ood_distance"]) >= 0
    if row["clip_head_in_range"] == "no":
        assert f"({row['clip_head_fluid_class']})" in batch.output  # never shown plain


def test_a_run_with_regressors_only_holds_the_window_range(glycerol_run: Path) -> None:
    """``train regressor`` fits the window range where no classifier did."""
    run = Run.open(glycerol_run)
    assert run.has(WINDOW_RANGE_FILE) and not run.has(CLIP_HEAD_RANGE_FILE)
    store = DatasetStore.open(run.dataset_path)
    prediction = Predictor(glycerol_run, device="cpu").predict_clip(store.video_frames(0))
    assert prediction.window_range is not None and prediction.window_range.in_range is not None


def test_evaluate_says_how_many_test_videos_each_range_holds(
    ranged_run: Path, tmp_path: Path
) -> None:
    from visclab.models import evaluate

    run_path = tmp_path / "run"
    shutil.copytree(ranged_run, run_path)
    report = evaluate(run_path, device="cpu").read_text()
    section = report.split("## Training range")[1].split("\n## ")[0]
    tested = len(DatasetStore.open(Run.open(run_path).dataset_path).indices("test"))
    for head in ("window heads", "clip head"):
        assert f"- {head}: **" in section and f" of {tested}** test videos within" in section
    stamp = json.loads((run_path / "config.json").read_text())["evaluation"]
    assert stamp["training_range"]["clip head"]["videos"] == tested
