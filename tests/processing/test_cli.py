"""The processing commands: import-masks, build-dataset, dataset info / split."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from visclab.cli import app
from visclab.formats.errors import FormatError
from visclab.processing import DatasetStore, ProcessingError

runner = CliRunner()


def test_import_info_split(mask_videos_dir: Path, tmp_path: Path) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    for name in ("oil_04_Masks.avi", "water_10_Masks.avi"):
        shutil.copy(mask_videos_dir / name, inputs / name)
    out = tmp_path / "datasets" / "two"
    result = runner.invoke(
        app,
        ["import-masks", str(inputs), "--out", str(out), "--test-fraction", "0.5", "--seed", "1"],
    )
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())  # rich wraps at the terminal width
    assert "2 videos (1 train / 0 val / 1 test), 276 windows" in text

    result = runner.invoke(app, ["dataset", "info", str(out), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["videos"] == 2 and info["windows"] == 276
    assert info["window_shape"] == [1, 12, 40, 100]
    assert info["bytes"] == sum(p.stat().st_size for p in out.iterdir())
    rows = {row["id"]: row for row in info["per_video"]}
    assert rows["oil_04_Masks"]["label"] == "oil" and rows["oil_04_Masks"]["windows"] == 138
    assert sorted(row["split"] for row in rows.values()) == ["test", "train"]
    assert {row["label"]: row["videos"] for row in info["per_label"]} == {"oil": 1, "water": 1}

    result = runner.invoke(app, ["dataset", "info", str(out)])
    assert result.exit_code == 0 and "oil_04_Masks" in result.output

    frames_before = (out / "frames.npy").read_bytes()
    result = runner.invoke(
        app, ["dataset", "split", str(out), "--test-fraction", "0.5", "--seed", "2", "--folds", "2"]
    )
    assert result.exit_code == 0, result.output
    store = DatasetStore.open(out)
    assert store.manifest.split.model_dump() == {
        "test_fraction": 0.5,
        "val_fraction": 0.15,
        "seed": 2,
        "folds": 2,
        "stratified_by": "fluid_class",
    }
    assert sorted(v.fold for v in store.videos) == [0, 1]
    assert (out / "frames.npy").read_bytes() == frames_before  # no rebuild

    result = runner.invoke(app, ["import-masks", str(inputs), "--out", str(out)])
    assert isinstance(result.exception, ProcessingError)
    assert "--force" in str(result.exception)


def test_build_dataset_command_with_config(tmp_path: Path) -> None:
    config = tmp_path / "processing.yaml"
    config.write_text("frames: 100\nwindw: 12\n")  # a typo
    result = runner.invoke(
        app, ["build-dataset", str(tmp_path), "--out", str(tmp_path / "d"), "--config", str(config)]
    )
    assert isinstance(result.exception, FormatError)
    assert "windw" in str(result.exception) and str(config) in str(result.exception)


def test_user_errors_are_one_line_and_exit_1(tmp_path: Path) -> None:
    visclab = Path(sys.executable).with_name("visclab")
    missing = tmp_path / "nowhere"
    proc = subprocess.run(
        [str(visclab), "build-dataset", str(missing), "--out", str(tmp_path / "d")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "does not exist" in lines[0] and "Traceback" not in proc.stderr
    proc = subprocess.run(
        [str(visclab), "dataset", "info", "no-such-dataset"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1 and "no dataset 'no-such-dataset'" in proc.stderr


def _small_dataset(out: Path) -> Path:
    from visclab.models.synthetic import write_synthetic_dataset

    levels = {"water": ("water", 1.0), "oil": ("oil", 50.0)}
    return write_synthetic_dataset(out, levels, 3, frames=20, height=8, width=16).path


@pytest.mark.parametrize("seed", ["-1", "4294967296", "99999999999999999999999"])
def test_seeds_outside_the_shared_bound_are_a_usage_error(tmp_path: Path, seed: str) -> None:
    dataset = _small_dataset(tmp_path / "ds")
    manifest = (dataset / "manifest.json").read_bytes()
    log = tmp_path / "a.mcap"
    log.write_bytes(b"never read")
    for command in (
        ["dataset", "split", str(dataset), "--seed", seed],
        ["build-dataset", str(log), "--out", str(tmp_path / "d"), "--seed", seed],
        ["import-masks", str(log), "--out", str(tmp_path / "d"), "--seed", seed],
    ):
        result = runner.invoke(app, command)
        assert result.exit_code == 2, (command, result.output)
        assert "--seed" in result.output and "Traceback" not in result.output
    assert (dataset / "manifest.json").read_bytes() == manifest
    assert not (tmp_path / "d").exists()
    result = runner.invoke(app, ["dataset", "split", str(dataset), "--seed", "4294967295"])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize(("field", "value"), [("height", 100_000), ("width", 10_000_000)])
def test_frame_sides_above_1024_px_are_refused_before_any_input(
    tmp_path: Path, field: str, value: int
) -> None:
    from visclab.processing import ProcessingConfig

    config = tmp_path / "processing.yaml"
    config.write_text(f"{field}: {value}\n")
    log = tmp_path / "a.mcap"
    log.write_bytes(b"never read")
    result = runner.invoke(
        app, ["build-dataset", str(log), "--out", str(tmp_path / "d"), "--config", str(config)]
    )
    assert isinstance(result.exception, FormatError), result.output
    message = str(result.exception)
    assert field in message and "1024" in message and "processing logs" not in result.output
    assert not (tmp_path / "d").exists()
    assert ProcessingConfig(height=1024, width=1024).height == 1024


def test_fractions_that_leave_nothing_to_train_on_are_refused_before_any_log(
    tmp_path: Path,
) -> None:
    """Issue 38 item 9: ``--test-fraction 0.6 --val-fraction 0.5`` was refused only after
    every log was processed."""
    log = tmp_path / "a.mcap"
    log.write_bytes(b"never read: the fractions are checked first")
    result = runner.invoke(
        app,
        ["build-dataset", str(log), "--out", str(tmp_path / "ds"), "--test-fraction", "0.6",
         "--val-fraction", "0.5"],
    )  # fmt: skip
    assert isinstance(result.exception, ProcessingError), result.output
    assert "validation fraction 0.5" in str(result.exception)
    assert "processing" not in result.output
