"""Operator prompts (keep / discard & redo / skip / quit), the live panel, the CLI."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from visclab.collection import CollectionError, record_session
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"
SMALL = (160, 120)


def _answers(monkeypatch: pytest.MonkeyPatch, *answers: str) -> list[str]:
    """Script what the operator types; running out of answers is end of input."""
    remaining = list(answers)

    def fake_input(prompt: str = "") -> str:
        if not remaining:
            raise EOFError
        return remaining.pop(0)

    monkeypatch.setattr("builtins.input", fake_input)
    return remaining


def _record_one_water(out: Path, **options: Any):
    """One water episode of the smoke protocol, small and fast, into ``out``."""
    settings: dict[str, Any] = {
        "fast": True,
        "resolution": SMALL,
        "only": ["water"],
        "repetitions": 1,
        "console": Console(file=io.StringIO()),
        **options,
    }
    return record_session(SMOKE, SessionOptions(out=out, **settings))


def test_operator_discards_and_redoes_an_episode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    left = _answers(monkeypatch, "", "d", "", "")  # record, discard, record again, keep
    result = _record_one_water(tmp_path, prompt=True, session_id="op")
    assert left == [] and result.statuses == {"water_000": "recorded"}
    entry = json.loads((tmp_path / "op" / "session.json").read_text())["episodes"][0]
    assert [a["status"] for a in entry["attempts"]] == ["discarded"]
    discarded = tmp_path / "op" / entry["attempts"][0]["file"]
    assert discarded.name == "water_000.attempt1-discarded.mcap"
    assert EpisodeReader(discarded).frame_count > 150  # kept, not deleted
    assert EpisodeReader(result.episodes[0]).frame_count > 150


def test_operator_skips_and_quits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _answers(monkeypatch, "s", "", "q")  # skip water_000, record water_001, keep and quit
    result = record_session(
        SMOKE,
        SessionOptions(
            out=tmp_path,
            fast=True,
            resolution=SMALL,
            prompt=True,
            session_id="sq",
            console=Console(file=io.StringIO()),
        ),
    )
    assert result.statuses == {
        "water_000": "pending",
        "water_001": "recorded",
        "dish_soap_000": "pending",
        "dish_soap_001": "pending",
    }
    _answers(monkeypatch)  # nobody answers: end of input means quit, nothing recorded
    again = record_session(
        SMOKE,
        SessionOptions(
            out=tmp_path, fast=True, prompt=True, resume="sq", console=Console(file=io.StringIO())
        ),
    )
    assert again.statuses == result.statuses


def test_live_panel_on_a_terminal(tmp_path: Path) -> None:
    screen = io.StringIO()
    console = Console(file=screen, force_terminal=True, width=100)
    result = _record_one_water(tmp_path, yes=True, console=console)
    assert result.complete
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", screen.getvalue())
    assert "state" in text and "Hz" in text and "1 recorded" in text


def test_a_second_recorder_on_the_same_session_is_refused(tmp_path: Path) -> None:
    quiet = Console(file=io.StringIO())
    _record_one_water(tmp_path, yes=True, session_id="busy", console=quiet)
    (tmp_path / "busy" / ".lock").write_text(str(os.getppid()))  # a live process holds it
    with pytest.raises(CollectionError, match="being recorded by process"):
        record_session(
            SMOKE, SessionOptions(out=tmp_path, fast=True, yes=True, resume="busy", console=quiet)
        )


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", "from visclab.cli import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_cli_reports_user_errors_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(SMOKE.read_text().replace("grasp_force_n: 60.0", "grasp_force_n: 80.0"))
    run = _cli("record", str(bad), "--out", str(tmp_path), "--fast", "--yes")
    assert run.returncode == 1
    assert run.stderr.strip().startswith("error: protocol")
    assert "motion.grasp_force_n = 80.0 N" in run.stderr and "Traceback" not in run.stderr
    run = _cli("record", str(SMOKE), "--out", str(tmp_path), "--resolution", "big")
    assert run.returncode == 1 and "WIDTHxHEIGHT" in run.stderr
    run = _cli("record", str(SMOKE), "--out", str(tmp_path), "--fast", "--yes", "--only", "")
    assert run.returncode == 1 and run.stderr.count("\n") == 1, run.stderr
    assert "--only names no sample" in run.stderr and "water, dish_soap" in run.stderr
    assert not any(tmp_path.glob("*/session.json"))


def test_sessions_command_lists_progress(tmp_path: Path) -> None:
    _record_one_water(tmp_path, yes=True, session_id="listed")
    run = _cli("sessions", "--out", str(tmp_path))
    assert run.returncode == 0, run.stderr
    assert "listed" in run.stdout and "1/1" in run.stdout and "smoke" in run.stdout


def test_no_episode_starts_without_disk_space(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    quiet = Console(file=io.StringIO())
    record_session(
        SMOKE,
        SessionOptions(
            out=tmp_path,
            fast=True,
            yes=True,
            resolution=SMALL,
            only=["water"],
            session_id="space",
            console=quiet,
        ),
    )
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage._replace(free=1_000_000))
    (tmp_path / "space" / "episodes" / "water_001.mcap").rename(tmp_path / "w1.mcap")
    manifest = json.loads((tmp_path / "space" / "session.json").read_text())
    manifest["episodes"][1]["status"] = "failed"  # as if it had failed: to be redone
    (tmp_path / "space" / "session.json").write_text(json.dumps(manifest))
    with pytest.raises(CollectionError, match=r"only 1 MB free.*--resume space"):
        record_session(
            SMOKE, SessionOptions(out=tmp_path, fast=True, yes=True, resume="space", console=quiet)
        )
    after = json.loads((tmp_path / "space" / "session.json").read_text())
    assert [e["status"] for e in after["episodes"]] == ["recorded", "failed"]
