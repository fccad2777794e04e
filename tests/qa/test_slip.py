"""grasp.slip on recorded simulated episodes: a bottle that slides down in a weak grasp
fails, a clean smoke episode passes."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import yaml
from rich.console import Console

from visclab.qa import QaReport, check_episode

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"
SMALL = (320, 240)


def _record(out: Path, name: str, **motion: float) -> Path:
    """One water episode of the smoke protocol with ``motion`` changed; its log."""
    from visclab.collection import record_session

    protocol = yaml.safe_load(SMOKE.read_text())
    protocol["motion"].update(motion)
    path = out / f"{name}.yaml"
    path.write_text(yaml.safe_dump(protocol))
    result = record_session(
        path,
        out=out,
        only=["water"],
        repetitions=1,
        fast=True,
        yes=True,
        resolution=SMALL,
        console=Console(file=io.StringIO(), width=120),
        session_id=name,
    )
    assert result.complete
    return out / name / "episodes" / "water_000.mcap"


@pytest.fixture(scope="module")
def slip_reports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, QaReport]:
    out = tmp_path_factory.mktemp("slip")
    weak = _record(out, "weak", grasp_force_n=6.8, push_duration_s=0.5)
    clean = _record(out, "clean")
    return {"weak": check_episode(weak), "clean": check_episode(clean)}


def test_a_bottle_sliding_down_in_the_fingers_fails_the_slip_check(
    slip_reports: dict[str, QaReport],
) -> None:
    # 6.8 N cannot hold the bottle through a 0.5 s push: the simulated lab has it slide
    # ~1.4 cm down in the fingers, still held, while the push along x looks perfect.
    slip = slip_reports["weak"].check("grasp.slip")
    assert slip is not None
    assert slip.verdict == "fail", slip
    assert slip.value > 1.0
    assert "down" in slip.detail, slip.detail


def test_a_clean_smoke_episode_passes_the_slip_check(slip_reports: dict[str, QaReport]) -> None:
    report = slip_reports["clean"]
    slip = report.check("grasp.slip")
    assert slip is not None and slip.verdict == "pass", slip
    assert slip.value < 0.5
    assert report.verdict == "pass", report.short()
