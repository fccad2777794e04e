"""One small simulated session with every injected fault, recorded once per test run."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from rich.console import Console

FAULTS_PROTOCOL = Path(__file__).with_name("faults.yaml")
SMOKE_PROTOCOL = Path(__file__).resolve().parents[2] / "protocols" / "smoke.yaml"
SMALL = (320, 240)  # the slip and alignment checks need a few px per cm


@pytest.fixture(scope="session")
def fault_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """sessions/qa-faults: clean_000 and one episode per fault, named after it."""
    from visclab.collection import SessionOptions, record_session

    out = tmp_path_factory.mktemp("qa")
    result = record_session(
        FAULTS_PROTOCOL,
        SessionOptions(
            out=out,
            fast=True,
            yes=True,
            resolution=SMALL,
            console=Console(file=io.StringIO(), width=120),
            session_id="qa-faults",
        ),
    )
    assert result.complete
    return out / "qa-faults"


@pytest.fixture(scope="session")
def fault_reports(fault_session: Path) -> dict:
    """``visclab qa`` of the whole session, once: log stem -> QaReport."""
    from visclab.qa import check_logs

    logs = sorted((fault_session / "episodes").glob("*.mcap"))
    return {path.stem: report for path, report in zip(logs, check_logs(logs), strict=True)}


@pytest.fixture(scope="session")
def smoke_episode(tmp_path_factory: pytest.TempPathFactory):
    """``smoke_episode(name, **motion)``: the log of one water episode of the smoke
    protocol with ``motion`` changed, recorded once per name."""
    import yaml

    from visclab.collection import SessionOptions, record_session

    out = tmp_path_factory.mktemp("smoke")
    logs: dict[str, Path] = {}

    def record(name: str, **motion: float) -> Path:
        if name not in logs:
            protocol = yaml.safe_load(SMOKE_PROTOCOL.read_text())
            protocol["motion"].update(motion)
            path = out / f"{name}.yaml"
            path.write_text(yaml.safe_dump(protocol))
            result = record_session(
                path,
                SessionOptions(
                    out=out,
                    only=["water"],
                    repetitions=1,
                    fast=True,
                    yes=True,
                    resolution=SMALL,
                    console=Console(file=io.StringIO(), width=120),
                    session_id=name,
                ),
            )
            assert result.complete
            logs[name] = out / name / "episodes" / "water_000.mcap"
        return logs[name]

    return record
