"""The whole chain at a tiny scale, through the CLI as a user runs it:
sim session → dataset → a few training steps → classifier → predict on a log."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

PROTOCOLS_DIR = Path(__file__).resolve().parents[1] / "protocols"
VISCLAB = [sys.executable, "-m", "visclab.cli"]


def _visclab(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200", "OMP_NUM_THREADS": "2"}
    done = subprocess.run(
        [*VISCLAB, *map(str, args)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, f"visclab {args} failed:\n{done.stdout}\n{done.stderr}"
    return done


def test_sim_session_to_prediction(tmp_path: Path) -> None:
    _visclab(
        "record",
        PROTOCOLS_DIR / "smoke.yaml",
        "--robot",
        "sim",
        "--camera",
        "sim",
        "--fast",
        "--yes",
        "--resolution",
        "320x240",
        "--repetitions",
        "3",
        "--session-id",
        "e2e",
        "--out",
        "sessions",
        cwd=tmp_path,
    )
    session = tmp_path / "sessions" / "e2e"
    logs = sorted((session / "episodes").glob("*.mcap"))
    assert len(logs) == 6

    _visclab(
        "build-dataset", session, "--out", "datasets/e2e", "--test-fraction", "0.34", cwd=tmp_path
    )
    info = json.loads(_visclab("dataset", "info", "datasets/e2e", "--json", cwd=tmp_path).stdout)
    assert info["videos"] == 6
    assert info["window_shape"] == [1, 12, 40, 100]
    videos = info["per_video"]
    splits = {v["split"] for v in videos}
    assert splits == {"train", "val", "test"}

    _visclab(
        "train",
        "autoencoder",
        "datasets/e2e",
        "--out",
        "runs/e2e",
        "--epochs",
        "1",
        "--batch-size",
        "32",
        "--window-stride",
        "8",
        cwd=tmp_path,
    )
    _visclab("train", "classifier", "runs/e2e", "--window-stride", "4", cwd=tmp_path)

    test_log = next(Path(v["source"]) for v in videos if v["split"] == "test")
    predicted = json.loads(_visclab("predict", "runs/e2e", test_log, "--json", cwd=tmp_path).stdout)
    classification = predicted["classification"]
    assert classification["fluid_class"] in {"water", "dish_soap"}
    assert len(classification["window_classes"]) == predicted["windows"] == 138
