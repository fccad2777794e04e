"""``visclab compare``: evaluated fold runs side by side, mean ± std, stale runs refused."""

from __future__ import annotations

import json
import shutil
import statistics
from pathlib import Path

import pytest
from typer.testing import CliRunner

from visclab.cli import app
from visclab.models import ModelError, evaluate, train_autoencoder, train_classifier
from visclab.models.comparison import compare_runs
from visclab.models.run import Run
from visclab.processing.store import resplit


@pytest.fixture(scope="module")
def fold_runs(
    class_dataset: Path,
    tmp_path_factory: pytest.TempPathFactory,
    tiny_arch_session,
    tiny_config_session,
) -> list[Path]:
    """The two-class dataset split into 2 folds, one evaluated run per fold."""
    root = tmp_path_factory.mktemp("cv")
    dataset = root / "data"
    shutil.copytree(class_dataset, dataset)
    resplit(dataset, test_fraction=0.25, seed=3, folds=2)
    runs = []
    for fold in (0, 1):
        out = root / f"fold{fold}"
        train_autoencoder(
            dataset,
            out,
            tiny_config_session(epochs=2, fold=fold),
            arch=tiny_arch_session,
            show_progress=False,
        )
        train_classifier(out, device="cpu", num_threads=1)
        evaluate(out, device="cpu", num_threads=1, window_stride=2)
        runs.append(out)
    return runs


def test_compare_tabulates_each_fold_and_their_mean_and_sample_std(
    fold_runs: list[Path], tmp_path: Path
) -> None:
    stored = [Run.open(run).record.evaluation.classification for run in fold_runs]
    accuracies = [s.window_accuracy for s in stored]
    result = CliRunner().invoke(
        app, ["compare", *map(str, fold_runs), "--out", str(tmp_path / "cv.md"), "--json"]
    )
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output)
    assert [r["fold"] for r in figures["runs"]] == [0, 1]
    assert [r["window_accuracy"] for r in figures["runs"]] == accuracies
    mean, std = figures["mean_std"]["window acc."]
    assert mean == pytest.approx(statistics.mean(accuracies))
    assert std == pytest.approx(statistics.stdev(accuracies))
    assert figures["runs"][0]["window_mae_cp"] == {}  # no regressor in these runs
    assert sum(r["test_videos"] for r in figures["runs"]) == 12  # each video tested once
    table = (tmp_path / "cv.md").read_text()
    assert "| fold0 | 0 |" in table and "| fold1 | 1 |" in table
    assert f"{statistics.mean(accuracies):.1%}" in table
    assert "MAE" not in table.split("\n\n")[1]  # no regression columns without regressors


def test_compare_refuses_runs_not_evaluated_or_trained_since(
    fold_runs: list[Path], tmp_path: Path
) -> None:
    with pytest.raises(ModelError, match="no runs to compare"):
        compare_runs([])
    stale = tmp_path / "stale"
    shutil.copytree(fold_runs[0], stale)
    train_classifier(stale, c=0.01, device="cpu", num_threads=1)  # new weights, old figures
    with pytest.raises(ModelError, match=r"trained further after it was evaluated.*evaluate"):
        compare_runs([fold_runs[1], stale])
    fresh = tmp_path / "fresh"
    shutil.copytree(fold_runs[0], fresh)
    config = Run.open(fresh)
    config.record.evaluation = None
    config.save()
    with pytest.raises(ModelError, match=r"has not been evaluated: run `visclab evaluate"):
        compare_runs([fresh])
    with pytest.raises(ModelError, match="not a run folder"):
        compare_runs([tmp_path])


def test_compare_rehashes_the_weight_files(fold_runs: list[Path], tmp_path: Path) -> None:
    flipped = tmp_path / "flipped"
    shutil.copytree(fold_runs[0], flipped)
    weights = flipped / "autoencoder.safetensors"
    data = bytearray(weights.read_bytes())
    data[-64:] = bytes(255 - b for b in data[-64:])  # config.json's stamp is left as it was
    weights.write_bytes(bytes(data))
    with pytest.raises(ModelError, match=r"autoencoder.safetensors changed on disk"):
        compare_runs([fold_runs[1], flipped])
    result = CliRunner().invoke(app, ["compare", str(flipped)])
    assert result.exit_code != 0 and isinstance(result.exception, ModelError)


def test_compare_out_writes_only_a_new_md_file_unless_overwrite(
    fold_runs: list[Path], tmp_path: Path
) -> None:
    record = tmp_path / "session.json"
    record.write_text('{"format": "visclab.session"}')
    readme = tmp_path / "README.md"
    readme.write_text("# keep me")
    (tmp_path / "folder.md").mkdir()
    runs = list(map(str, fold_runs))
    refused = {
        record: "give a .md file name",
        tmp_path / "new.json": "give a .md file name",
        tmp_path: "give a .md file name",
        tmp_path / "folder.md": "is a folder",
        readme: "already exists; pass --overwrite",
    }
    for out, message in refused.items():
        result = CliRunner().invoke(app, ["compare", *runs, "--out", str(out)])
        assert isinstance(result.exception, ModelError), (out, result.output)
        assert message in str(result.exception)
    assert record.read_text() == '{"format": "visclab.session"}'
    assert readme.read_text() == "# keep me" and not (tmp_path / "new.json").exists()
    result = CliRunner().invoke(app, ["compare", *runs, "--out", str(readme), "--overwrite"])
    assert result.exit_code == 0, result.output
    assert "| fold0 | 0 |" in readme.read_text()


def test_compare_out_on_a_read_only_disk_is_one_model_error(
    fold_runs: list[Path], small_disk, read_only
) -> None:
    disk = read_only(small_disk(1 << 20))
    result = CliRunner().invoke(
        app, ["compare", *map(str, fold_runs), "--out", str(disk / "cv.md")]
    )
    assert isinstance(result.exception, ModelError)
    assert "read-only" in str(result.exception)
