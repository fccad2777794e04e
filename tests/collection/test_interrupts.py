"""Ctrl-C and SIGKILL of a real ``visclab record`` process, then ``--resume``."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from rich.console import Console

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader, inspect_log

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"


def _start_recording(out: Path, session_id: str) -> subprocess.Popen[str]:
    """`visclab record` paced to real time (no --fast) so it can be hit mid-episode."""
    command = [
        sys.executable,
        "-c",
        "from visclab.cli import main; main()",
        "record",
        str(SMOKE),
        "--out",
        str(out),
        "--yes",
        "--resolution",
        "160x120",
        "--session-id",
        session_id,
    ]
    return subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "COLUMNS": "120"},
    )


def _wait_for(
    path: Path, min_bytes: int, process: subprocess.Popen[str], timeout_s: float = 30.0
) -> None:
    deadline = time.monotonic() + timeout_s
    while not (path.exists() and path.stat().st_size >= min_bytes):
        assert process.poll() is None, process.communicate()[0]
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.05)


def _manifest(session_dir: Path) -> dict:
    return json.loads((session_dir / "session.json").read_text())


def test_sigint_stops_closes_the_log_as_aborted_and_exits_130(tmp_path: Path) -> None:
    process = _start_recording(tmp_path, "int")
    episodes = tmp_path / "int" / "episodes"
    _wait_for(episodes / "water_000.mcap.partial", 200_000, process)  # ~1 s into it
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 130, output
    assert "interrupted" in output
    log = episodes / "water_000.mcap"
    assert log.exists() and not (episodes / "water_000.mcap.partial").exists()
    reader = EpisodeReader(log)
    events = [e.name for e in reader.events()]
    assert events[0] == "record_start" and events[-1] == "aborted"
    assert "record_end" not in events
    assert reader.close_status == "aborted"
    assert reader.frame_count > 10
    entries = _manifest(tmp_path / "int")["episodes"]
    assert [e["status"] for e in entries] == ["aborted", "pending", "pending", "pending"]
    assert "Ctrl-C" in entries[0]["reason"]
    assert entries[0]["summary"]["frames"] == reader.frame_count

    done = record_session(
        SMOKE,
        SessionOptions(
            out=tmp_path, fast=True, yes=True, resume="int", console=Console(file=io.StringIO())
        ),
    )
    assert done.complete
    attic = episodes / "attic" / "water_000.attempt1-aborted.mcap"
    assert EpisodeReader(attic).close_status == "aborted"  # the aborted take is kept
    entry = _manifest(tmp_path / "int")["episodes"][0]
    assert entry["attempts"][0]["status"] == "aborted"
    assert entry["attempts"][0]["file"] == "episodes/attic/water_000.attempt1-aborted.mcap"


def test_sigterm_is_a_clean_stop_too_and_exits_143(tmp_path: Path) -> None:
    """A lab PC shutting down or a supervisor stopping the job sends SIGTERM: the episode
    must close as aborted (not die as a .partial), and the exit code says which signal."""
    process = _start_recording(tmp_path, "term")
    episodes = tmp_path / "term" / "episodes"
    _wait_for(episodes / "water_000.mcap.partial", 200_000, process)
    process.send_signal(signal.SIGTERM)
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 143, output
    reader = EpisodeReader(episodes / "water_000.mcap")
    assert reader.close_status == "aborted"
    assert reader.events()[-1].name == "aborted"
    assert "SIGTERM" in reader.events()[-1].detail
    entry = _manifest(tmp_path / "term")["episodes"][0]
    assert entry["status"] == "aborted" and "SIGTERM" in entry["reason"]


def test_resume_after_sigkill_redoes_the_killed_episode_and_skips_recorded(
    tmp_path: Path,
) -> None:
    process = _start_recording(tmp_path, "kill")
    episodes = tmp_path / "kill" / "episodes"
    _wait_for(episodes / "water_000.mcap.partial", 200_000, process)
    process.kill()
    process.communicate(timeout=30)
    partial = episodes / "water_000.mcap.partial"
    assert inspect_log(partial).truncated  # what a crash leaves: a partial, truncated log
    assert [e["status"] for e in _manifest(tmp_path / "kill")["episodes"]] == ["pending"] * 4
    # The killed process left its lock behind; resuming takes it over.
    assert (tmp_path / "kill" / ".lock").exists()

    quiet = Console(file=io.StringIO())
    water = record_session(
        SMOKE,
        SessionOptions(
            out=tmp_path, fast=True, yes=True, resume="kill", only=["water"], console=quiet
        ),
    )
    assert water.statuses == {
        "water_000": "recorded",
        "water_001": "recorded",
        "dish_soap_000": "pending",
        "dish_soap_001": "pending",
    }
    moved = episodes / "attic" / "water_000.attempt1-interrupted.mcap.partial"
    assert moved.exists() and not partial.exists()
    recorded_at = (episodes / "water_000.mcap").stat().st_mtime_ns

    rest = record_session(
        SMOKE, SessionOptions(out=tmp_path, fast=True, yes=True, resume="kill", console=quiet)
    )
    assert rest.complete
    assert (episodes / "water_000.mcap").stat().st_mtime_ns == recorded_at
    entry = _manifest(tmp_path / "kill")["episodes"][0]
    assert "killed" in entry["attempts"][0]["reason"]
    assert len(_manifest(tmp_path / "kill")["runs"]) == 3
