"""Foreign files, symlink loops, read-only destinations, damaged CRCs; and properties of
the reader and ``recover`` on every truncation and on random byte flips."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

from visclab.episode_log import EpisodeReader, LogError, NotEpisodeLogError, inspect_log, recover


def _foreign(path: Path) -> Path:
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/other", "json", schema)
        writer.add_message(channel, log_time=1, publish_time=1, data=b"{}")
        writer.finish()
    return path


def _flip_in_middle_chunk(src: Path, dst: Path) -> Path:
    data = bytearray(src.read_bytes())
    with open(src, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    middle = chunks[len(chunks) // 2]
    data[middle.chunk_start_offset + middle.chunk_length - 200] ^= 0xFF
    dst.write_bytes(bytes(data))
    return dst


# -- defect 13: recover ------------------------------------------------------------------


def test_recover_refuses_a_foreign_mcap_and_writes_nothing(tmp_path: Path, run_cli) -> None:
    foreign = _foreign(tmp_path / "foreign.mcap")
    with pytest.raises(NotEpisodeLogError, match="not a visclab episode log"):
        recover(foreign, tmp_path / "fixed.mcap")
    result = run_cli("recover", foreign, "-o", tmp_path / "fixed.mcap")
    assert result.returncode == 1 and "not a visclab episode log" in result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign.mcap"]


def test_recover_of_a_symlink_loop_is_a_message(tmp_path: Path, run_cli) -> None:
    loop = tmp_path / "loop.mcap"
    loop.symlink_to(loop)
    result = run_cli("recover", loop, "-o", tmp_path / "fixed.mcap")
    assert result.returncode == 1, result.stderr
    assert "symlink" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "fixed.mcap").exists()


# -- defect 8: read-only destinations ----------------------------------------------------


def test_recover_and_view_save_to_a_read_only_filesystem(
    episode, small_disk, read_only, run_cli
) -> None:
    disk = read_only(small_disk(1024 * 1024))
    for args in (
        ("recover", episode.path, "-o", disk / "fixed.mcap"),
        ("view", episode.path, "--save", disk / "out.rrd"),
    ):
        result = run_cli(*args)
        assert result.returncode == 1, result.stderr
        assert "read-only" in result.stderr and "Traceback" not in result.stderr
        assert result.stderr.count("\n") == 1, result.stderr
    assert list(disk.iterdir()) == []


# -- defect 11: info -----------------------------------------------------------------------


def test_info_checks_chunk_crcs(tmp_path: Path, episode, run_cli) -> None:
    damaged = _flip_in_middle_chunk(episode.path, tmp_path / "damaged.mcap")
    summary = inspect_log(damaged)
    assert summary.damaged_chunks == 1
    result = run_cli("info", damaged)
    assert "DAMAGED" in result.stdout and "complete" not in result.stdout.split("file")[-1]
    good = run_cli("info", episode.path)
    assert "every chunk matches" in good.stdout
    assert json.loads(run_cli("info", damaged, "--json").stdout)[0]["damaged_chunks"] == 1


def test_info_json_of_a_folder_lists_every_log_with_errors(
    tmp_path: Path, episode, run_cli
) -> None:
    folder = tmp_path / "logs"
    folder.mkdir()
    shutil.copy(episode.path, folder / "a_good.mcap")
    (folder / "b_bad.mcap").write_bytes(b"garbage" * 10)
    result = run_cli("info", folder, "--json")
    assert result.returncode == 1
    entries = json.loads(result.stdout)
    assert [Path(e["path"]).name for e in entries] == ["a_good.mcap", "b_bad.mcap"]
    assert "error" not in entries[0] and entries[0]["frames"] == 300
    assert "not an MCAP file" in entries[1]["error"]


# -- properties: truncation at every offset, random byte flips --------------------------


class _LogBytes(bytes):
    def __repr__(self) -> str:  # hypothesis prints its arguments on failure
        return f"<small episode log, {len(self)} bytes>"


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory, synth) -> bytes:
    path = tmp_path_factory.mktemp("small") / "small.mcap"
    return _LogBytes(synth.write_episode(path, n_frames=4, n_states=12).path.read_bytes())


def _outcome(path: Path, out: Path) -> None:
    """Read, inspect and recover ``path``: each either works or raises a LogError."""
    for attempt in (lambda: EpisodeReader(path).frame_count, lambda: inspect_log(path)):
        try:
            attempt()
        except LogError as error:
            assert str(error) and "\n" not in str(error)
    try:
        report = recover(path, out)
    except LogError as error:
        assert str(error)
        assert not out.exists()
    else:
        assert report.messages_recovered > 0
        EpisodeReader(out)  # what recover writes is always a readable log
        out.unlink()


def test_truncation_at_every_offset_is_an_error_or_a_readable_log(
    tmp_path: Path, small_log: bytes
) -> None:
    path, out = tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    # with the robot description, /tf (issue 14), /camera/timing and format 3's one topic per
    # robot quantity (issue 43)
    assert len(small_log) < 80_000
    for size in range(0, len(small_log) + 1, 8):
        path.write_bytes(small_log[:size])
        _outcome(path, out)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    flips=st.lists(
        st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=4
    ),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
def test_random_byte_flips_are_an_error_or_a_readable_log(
    tmp_path: Path, small_log: bytes, flips: list[tuple[float, int]], cut: float | None
) -> None:
    data = bytearray(small_log)
    for where, mask in flips:
        data[int(where * len(data))] ^= mask
    if cut is not None:
        data = data[: int(cut * len(data))]
    path, out = tmp_path / "flipped.mcap", tmp_path / "fixed.mcap"
    path.write_bytes(bytes(data))
    out.unlink(missing_ok=True)
    _outcome(path, out)


def test_recover_never_writes_a_log_whose_episode_metadata_is_damaged(
    tmp_path: Path, small_log: bytes
) -> None:
    """A flipped byte in the metadata record's format version (found by the property test
    above): recover copied it, and its output did not open."""
    key = b"log_format_version"
    where = small_log.index(key) + len(key) + 4  # the value, after its u32 length
    data = bytearray(small_log)
    data[where] ^= 0x10
    path, out = tmp_path / "flipped.mcap", tmp_path / "fixed.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(LogError, match="cannot be repaired into a readable log"):
        recover(path, out)
    assert not out.exists() and not list(tmp_path.glob("*.partial"))


# -- numbers in the episode metadata: edited or damaged -----------------------------------

_NUMBER_FIELDS = (
    "viscosity_cp",
    "density_kg_m3",
    "concentration_percent",
    "temperature_c",
    "camera_fps",
    "repetition",
)
_NUMBER_TEXTS = st.one_of(
    st.floats().map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(["nan", "NaN", "inf", "-inf", "infinity", "1e400", "-1e400", "1e-400"]),
    st.text(max_size=12),
)


@settings(max_examples=300, deadline=None)
@given(field=st.sampled_from(_NUMBER_FIELDS), text=_NUMBER_TEXTS)
def test_the_metadata_parser_gives_finite_numbers_in_range_or_one_error(
    synth, field: str, text: str
) -> None:
    from visclab.episode_log import CorruptLogError
    from visclab.episode_log.summary import parse_metadata
    from visclab.formats.log_schema import MAX_CAMERA_FPS, MAX_DENSITY_KG_M3, TEMPERATURE_RANGE_C

    record = {**synth.metadata().to_record(), "camera_fps": "30.0", field: text}
    try:
        meta = parse_metadata("edited.mcap", record)
    except CorruptLogError as error:
        message = str(error)
        assert f"{field} = {text!r}" in message and "edited or is damaged" in message
        return
    json.dumps({f: getattr(meta, f) for f in _NUMBER_FIELDS}, allow_nan=False)
    assert meta.repetition >= 0
    assert 0 < meta.density_kg_m3 <= MAX_DENSITY_KG_M3
    assert 0 <= meta.concentration_percent <= 100
    assert TEMPERATURE_RANGE_C[0] <= meta.temperature_c <= TEMPERATURE_RANGE_C[1]
    assert 0 < meta.camera_fps <= MAX_CAMERA_FPS


def _refuse_constant(name: str) -> None:
    raise AssertionError(f"{name} is not JSON")


@pytest.mark.parametrize(
    ("field", "text"),
    [("viscosity_cp", "nan"), ("viscosity_cp", "1e400"), ("camera_fps", "nan")],
)
def test_info_json_of_an_edited_non_finite_number_is_valid_json(
    tmp_path: Path, episode, synth, run_cli, field: str, text: str
) -> None:
    edited = synth.edit_metadata(episode.path, tmp_path / "edited.mcap", **{field: text})
    result = run_cli("info", edited, "--json")
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    [entry] = json.loads(result.stdout, parse_constant=_refuse_constant)
    assert f"{field} = {text!r}" in entry["error"] and "edited or is damaged" in entry["error"]
    assert "labels" not in entry


def test_the_writer_refuses_metadata_its_readers_would_refuse(tmp_path: Path, synth) -> None:
    from visclab.episode_log import EpisodeWriter

    meta = synth.metadata()
    meta.viscosity_cp = float("nan")
    with pytest.raises(LogError, match=r"viscosity_cp = 'nan' \(not a finite number\)"):
        EpisodeWriter(tmp_path / "a.mcap", meta)
    assert list(tmp_path.iterdir()) == []


def test_recover_into_a_file_that_is_not_a_folder_says_so(tmp_path: Path, episode, run_cli) -> None:
    (tmp_path / "somefile").write_text("not a folder")
    result = run_cli("recover", episode.path, "-o", tmp_path / "somefile" / "x.mcap")
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert f"{tmp_path / 'somefile'} is not a folder" in result.stderr
    assert "does not exist" not in result.stderr
    result = run_cli("recover", episode.path, "-o", tmp_path / "missing" / "x.mcap")
    assert f"folder {tmp_path / 'missing'} does not exist" in result.stderr
    assert (tmp_path / "somefile").read_text() == "not a folder"


def test_info_on_a_symlink_loop_says_it_is_a_loop(tmp_path: Path, run_cli) -> None:
    """Issue 38 item 12: a symlink loop given to ``info`` was reported as "does not exist"."""
    loop = tmp_path / "loop.mcap"
    loop.symlink_to(loop)
    result = run_cli("info", loop)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "symlink loop" in result.stderr and "does not exist" not in result.stderr
