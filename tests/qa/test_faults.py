"""Faults injected into the simulated lab fail exactly their QA checks; clean passes."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from visclab.cli import app
from visclab.episode_log import EpisodeReader
from visclab.formats.qa_limits import CHECK_NAMES
from visclab.formats.qa_record import QA_METADATA_NAME
from visclab.qa import QaReport

EXPECTED_FAILURES = {
    "clean": set(),
    "weak_grasp": {"grasp.force_held", "grasp.width", "grasp.slip"},
    "short_push": {"motion.push_displacement"},
    "dropped_frames": {"camera.frames_dropped"},
    "late_frames": {"camera.frame_jitter"},
    "dark_frames": {"camera.brightness_drift"},
    "occluder": {"camera.fluid_in_clip"},
    "clock_offset": {"timing.clock_alignment"},
}


def _log(session: Path, sample: str) -> Path:
    return session / "episodes" / f"{sample}_000.mcap"


@pytest.mark.parametrize("sample", sorted(EXPECTED_FAILURES))
def test_each_fault_fails_exactly_its_checks(fault_reports: dict, sample: str) -> None:
    report = fault_reports[f"{sample}_000"]
    assert [c.name for c in report.checks] == list(CHECK_NAMES)
    failed = {c.name for c in report.failed("warn")}
    assert failed == EXPECTED_FAILURES[sample], report.short()
    assert report.verdict == ("pass" if sample == "clean" else "fail")


def test_a_wrong_fill_is_an_outlier_among_its_repetitions(
    fault_session: Path, fault_reports: dict
) -> None:
    logs = sorted((fault_session / "episodes").glob("clean_*.mcap"))
    verdicts = [fault_reports[log.stem].short() for log in logs]
    assert verdicts == ["pass"] * 4 + ["warn (outlier.sloshing)"]
    # The QA written at close judged it against the repetitions recorded before it.
    stored = QaReport.from_metadata(EpisodeReader(logs[4]).metadata_record(QA_METADATA_NAME))
    assert stored.short() == "warn (outlier.sloshing)"
    detail = stored.check("outlier.sloshing").detail  # type: ignore[union-attr]
    assert detail.startswith(("frequency_hz", "early_amplitude")), detail


def test_the_qa_written_at_close_is_what_visclab_qa_recomputes(
    fault_session: Path, fault_reports: dict
) -> None:
    for sample in EXPECTED_FAILURES:
        path = _log(fault_session, sample)
        stored = QaReport.from_metadata(EpisodeReader(path).metadata_record(QA_METADATA_NAME))
        again = fault_reports[path.stem]
        # outliers aside: at close they are judged against the repetitions before only
        pairs = [(a, b) for a, b in zip(stored.checks, again.checks, strict=True)]
        for old, new in pairs[:-1]:
            assert (old.name, old.verdict) == (new.name, new.verdict)
            assert old.value == new.value or (math.isnan(old.value) and math.isnan(new.value))
        assert pairs[-1][0].name == "outlier.sloshing"


def test_clock_offset_is_measured_as_100_ms(fault_reports: dict) -> None:
    check = fault_reports["clock_offset_000"].check("timing.clock_alignment")
    assert check is not None
    assert check.value * 1000 / 30 == pytest.approx(100, abs=12)
    clean = fault_reports["clean_000"].check("timing.clock_alignment")
    assert clean is not None and clean.value < 0.3


def test_cli_qa_json_info_and_session_table(fault_session: Path) -> None:
    runner = CliRunner()
    done = runner.invoke(app, ["qa", str(fault_session), "--json"])
    assert done.exit_code == 1, done.output  # some episodes fail
    reports = json.loads(done.output)
    verdicts = {Path(r["source"]).stem: r["verdict"] for r in reports}
    assert verdicts["clean_000"] == "pass" and verdicts["short_push_000"] == "fail"
    done = runner.invoke(app, ["qa", str(_log(fault_session, "clean"))])
    assert done.exit_code == 0, done.output
    done = runner.invoke(app, ["info", str(_log(fault_session, "occluder")), "--json"])
    assert json.loads(done.output)[0]["qa"] == "fail (camera.fluid_in_clip)"
    manifest = json.loads((fault_session / "session.json").read_text())
    qa = {e["stem"]: e["summary"]["qa"] for e in manifest["episodes"]}
    assert qa["clean_000"] == "pass" and qa["dark_frames_000"].startswith("fail")


def test_limits_from_a_file_change_the_verdict(fault_session: Path, tmp_path: Path) -> None:
    limits = tmp_path / "limits.yaml"
    limits.write_text("push_displacement_tolerance_m: 0.05\n")
    done = CliRunner().invoke(
        app, ["qa", str(_log(fault_session, "short_push")), "--limits", str(limits)]
    )
    assert done.exit_code == 0, done.output
    limits.write_text("push_displacement_tolerance_m: .nan\n")
    done = subprocess.run(
        [sys.executable, "-c", "from visclab.cli import main; main()", "qa",
         str(_log(fault_session, "short_push")), "--limits", str(limits)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert done.returncode == 1 and "invalid QA limits" in done.stderr + done.stdout
    assert "Traceback" not in done.stderr


def test_build_dataset_strict_leaves_out_qa_failures(fault_session: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "ds"
    done = runner.invoke(app, ["build-dataset", str(fault_session), "--out", str(out)])
    assert done.exit_code == 0, done.output
    manifest = json.loads((out / "manifest.json").read_text())
    kept = [Path(v["source"]).stem for v in manifest["videos"]]
    assert kept == [f"clean_{i:03d}" for i in range(5)]  # a warning does not remove
    by_source = {Path(s["source"]).stem: s for s in manifest["skipped"]}
    assert set(by_source["short_push_000"]["qa_checks"]) == {"motion.push_displacement"}
    assert by_source["late_frames_000"]["reason"].startswith("QA failed: camera.frame_jitter")
    done = runner.invoke(app, ["dataset", "info", str(out), "--json"])
    removed = json.loads(done.output)["qa_removed"]
    assert removed["grasp.slip"] == 1 and removed["timing.clock_alignment"] == 1
    assert manifest["config"]["qa"] == "strict"


def test_the_viewer_shows_a_quality_control_panel(fault_session: Path, tmp_path: Path) -> None:
    from visclab.view.recordings import rrd_row_counts

    out = tmp_path / "occluder.rrd"
    done = CliRunner().invoke(
        app, ["view", str(_log(fault_session, "occluder")), "--save", str(out)]
    )
    assert done.exit_code == 0, done.output
    assert any(entity == "/episode/qa" for entity, _ in rrd_row_counts(out))
    from visclab.episode_log import EpisodeReader as Reader
    from visclab.view.recordings import qa_markdown

    text = qa_markdown(Reader(_log(fault_session, "occluder")))
    assert text.startswith("**QA: fail (camera.fluid_in_clip)**")
    assert text.index("camera.fluid_in_clip") < text.index("motion.push_displacement")


def test_build_dataset_qa_warn_keeps_failures_with_a_warning(
    fault_session: Path, tmp_path: Path
) -> None:
    from visclab.formats.build_config import ProcessingConfig
    from visclab.processing import build_dataset

    logs = [_log(fault_session, s) for s in ("clean", "short_push")]
    store = build_dataset(logs, tmp_path / "ds", ProcessingConfig(qa="warn"))
    warnings = {Path(v.source).stem: v.warnings for v in store.videos}
    assert set(warnings) == {"clean_000", "short_push_000"}
    assert any(
        w.startswith("QA failed: motion.push_displacement") for w in warnings["short_push_000"]
    )
    assert not any(w.startswith("QA") for w in warnings["clean_000"])
    assert store.config.qa == "warn"


def test_visclab_sessions_counts_qa_failures(fault_session: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", "from visclab.cli import main; main()", "sessions",
         "--out", str(fault_session.parent)],
        capture_output=True, text=True, check=False, env={**os.environ, "COLUMNS": "200"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    header = next(line for line in done.stdout.splitlines() if "qa fail" in line)
    row = next(line for line in done.stdout.splitlines() if "qa-faults" in line)
    columns = [c.strip() for c in header.split("┃")]
    values = [c.strip() for c in row.split("│")]
    assert values[columns.index("qa fail")] == "7"  # the seven faults; wrong_fill only warns


def _edited_copy(path: Path, at: int, new: bytes, tmp_path: Path) -> Path:
    data = path.read_bytes()
    tmp_path.mkdir(parents=True, exist_ok=True)
    copy = tmp_path / path.name
    copy.write_bytes(data[:at] + new + data[at + len(new) :])
    return copy


def _record_value_at(data: bytes, key: str, after: int) -> int:
    """Where the value of ``key`` starts in an MCAP metadata map (u32 length, then bytes)."""
    return data.index(key.encode(), after) + len(key) + 4


def test_the_qa_written_at_close_is_used_only_while_it_is_still_true(
    fault_session: Path, fault_reports: dict, tmp_path: Path
) -> None:
    from visclab.qa.provenance import qa_code_digest
    from visclab.qa.run import still_true_report

    for sample, expected in EXPECTED_FAILURES.items():
        stored = still_true_report(_log(fault_session, sample))
        assert stored is not None, sample
        assert stored.qa_code == qa_code_digest() and len(stored.covered_sha256) == 64
        assert 0 < stored.covered_bytes < _log(fault_session, sample).stat().st_size
        assert {c.name for c in stored.failed("warn")} - {"outlier.sloshing"} == expected

    log = _log(fault_session, "short_push")
    data, covered = log.read_bytes(), still_true_report(log).covered_bytes  # type: ignore[union-attr]
    verdict_at = _record_value_at(data, "motion.push_displacement.verdict", covered)
    assert data[verdict_at : verdict_at + 4] == b"fail"
    edited = _edited_copy(log, verdict_at, b"pass", tmp_path / "verdict")
    assert (
        QaReport.from_metadata(EpisodeReader(edited).metadata_record(QA_METADATA_NAME))
        .check("motion.push_displacement")
        .verdict
        == "pass"
    )  # type: ignore[union-attr]
    assert still_true_report(edited) is None
    # the build recomputes it and is not fooled
    from visclab.processing import build_dataset

    clean = _log(fault_session, "clean")
    store = build_dataset([clean, edited], tmp_path / "ds")
    assert [Path(v.source).stem for v in store.videos] == ["clean_000"]
    assert store.skipped[0].qa_checks == ["motion.push_displacement"]

    frame_at = data.index(b"\xff\xd8\xff", covered // 2) + 600  # inside a JPEG frame
    flipped = _edited_copy(log, frame_at, bytes([data[frame_at] ^ 0x01]), tmp_path / "frame")
    assert EpisodeReader(flipped).metadata_record(QA_METADATA_NAME) is not None
    assert still_true_report(flipped) is None

    code_at = _record_value_at(data, "covers.qa_code", covered)
    other_code = b"0" * 32 if data[code_at : code_at + 32] != b"0" * 32 else b"1" * 32
    assert still_true_report(_edited_copy(log, code_at, other_code, tmp_path / "code")) is None


@settings(max_examples=40, deadline=None)
@given(where=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7))
def test_any_flipped_bit_the_record_covers_makes_it_stale(
    fault_session: Path, tmp_path_factory: pytest.TempPathFactory, where: float, bit: int
) -> None:
    from visclab.qa.run import still_true_report

    log = _log(fault_session, "clean")
    data = log.read_bytes()
    covered = still_true_report(log).covered_bytes  # type: ignore[union-attr]
    record_start = data.index(b"sloshing.", covered) - 64  # into the record's fields
    record_end = data.index(b"covers.bytes", covered)
    span = covered + (record_end - record_start)
    at = int(where * span)
    at = at if at < covered else record_start + (at - covered)
    copy = _edited_copy(log, at, bytes([data[at] ^ (1 << bit)]), tmp_path_factory.mktemp("flip"))
    assert still_true_report(copy) is None


def test_an_edited_non_finite_camera_fps_is_one_unreadable_log(
    fault_session: Path, tmp_path: Path
) -> None:
    import importlib.util

    from visclab.qa import QaError, check_episode

    spec = importlib.util.spec_from_file_location(
        "edited_log", Path(__file__).parents[1] / "episode_log" / "edited_log.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    edited = module.edit_episode_metadata(
        _log(fault_session, "clean"), tmp_path / "clean_fps_nan.mcap", camera_fps="nan"
    )
    with pytest.raises(QaError, match=r"camera_fps = 'nan' \(not a finite number\)"):
        check_episode(edited)
    done = CliRunner().invoke(app, ["qa", str(_log(fault_session, "clean")), str(edited)])
    assert done.exit_code == 1, done.output
    assert done.exception is None or isinstance(done.exception, SystemExit), done.exception
    text = " ".join(done.output.split())
    assert "camera_fps = 'nan'" in text and "1 pass, 1 unreadable" in text
