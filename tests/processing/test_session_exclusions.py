"""build-dataset leaves out episodes that session.json marks aborted or discarded."""

from __future__ import annotations

import io
import json
from pathlib import Path

from rich.console import Console

from visclab.collection import record_session
from visclab.processing import build_dataset

SMOKE = Path(__file__).resolve().parents[2] / "protocols" / "smoke.yaml"


def test_aborted_and_discarded_episodes_are_skipped_with_the_reason(tmp_path: Path) -> None:
    result = record_session(
        SMOKE,
        fast=True,
        yes=True,
        resolution=(320, 240),
        out=tmp_path,
        session_id="marks",
        console=Console(file=io.StringIO()),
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
