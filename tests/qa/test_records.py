"""QA records, limits, outliers and fault specs on hand-made inputs (no recording)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError
from rich.console import Console

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.formats.errors import FormatError
from visclab.formats.protocol import parse_protocol
from visclab.formats.qa_limits import CHECK_NAMES
from visclab.formats.qa_record import QaCheck, QaReport
from visclab.formats.sim_faults import FAULT_KINDS, parse_inject
from visclab.qa import QaError, QaLimits
from visclab.qa.outliers import outlier_check

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"

_values = st.floats(allow_nan=True, allow_infinity=False, width=64)
_verdicts = st.sampled_from(["pass", "warn", "fail"])


@given(values=st.lists(st.tuples(_values, _verdicts), min_size=1, max_size=len(CHECK_NAMES)))
def test_a_report_survives_its_mcap_metadata_form(values: list) -> None:
    checks = [
        QaCheck(name=name, value=value, limit="≤ 1 m", verdict=verdict, detail="x")
        for name, (value, verdict) in zip(CHECK_NAMES, values, strict=False)
    ]
    report = QaReport(
        episode_id="s/e",
        sample="e",
        checks=checks,
        sloshing={"f": 1.5},
        covered_bytes=len(values),
        covered_sha256="ab" * 32,
        qa_code="c" * 32,
    )
    record = report.to_metadata()
    assert all(isinstance(v, str) for v in record.values())
    back = QaReport.from_metadata(record)
    assert [c.name for c in back.checks] == [c.name for c in checks]
    for a, b in zip(back.checks, checks, strict=True):
        assert a.verdict == b.verdict
        assert a.value == b.value or (math.isnan(a.value) and math.isnan(b.value))
    assert back.verdict == report.verdict and back.sloshing == {"f": 1.5}
    assert (back.covered_bytes, back.covered_sha256, back.qa_code) == (
        len(values),
        "ab" * 32,
        "c" * 32,
    )


@given(st.dictionaries(st.text(max_size=30), st.text(max_size=30), max_size=12))
def test_a_hand_edited_record_parses_or_says_it_is_malformed(record: dict) -> None:
    try:
        QaReport.from_metadata(record, "x.mcap")
    except FormatError as error:
        assert "malformed" in str(error) and "visclab qa" in str(error)


def test_an_edited_verdict_is_refused() -> None:
    good = QaReport(
        episode_id="s/e",
        sample="e",
        checks=[QaCheck(name="grasp.slip", value=0.1, limit="≤ 1 cm", verdict="pass")],
    ).to_metadata()
    with pytest.raises(FormatError, match="malformed"):
        QaReport.from_metadata({**good, "grasp.slip.verdict": "great"})
    with pytest.raises(FormatError, match="malformed"):
        QaReport.from_metadata({**good, "grasp.slip.value": "lots"})
    for key, value in (("covers.bytes", "-3"), ("covers.sha256", "xyz"), ("covers.qa_code", "0")):
        with pytest.raises(FormatError, match="malformed"):
            QaReport.from_metadata({**good, key: value})


def test_limits_refuse_unknown_fields_non_finite_numbers_and_unknown_checks() -> None:
    with pytest.raises(ValidationError):
        QaLimits(slip_cm=float("inf"))
    with pytest.raises(ValidationError):
        QaLimits.model_validate({"slipp_cm": 1.0})
    with pytest.raises(ValidationError, match="unknown check"):
        QaLimits(severity={"grasp.slipp": "warn"})
    assert QaLimits(severity={"grasp.slip": "off"}).severity_of("grasp.slip") == "off"
    assert QaLimits().severity_of("outlier.sloshing") == "warn"


def test_a_protocol_qa_block_is_validated_with_the_protocol() -> None:
    text = SMOKE.read_text()
    protocol = parse_protocol(text + "qa:\n  slip_cm: 2.5\n")
    assert protocol.qa.slip_cm == 2.5 and protocol.qa.max_dropped_frames == 2
    with pytest.raises(FormatError, match=r"qa\.slip_cm"):
        parse_protocol(text + "qa:\n  slip_cm: .nan\n")
    with pytest.raises(FormatError, match=r"sim_faults"):
        parse_protocol(text + "sim_faults:\n  - {kind: meteor}\n")


def _report(episode: str, frequency: float, amplitude: float) -> QaReport:
    return QaReport(
        episode_id=episode,
        sample="water",
        checks=[],
        sloshing={"frequency_hz": frequency, "decay_ratio": 0.2, "early_amplitude": amplitude},
    )


def test_outliers_follow_tukeys_rule_against_the_other_repetitions() -> None:
    siblings = [_report(f"e{i}", 1.2, 0.22 + 0.005 * i) for i in range(4)]
    limits = QaLimits()
    same = outlier_check(_report("new", 1.2, 0.23), siblings, limits)
    assert same.verdict == "pass" and same.value == 0
    low = outlier_check(_report("new", 1.2, 0.08), siblings, limits)
    assert low.verdict == "warn" and "early_amplitude" in low.detail
    other_mode = outlier_check(_report("new", 0.2, 0.22), siblings, limits)
    assert other_mode.verdict == "warn" and "frequency_hz" in other_mode.detail
    lenient = QaLimits(outlier_iqr_factor=100)
    assert outlier_check(_report("new", 0.2, 0.08), siblings, lenient).verdict == "pass"
    alone = outlier_check(_report("new", 0.2, 0.08), siblings[:2], limits)
    assert alone.verdict == "pass" and "not judged" in alone.detail
    # the episode itself among the siblings is not one of its own references
    assert outlier_check(siblings[0], siblings, limits).verdict == "pass"


def test_inject_specs() -> None:
    assert parse_inject("occluder").sample is None
    fault = parse_inject("late_frames@water:3")
    assert (fault.kind, fault.sample, fault.repetitions) == ("late_frames", "water", [3])
    assert fault.hits("water", 3) and not fault.hits("water", 2) and not fault.hits("oil", 3)
    for bad in ("meteor", "occluder@water:x"):
        with pytest.raises(ValueError):
            parse_inject(bad)
    assert set(FAULT_KINDS) >= {"weak_grasp", "short_push", "clock_offset"}


def test_the_operator_is_offered_discard_and_redo_on_a_qa_fail(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from visclab.collection.inject import with_injected_faults
    from visclab.formats.protocol import load_protocol

    answers = ["", "", "", "k"]  # record, Enter = discard (QA failed), record, keep

    def fake_input(prompt: str = "") -> str:
        if not answers:
            raise EOFError
        return answers.pop(0)

    monkeypatch.setattr("builtins.input", fake_input)
    protocol = with_injected_faults(load_protocol(SMOKE), ["short_push@water"], "smoke")
    console = Console(file=io.StringIO(), width=200)
    result = record_session(
        protocol,
        SessionOptions(
            out=tmp_path,
            fast=True,
            resolution=(160, 120),
            prompt=True,
            only=["water"],
            repetitions=1,
            session_id="qa-op",
            console=console,
        ),
    )
    assert answers == [] and result.statuses == {"water_000": "recorded"}
    shown = console.file.getvalue()  # type: ignore[attr-defined]  # rich prints the prompts
    assert shown.count("Discard water_000 and redo it?") == 2
    assert "QA fail (motion.push_displacement)" in shown
    entry = json.loads((tmp_path / "qa-op" / "session.json").read_text())["episodes"][0]
    assert [a["status"] for a in entry["attempts"]] == ["discarded"]
    assert entry["summary"]["qa"] == "fail (motion.push_displacement)"
    assert "short_push" in (tmp_path / "qa-op" / "protocol.yaml").read_text()


def _sink(path: Path):  # type: ignore[no-untyped-def]
    from visclab.collection.sink import EpisodeSink
    from visclab.episode_log import EpisodeWriter
    from visclab.formats.log_schema import EpisodeEvent, EpisodeMetadata

    meta = EpisodeMetadata(
        episode_id="s/e",
        session_id="s",
        sample="water",
        repetition=0,
        fluid_class="water",
        viscosity_cp=1.0,
        viscosity_provenance="test",
    )
    sink = EpisodeSink(EpisodeWriter(path, meta), drop_when_full=False)
    sink.event(EpisodeEvent(1, "record_start"))
    return sink


def test_the_close_hook_reads_the_flushed_partial_and_a_failing_hook_costs_nothing(
    tmp_path: Path,
) -> None:
    from visclab.episode_log import EpisodeReader

    seen: list[int] = []

    def hook(partial: Path) -> tuple[str, dict[str, str]]:
        seen.append(partial.stat().st_size)
        assert partial.name.endswith(".partial")
        return "visclab.episode.qa", {"verdict": "pass"}

    path = _sink(tmp_path / "a.mcap").close(before_finish=hook)
    assert seen and seen[0] > 0
    assert EpisodeReader(path).metadata_record("visclab.episode.qa") == {"verdict": "pass"}

    def broken(partial: Path) -> None:
        raise RuntimeError("a QA bug")

    path = _sink(tmp_path / "b.mcap").close(before_finish=broken)  # type: ignore[arg-type]
    reader = EpisodeReader(path)
    assert reader.close_status == "complete"
    assert reader.metadata_record("visclab.episode.qa") is None
    path = _sink(tmp_path / "c.mcap").close(status="aborted", before_finish=hook)
    assert EpisodeReader(path).metadata_record("visclab.episode.qa") is None
    assert len(seen) == 1  # an aborted episode is not checked


def test_the_qa_mode_and_limits_are_part_of_the_processing_config_hash() -> None:
    from visclab.formats.build_config import parse_config
    from visclab.processing import ProcessingConfig

    base = ProcessingConfig()
    assert base.qa == "strict"
    hashes = {
        base.config_hash(),
        ProcessingConfig(qa="off").config_hash(),
        ProcessingConfig(qa_limits=QaLimits(slip_cm=2.0)).config_hash(),
    }
    assert len(hashes) == 3
    with pytest.raises(FormatError, match="qa"):
        parse_config({"qa": "lenient"})


def _cut_and_damaged(path: Path) -> dict[str, Path]:
    data = path.read_bytes()
    cut = path.with_name("cut.mcap")
    cut.write_bytes(data[:10])
    damaged = path.with_name("damaged.mcap")
    damaged.write_bytes(data[:8] + bytes(30) + data[38:])  # the header record zeroed
    return {"cut": cut, "damaged": damaged}


@pytest.mark.parametrize("case", ["cut", "damaged"])
def test_qa_of_a_truncated_or_damaged_log_says_what_info_says(tmp_path: Path, case: str) -> None:
    from typer.testing import CliRunner

    from visclab.cli import app
    from visclab.episode_log import TruncatedLogError, inspect_log
    from visclab.qa import check_episode

    log = _cut_and_damaged(_sink(tmp_path / "a.mcap").close())[case]
    with pytest.raises(TruncatedLogError) as info_says:
        inspect_log(log)
    with pytest.raises(QaError) as qa_says:
        check_episode(log)
    message = str(qa_says.value)
    assert message == str(info_says.value) and "is truncated" in message
    result = CliRunner().invoke(app, ["qa", str(log)])
    assert result.exit_code == 1 and "is truncated" in " ".join(result.output.split())


@pytest.mark.parametrize("repetition", ["2", "99999999999999999999999"])
def test_an_inject_on_a_repetition_that_is_not_planned_is_refused(
    tmp_path: Path, repetition: str
) -> None:
    """Issue 38 item 9: ``--inject short_push@water:99999999999999999999999`` recorded with
    no fault and no warning."""
    from typer.testing import CliRunner

    from visclab.cli import app

    smoke = Path(__file__).resolve().parents[2] / "protocols" / "smoke.yaml"
    spec = f"short_push@water:{repetition}"
    result = CliRunner().invoke(
        app, ["record", str(smoke), "--out", str(tmp_path), "--fast", "--yes", "--inject", spec]
    )
    assert result.exit_code != 0
    assert f"--inject {spec}" in str(result.exception) and "not planned" in str(result.exception)
    assert list(tmp_path.iterdir()) == []  # nothing recorded
