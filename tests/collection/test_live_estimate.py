"""``record --live --model``: the live estimate's plots, its line in session.json, and its
final answer, which is ``visclab predict``'s on the same log."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader
from visclab.fluids import FLUID_CLASSES
from visclab.formats.session_record import SessionManifest
from visclab.models.live_estimate import source
from visclab.models.run import Run
from visclab.view import blueprint as vd

PROTOCOLS = Path(__file__).resolve().parents[2] / "protocols"
SMOKE = PROTOCOLS / "smoke.yaml"
FIVE_FLUIDS = PROTOCOLS / "classification-5-fluids.yaml"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Smoke protocol (simulated) → dataset → a 1-epoch compact autoencoder, classifier
    and clip head, through the CLI as a user would build it."""
    root = tmp_path_factory.mktemp("tiny")
    visclab = str(Path(sys.executable).parent / "visclab")
    record_session(
        SMOKE,
        SessionOptions(
            fast=True,
            yes=True,
            resolution=(320, 240),
            out=root / "s",
            repetitions=4,
            session_id="t",
        ),
    )
    run = root / "run"
    for args in (
        [
            "build-dataset",
            str(root / "s" / "t"),
            "--out",
            str(root / "ds"),
            "--test-fraction",
            "0.25",
        ],
        [
            "train",
            "autoencoder",
            str(root / "ds"),
            "--out",
            str(run),
            "--epochs",
            "1",
            "--arch",
            "compact",
            "--window-stride",
            "8",
            "--threads",
            "1",
            "--quiet",
        ],
        ["train", "classifier", str(run), "--window-stride", "4", "--device", "cpu"],
        ["train", "clip-head", str(run), "--device", "cpu", "--threads", "1"],
    ):
        done = subprocess.run([visclab, *args], capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr
    return run


def test_live_estimate_is_plotted_and_kept_in_the_session(tiny_run: Path, tmp_path: Path) -> None:
    result = record_session(
        SMOKE,
        SessionOptions(
            fast=True,
            yes=True,
            resolution=(320, 240),
            out=tmp_path / "s",
            only=["dish_soap"],
            repetitions=1,
            live=tmp_path / "live",
            live_estimate=source(tiny_run),
            session_id="est",
        ),
    )
    assert result.complete
    entry = SessionManifest.load(result.session_dir).entry("dish_soap_000")
    estimate = entry.live_estimate
    assert estimate is not None and estimate.run == str(tiny_run)
    assert estimate.fluid_class in ("water", "dish_soap") and 0 < estimate.windows <= 138
    assert 0 < estimate.class_vote_share <= 1
    rrd = tmp_path / "live" / "est_dish_soap_000.rrd"
    texts, window_times = [], []
    for chunk in RrdReader(rrd).stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if chunk.entity_path == vd.EVENTS and "TextLog:text" in names:
            texts += [str(t) for t in batch.column("TextLog:text").flatten().to_pylist()]
        if chunk.entity_path == vd.ESTIMATE_CLASS and "wall_clock" in names:
            window_times += batch.column("wall_clock").cast(pa.int64()).to_pylist()
    # provisional plots: only the clip's windows, the first ending a window after the
    # push end + the dataset's offset, and a note on what is not seen yet
    opened = Run.open(tiny_run)
    config, window = opened.processing_config(), opened.record.input_shape[0]
    log = EpisodeReader(result.session_dir / entry.file)
    times = log.frame_times_ns()
    first = int(np.searchsorted(times, log.event_time_ns("push_end"))) + config.offset_frames
    assert 0 < len(window_times) <= config.windows_per_video
    assert min(window_times) >= times[first + window - 1]
    assert max(window_times) <= times[first + config.frames - 1]
    assert any(t.startswith("live estimate: provisional") and "not seen yet" in t for t in texts)
    final = f"live estimate: final (as `visclab predict` on the log): {estimate.short()}"
    assert final in texts


def test_the_final_live_answer_is_predicts_on_the_log(tiny_run: Path, tmp_path: Path) -> None:
    """Ten simulated episodes, two of each of the five fluids: the live answer kept in
    session.json is what ``visclab predict`` says on the episode's log, for both heads.
    Mean probabilities may differ by float rounding only (the live estimate runs torch on
    one thread, ``predict`` on all; the table keeps 6 decimals)."""
    result = record_session(
        FIVE_FLUIDS,
        SessionOptions(
            fast=True,
            yes=True,
            resolution=(320, 240),
            out=tmp_path / "s",
            repetitions=2,
            live=tmp_path / "live",
            live_estimate=source(tiny_run),
            session_id="eq",
        ),
    )
    assert result.complete
    entries = SessionManifest.load(result.session_dir).entries
    assert len(entries) == 10 and {e.sample for e in entries} == set(FLUID_CLASSES)
    table = tmp_path / "p.csv"
    visclab = str(Path(sys.executable).parent / "visclab")
    done = subprocess.run(
        [
            visclab,
            "predict",
            str(tiny_run),
            str(result.session_dir / "episodes"),
            "--out",
            str(table),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    rows = {Path(r["source"]).name: r for r in csv.DictReader(table.open())}
    means = []
    for entry in entries:
        offline, live = rows[Path(entry.file).name], entry.live_estimate
        assert live is not None and live.complete, (entry.stem, live)
        got = (live.windows, live.fluid_class, live.class_vote_share)
        want = (int(offline["windows"]), offline["fluid_class"], float(offline["class_vote_share"]))
        assert got == want, entry.stem
        assert live.class_probabilities is not None
        for name, p in live.class_probabilities.items():
            assert abs(p - float(offline[f"p_{name}"])) <= 1e-5, (entry.stem, name)
        assert offline["clip_head_fluid_class"]
        assert live.clip_head_fluid_class == offline["clip_head_fluid_class"], entry.stem
        assert (live.answer, live.answer_head) == (live.clip_head_fluid_class, "clip head")
        assert live.short().startswith(f"{live.answer} (clip head)")
        means.append(min(live.class_probabilities.values()))
    assert max(means) - min(means) > 0.01  # the clips differ: another clip would show


def test_a_session_file_without_live_estimates_still_loads(tmp_path: Path) -> None:
    result = record_session(
        SMOKE,
        SessionOptions(
            fast=True,
            yes=True,
            resolution=(160, 120),
            out=tmp_path,
            only=["water"],
            repetitions=1,
            session_id="old",
        ),
    )
    path = result.session_dir / "session.json"
    data = json.loads(path.read_text())
    for episode in data["episodes"]:
        episode.pop("live_estimate", None)  # as written before the field existed
    path.write_text(json.dumps(data))
    assert SessionManifest.load(result.session_dir).entry("water_000").live_estimate is None


def test_model_without_live_is_refused_before_anything_is_recorded(tmp_path: Path) -> None:
    visclab = str(Path(sys.executable).parent / "visclab")
    done = subprocess.run(
        [visclab, "record", str(SMOKE), "--model", str(tmp_path), "--out", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1 and "--model needs --live" in done.stderr
    assert not (tmp_path / "s").exists()
