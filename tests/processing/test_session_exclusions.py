"""build-dataset leaves out episodes that session.json marks aborted or discarded."""

from __future__ import annotations

import io
import json
from pathlib import Path

from rich.console import Console

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.processing import build_dataset

SMOKE = Path(__file__).resolve().parents[2] / "protocols" / "smoke.yaml"


def test_aborted_and_discarded_episodes_are_skipped_with_the_reason(tmp_path: Path) -> None:
    result = record_session(
        SMOKE,
        SessionOptions(
            fast=True,
            yes=True,
            resolution=(320, 240),
            out=tmp_path,
            session_id="marks",
            console=Console(file=io.StringIO()),
        ),
    )
    manifest_path = result.session_dir / "session.json"
    manifest = json.loads(manifest_path.read_text())
    statuses = {
        "water_001": ("discarded", "discarded by the operator"),
        "dish_soap_001": ("aborted", "interrupted by the operator (Ctrl-C)"),
    }
    for entry in manifest["episodes"]:
        if entry["stem"] in statuses:
            entry["status"], entry["reason"] = statuses[entry["stem"]]
    manifest_path.write_text(json.dumps(manifest))

    store = build_dataset([result.session_dir], tmp_path / "ds")
    assert sorted(Path(v.source).stem for v in store.videos) == ["dish_soap_000", "water_000"]
    reasons = {Path(s.source).stem: s.reason for s in store.skipped}
    assert set(reasons) == set(statuses)
    assert "marks this episode discarded" in reasons["water_001"]
    assert "marks this episode aborted (interrupted" in reasons["dish_soap_001"]


def _mark(session_dir: Path, statuses: dict[str, tuple[str, str]]) -> None:
    manifest_path = session_dir / "session.json"
    manifest = json.loads(manifest_path.read_text())
    for entry in manifest["episodes"]:
        if entry["stem"] in statuses:
            entry["status"], entry["reason"] = statuses[entry["stem"]]
    manifest_path.write_text(json.dumps(manifest))


def test_a_redone_episode_is_built_from_its_redo_and_failed_logs_are_left_out(
    tmp_path: Path,
) -> None:
    """Issue 38 item 2: the failed attempt in the attic sorted first and was taken; the
    good redo was skipped as "a copy of one episode"; a failed episode went in silently."""
    quiet = Console(file=io.StringIO())
    common = dict(fast=True, yes=True, resolution=(320, 240), out=tmp_path, console=quiet)
    result = record_session(SMOKE, SessionOptions(session_id="redo", **common))  # type: ignore[arg-type]
    _mark(result.session_dir, {"water_000": ("failed", "robot error: fault during the return")})
    record_session(SMOKE, SessionOptions(resume="redo", **common))  # type: ignore[arg-type]
    attic = result.session_dir / "episodes" / "attic" / "water_000.attempt1-failed.mcap"
    assert attic.exists()
    _mark(result.session_dir, {"dish_soap_001": ("failed", "camera sim delivered no frame")})

    store = build_dataset([result.session_dir], tmp_path / "ds")
    taken = {Path(v.source).relative_to(result.session_dir).as_posix() for v in store.videos}
    assert taken == {
        "episodes/water_000.mcap",
        "episodes/water_001.mcap",
        "episodes/dish_soap_000.mcap",
    }
    reasons = {Path(s.source).name: s.reason for s in store.skipped}
    assert set(reasons) == {"water_000.attempt1-failed.mcap", "dish_soap_001.mcap"}
    assert "attempt 1 of water_000, failed" in reasons["water_000.attempt1-failed.mcap"]
    assert "episodes/water_000.mcap is taken" in reasons["water_000.attempt1-failed.mcap"]
    assert "marks this episode failed (camera" in reasons["dish_soap_001.mcap"]

    asked = build_dataset(
        [attic, result.session_dir / "episodes" / "water_001.mcap"], tmp_path / "ds2"
    )
    assert {Path(v.source).name for v in asked.videos} == {attic.name, "water_001.mcap"}
