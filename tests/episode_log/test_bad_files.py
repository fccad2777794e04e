"""Garbage, empty, truncated, foreign and wrong-version files: one clear error, exit 1,
nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.writer import Writer

from visclab.episode_log import (
    EpisodeReader,
    LogError,
    MissingTopicError,
    NotEpisodeLogError,
    NotMcapError,
    TruncatedLogError,
    UnsupportedVersionError,
    inspect_log,
    recover,
)
from visclab.formats.log_schema import METADATA_NAME


def _garbage(folder: Path, synth, episode) -> Path:
    path = folder / "garbage.mcap"
    path.write_bytes(b"this is not an mcap file at all\n" * 20)
    return path


def _empty(folder: Path, synth, episode) -> Path:
    path = folder / "empty.mcap"
    path.write_bytes(b"")
    return path


def _truncated(folder: Path, synth, episode) -> Path:
    path = folder / "truncated.mcap"
    data = episode.path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def _wrong_version(folder: Path, synth, episode) -> Path:
    meta = synth.metadata()
    meta.log_format_version = 99
    return synth.write_episode(folder / "v99.mcap", n_frames=3, n_states=5, meta=meta).path


def _foreign(folder: Path, synth, episode) -> Path:
    path = folder / "foreign.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/other", "json", schema)
        writer.add_message(channel, log_time=1, publish_time=1, data=b"{}")
        writer.finish()
    return path


def _missing_topic(folder: Path, synth, episode) -> Path:
    path = folder / "no_camera.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        writer.add_metadata(METADATA_NAME, synth.metadata().to_record())
        schema = writer.register_schema("foxglove.Log", "protobuf", b"")
        channel = writer.register_channel("/episode/events", "protobuf", schema)
        writer.add_message(channel, log_time=1, publish_time=1, data=b"")
        writer.finish()
    return path


CASES = {
    "garbage": (_garbage, NotMcapError, "not an MCAP file"),
    "empty": (_empty, NotMcapError, "empty"),
    "truncated": (_truncated, TruncatedLogError, "visclab recover"),
    "wrong_version": (_wrong_version, UnsupportedVersionError, "log_format_version '99'"),
    "foreign": (_foreign, NotEpisodeLogError, "not a visclab episode log"),
    "missing_topic": (_missing_topic, MissingTopicError, "/camera/color"),
}


@pytest.mark.parametrize("case", CASES)
def test_reader_raises_a_specific_error(case: str, tmp_path: Path, synth, episode) -> None:
    make, error, message = CASES[case]
    path = make(tmp_path, synth, episode)
    with pytest.raises(error, match=message):
        EpisodeReader(path)


@pytest.mark.parametrize("case", ["garbage", "empty", "wrong_version", "foreign"])
def test_info_exits_1_with_one_line_and_no_traceback(
    case: str, tmp_path: Path, synth, episode, run_cli
) -> None:
    make, _, message = CASES[case]
    path = make(tmp_path, synth, episode)
    before = sorted(tmp_path.iterdir())
    result = run_cli("info", path)
    assert result.returncode == 1
    assert result.stderr.startswith("error: ") and message in result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().count("\n") <= 1  # one message (rich may wrap it once)
    assert sorted(tmp_path.iterdir()) == before


def test_info_reports_truncated_and_missing_topic_instead_of_failing(
    tmp_path: Path, synth, episode
) -> None:
    truncated = inspect_log(_truncated(tmp_path, synth, episode))
    assert truncated.truncated and 0 < truncated.frames < 300
    missing = inspect_log(_missing_topic(tmp_path, synth, episode))
    assert "/camera/color" in missing.missing_topics
    assert any("missing required topic" in w for w in missing.warnings)


@pytest.mark.parametrize("case", ["garbage", "empty"])
def test_recover_of_non_mcap_writes_nothing(
    case: str, tmp_path: Path, synth, episode, run_cli
) -> None:
    make, _, message = CASES[case]
    path = make(tmp_path, synth, episode)
    out = tmp_path / "fixed.mcap"
    result = run_cli("recover", path, "-o", out)
    assert result.returncode == 1 and message in result.stderr
    assert "Traceback" not in result.stderr
    assert not out.exists() and not list(tmp_path.glob("fixed*"))


def test_recover_never_overwrites(tmp_path: Path, synth, episode) -> None:
    src = _truncated(tmp_path, synth, episode)
    out = tmp_path / "fixed.mcap"
    out.write_bytes(b"precious")
    with pytest.raises(LogError, match="never overwrites"):
        recover(src, out)
    assert out.read_bytes() == b"precious"


def test_recover_of_a_file_cut_inside_its_first_chunk_has_nothing_to_recover(
    tmp_path: Path, synth, episode
) -> None:
    src = tmp_path / "tiny.mcap"
    src.write_bytes(episode.path.read_bytes()[:3000])
    with pytest.raises(LogError, match="nothing to recover"):
        recover(src, tmp_path / "fixed.mcap")
    assert not list(tmp_path.glob("fixed*"))


def test_missing_file(tmp_path: Path, run_cli) -> None:
    result = run_cli("info", tmp_path / "nope.mcap")
    assert result.returncode != 0 and "Traceback" not in result.stderr


def test_a_damaged_chunk_is_detected_and_recover_keeps_the_others(
    tmp_path: Path, synth, episode
) -> None:
    from mcap.reader import make_reader

    from visclab.episode_log import CorruptLogError

    data = bytearray(episode.path.read_bytes())
    with open(episode.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    middle = chunks[len(chunks) // 2]
    data[middle.chunk_start_offset + middle.chunk_length - 200] ^= 0xFF  # one flipped byte
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))

    with pytest.raises(CorruptLogError, match="visclab recover"):
        list(EpisodeReader(damaged).jpeg_frames())
    report = recover(damaged, tmp_path / "fixed.mcap")
    assert report.damaged_chunk_spans_ns == [(middle.message_start_time, middle.message_end_time)]
    fixed = EpisodeReader(tmp_path / "fixed.mcap")
    kept = fixed.frame_indices()
    assert 0 < kept.size < 300 and kept[-1] == 299  # chunks after the damage are kept
    start, end = middle.message_start_time, middle.message_end_time
    assert fixed.events() == [e for e in episode.events if not start <= e.time_ns <= end]
    assert not any(start <= t <= end for t in fixed.frame_times_ns())
    assert inspect_log(tmp_path / "fixed.mcap").recovered


@pytest.mark.parametrize("case", ["garbage", "wrong_version"])
def test_view_save_of_a_bad_file_fails_and_writes_nothing(
    case: str, tmp_path: Path, synth, episode, run_cli
) -> None:
    make, _, message = CASES[case]
    path = make(tmp_path, synth, episode)
    out = tmp_path / "out.rrd"
    result = run_cli("view", path, "--save", out)
    assert result.returncode == 1 and message in result.stderr
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.glob("out*"))
