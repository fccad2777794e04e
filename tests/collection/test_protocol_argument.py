"""``visclab record PROTOCOL`` as someone who installed the wheel and has no checkout runs
it: a stock protocol by name, a file that exists winning over a name, one message else."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from visclab.cli import app
from visclab.errors import VisclabError
from visclab.stock_protocols import stock_protocols

SMALL_RUN = ["--fast", "--yes", "--resolution", "160x120", "--only", "water", "--repetitions", "1"]


def _record(*args: str):
    return CliRunner().invoke(app, ["record", *args, *SMALL_RUN])


def test_a_missing_path_suggests_the_stock_names_not_itself(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # no checkout here: protocols/smoke.yaml does not exist
    result = _record("protocols/smoke.yaml", "--out", "s")
    assert result.exit_code != 0
    assert isinstance(result.exception, VisclabError)  # one message from `visclab`'s main
    message = str(result.exception)
    assert "such as protocols/smoke.yaml" not in message
    assert "visclab protocols" in message and "visclab record smoke" in message
    assert ", ".join(stock_protocols()) in message
    assert not (tmp_path / "s").exists()


def test_an_unknown_name_lists_the_stock_protocols(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = _record("smok", "--out", "s")
    assert isinstance(result.exception, VisclabError)
    message = str(result.exception)
    assert message.startswith("smok is neither a protocol file nor a stock protocol")
    assert all(name in message for name in ("smoke", "classification-5-fluids"))
    assert not (tmp_path / "s").exists()


def test_a_stock_protocol_records_by_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    result = _record("smoke", "--out", "s", "--session-id", "byname")
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "s" / "byname" / "session.json").read_text())
    assert record["protocol"]["name"] == "smoke"
    assert (tmp_path / "s" / "byname" / "episodes" / "water_000.mcap").is_file()


def test_a_file_that_exists_wins_over_a_stock_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    own = stock_protocols()["smoke"].read_text()
    assert "grasp_force_n: 60.0" in own
    # a file called like the stock protocol, which only the file itself makes unsafe
    (tmp_path / "smoke").write_text(own.replace("grasp_force_n: 60.0", "grasp_force_n: 80.0"))
    result = _record("smoke", "--out", "s")
    assert isinstance(result.exception, VisclabError)
    message = str(result.exception)
    assert message.startswith("protocol smoke ") and "motion.grasp_force_n = 80.0 N" in message
    assert not (tmp_path / "s").exists()


def test_a_name_the_system_refuses_is_one_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = _record("p" * 5000, "--out", "s")  # longer than any file name may be
    assert isinstance(result.exception, VisclabError), result.exception
    assert "File name too long" in str(result.exception)
    assert not (tmp_path / "s").exists()
