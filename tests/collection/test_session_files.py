"""session.json as a validated record, and the session's files on hostile or full disks."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from visclab.collection import CollectionError, record_session
from visclab.collection.session import SessionOptions
from visclab.collection.session_files import (
    LOG_TAIL_BYTES,
    MIN_FREE_BYTES,
    largest_episode_bytes,
)
from visclab.episode_log import EpisodeReader
from visclab.formats.errors import FormatError
from visclab.formats.session_record import SessionManifest, SessionManifestError

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"
SMALL = (160, 120)


def _quiet() -> Console:
    return Console(file=io.StringIO(), width=120)


def _record(out: Path, session_id: str, **options: object):
    options = {"only": ["water"], "repetitions": 1, **options}
    return record_session(
        SMOKE,
        SessionOptions(
            out=out,
            fast=True,
            yes=True,
            resolution=SMALL,
            console=_quiet(),
            session_id=session_id,
            **options,
        ),
    )


def _edit(session_dir: Path, change) -> None:
    path = session_dir / "session.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def _cli(*args: str, columns: int = 120) -> subprocess.CompletedProcess[str]:
    import os

    return subprocess.run(
        [sys.executable, "-c", "from visclab.cli import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "COLUMNS": str(columns)},
    )


# -- defect 1: paths in session.json and --resume stay inside the session -----------------


def test_an_episode_file_outside_the_session_is_refused_and_never_touched(tmp_path: Path) -> None:
    _record(tmp_path / "s", "trav")
    outside = tmp_path / "precious.mcap"
    outside.write_bytes(b"not yours")
    for bad in (str(outside), "../../precious.mcap", "episodes/../../precious.mcap"):
        _edit(
            tmp_path / "s" / "trav",
            lambda d, bad=bad: d["episodes"][0].update(file=bad, status="failed"),
        )
        with pytest.raises(SessionManifestError, match=r"session\.json: field episodes\[0\]\.file"):
            record_session(
                SMOKE,
                SessionOptions(
                    out=tmp_path / "s", fast=True, yes=True, console=_quiet(), resume="trav"
                ),
            )
        assert outside.read_bytes() == b"not yours"
    assert not (tmp_path / "s" / "trav" / "episodes" / "attic").exists()


def test_a_symlink_leading_out_of_the_session_is_refused(tmp_path: Path) -> None:
    result = _record(tmp_path, "link")
    outside = tmp_path / "elsewhere.mcap"
    outside.write_bytes(b"x")
    result.episodes[0].unlink()
    result.episodes[0].symlink_to(outside)
    with pytest.raises(SessionManifestError, match="resolves outside the session folder"):
        SessionManifest.load(tmp_path / "link")


@pytest.mark.parametrize("resume", ["../elsewhere", "a/b", "/tmp", "..", "ok\n"])
def test_resume_takes_only_a_plain_session_id(tmp_path: Path, resume: str) -> None:
    (tmp_path / "out").mkdir()
    _record(tmp_path, "elsewhere")  # a real session one level up: must not be reached
    with pytest.raises(CollectionError, match="a session id must be one folder name"):
        record_session(
            SMOKE,
            SessionOptions(
                out=tmp_path / "out", fast=True, yes=True, console=_quiet(), resume=resume
            ),
        )


# -- the record: wrong types, non-finite numbers, unknown statuses ------------------------


@pytest.mark.parametrize(
    ("change", "field", "value"),
    [
        (lambda d: d["episodes"][0].update(status="done"), "episodes[0].status", "'done'"),
        (lambda d: d["episodes"][0].update(repetition="0"), "episodes[0].repetition", "'0'"),
        (lambda d: d.update(resolution=[160, -1]), "resolution[1]", "-1"),
        (
            lambda d: d["episodes"][0]["summary"].update(fps=float("inf")),
            "episodes[0].summary.fps",
            "inf",
        ),
        (
            lambda d: d["episodes"][0]["summary"].update(duration_s=float("nan")),
            "episodes[0].summary.duration_s",
            "nan",
        ),
        (lambda d: d.update(session_id="x\n"), "session_id", "'x\\n'"),
    ],
)
def test_a_bad_field_is_one_error_naming_file_field_and_value(
    tmp_path: Path, change, field: str, value: str
) -> None:
    _record(tmp_path, "typed")
    _edit(tmp_path / "typed", change)
    with pytest.raises(SessionManifestError) as caught:
        SessionManifest.load(tmp_path / "typed")
    message = str(caught.value)
    assert str(tmp_path / "typed" / "session.json") in message
    assert f"field {field} = {value}" in message
    assert "\n" not in message.replace("\\n", "")


def test_session_json_round_trips_through_the_record(tmp_path: Path) -> None:
    _record(tmp_path, "rt")
    manifest = SessionManifest.load(tmp_path / "rt")
    before = json.loads((tmp_path / "rt" / "session.json").read_text())
    manifest.save()
    after = json.loads((tmp_path / "rt" / "session.json").read_text())
    before.pop("updated"), after.pop("updated")
    assert before == after
    assert manifest.entries[0].summary is not None and manifest.entries[0].summary.frames > 150


# -- defect 5: --session-id must match as a whole ------------------------------------------


def test_a_session_id_with_a_newline_is_refused(tmp_path: Path) -> None:
    with pytest.raises(CollectionError, match="a session id must be one folder name"):
        _record(tmp_path, "water\n")
    assert list(tmp_path.iterdir()) == []


# -- defect 7: a disk that fills mid-episode ----------------------------------------------


def test_disk_full_mid_episode_fails_it_and_closes_the_session(
    small_disk, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real full disk (tmpfs): another writer fills it just before the second episode."""
    import visclab.collection.session_runner as loop

    disk = small_disk(24 * 1024 * 1024)
    checked = []

    def fill_before_second(manifest: SessionManifest) -> None:
        checked.append(manifest)
        if len(checked) == 2:  # leave half an episode free
            free = shutil.disk_usage(disk).free
            with open(disk / "filler", "wb") as filler:
                filler.write(b"\0" * (free - 1024 * 1024))

    monkeypatch.setattr(loop, "check_free_space", fill_before_second)
    with pytest.raises(CollectionError) as caught:
        record_session(
            SMOKE,
            SessionOptions(
                out=disk, fast=True, yes=True, resolution=SMALL, console=_quiet(), session_id="full"
            ),
        )
    message = str(caught.value)
    assert message.startswith("stopped: disk full while writing water_001")
    assert "bug" not in message and "--resume full" in message
    manifest = json.loads((disk / "full" / "session.json").read_text())
    assert [e["status"] for e in manifest["episodes"]] == [
        "recorded",
        "failed",
        "pending",
        "pending",
    ]
    assert manifest["episodes"][1]["reason"].startswith("disk full")
    assert manifest["runs"][-1]["finished"] and manifest["runs"][-1]["statuses"]["failed"] == 1
    assert EpisodeReader(disk / "full" / "episodes" / "water_000.mcap").frame_count > 150


def test_resume_free_space_check_counts_a_failed_attempt(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _record(tmp_path, "space")
    log = tmp_path / "space" / "episodes" / "water_000.mcap"
    size = log.stat().st_size
    log.rename(log.with_name("water_000.mcap.partial"))  # as a failed attempt leaves it
    _edit(tmp_path / "space", lambda d: d["episodes"][0].update(status="failed", summary=None))
    manifest = SessionManifest.load(tmp_path / "space")
    assert largest_episode_bytes(manifest) == size
    usage = shutil.disk_usage(tmp_path)
    free = MIN_FREE_BYTES + size  # enough without the attempt, too little with it
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage._replace(free=free))
    with pytest.raises(CollectionError, match=r"MB free.*--resume space"):
        record_session(
            SMOKE,
            SessionOptions(out=tmp_path, fast=True, yes=True, console=_quiet(), resume="space"),
        )


# -- defect 8: record --resume on a read-only filesystem ----------------------------------


def test_resume_on_a_read_only_filesystem_is_one_message(small_disk, read_only) -> None:
    disk = small_disk(24 * 1024 * 1024)
    _record(disk, "ro")
    _edit(disk / "ro", lambda d: d["episodes"][0].update(status="failed"))
    read_only(disk)
    run = _cli("record", str(SMOKE), "--out", str(disk), "--resume", "ro", "--fast", "--yes")
    assert run.returncode == 1, run.stdout + run.stderr
    assert "Traceback" not in run.stderr
    assert "read-only" in run.stderr and run.stderr.count("\n") == 1


# -- defect 10: the sessions listing --------------------------------------------------------


def test_sessions_lists_a_wrong_type_manifest_as_a_row_and_never_cuts_ids(
    tmp_path: Path,
) -> None:
    long_id = "20250101T000000Z-classification-5-fluids-pilot"
    _record(tmp_path, long_id)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "session.json").write_text("[1, 2]")
    for columns in (80, 100):
        run = _cli("sessions", "--out", str(tmp_path), columns=columns)
        assert run.returncode == 0, run.stderr
        assert long_id in run.stdout, run.stdout
        assert "broken" in run.stdout and "JSON list" in run.stdout.replace("\n", " ")
    only_broken = tmp_path / "only-broken"
    (only_broken / "broken").mkdir(parents=True)
    (only_broken / "broken" / "session.json").write_text("[1, 2]")
    run = _cli("sessions", "--out", str(only_broken), columns=80)  # every row is an error row
    assert run.returncode == 0 and "Traceback" not in run.stderr, run.stderr
    assert "broken" in run.stdout


# -- defect 12: killed after the rename, before session.json was updated -------------------


def test_a_complete_log_left_pending_is_kept_on_resume(tmp_path: Path) -> None:
    result = _record(tmp_path, "kill", repetitions=2)
    first = result.episodes[0]
    content = first.read_bytes()
    _edit(
        tmp_path / "kill",
        lambda d: [e.update(status="pending", summary=None) for e in d["episodes"]],
    )
    (tmp_path / "kill" / "episodes" / "water_001.mcap").unlink()  # this one was not finished
    done = record_session(
        SMOKE, SessionOptions(out=tmp_path, fast=True, yes=True, console=_quiet(), resume="kill")
    )
    assert done.complete
    assert first.read_bytes() == content
    assert not (tmp_path / "kill" / "episodes" / "attic").exists()
    entry = SessionManifest.load(tmp_path / "kill").entry("water_000")
    assert entry.reason is not None and "kept on resume" in entry.reason
    assert entry.summary is not None and entry.summary.log_status == "complete"


# -- defect 15: a label that cannot be computed leaves nothing behind ----------------------


def test_an_infinite_viscosity_leaves_no_session_folder(tmp_path: Path) -> None:
    protocol = tmp_path / "inf.yaml"
    protocol.write_text(
        SMOKE.read_text().replace("fluid: water", "fluid: water\n    viscosity_cp: .inf", 1)
    )
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(FormatError):
        record_session(
            protocol,
            SessionOptions(out=out, fast=True, yes=True, console=_quiet(), session_id="inf"),
        )
    assert list(out.iterdir()) == []


# -- hostile pass: recorded logs deleted or swapped, sessions copied or renamed -----------


def test_a_deleted_recorded_log_is_listed_missing_and_recorded_again_on_resume(
    tmp_path: Path,
) -> None:
    result = _record(tmp_path, "gone", repetitions=2)
    kept, deleted = result.episodes
    content = kept.read_bytes()
    deleted.unlink()
    listing = _cli("sessions", "--out", str(tmp_path), columns=200)
    assert listing.returncode == 0, listing.stderr
    assert "1/2" in listing.stdout and "1 log missing" in listing.stdout, listing.stdout
    console = _quiet()
    again = record_session(
        SMOKE, SessionOptions(out=tmp_path, fast=True, yes=True, console=console, resume="gone")
    )
    assert again.complete and deleted.is_file() and kept.read_bytes() == content
    assert "water_001: recorded, but its log" in console.file.getvalue()  # type: ignore[attr-defined]
    entry = SessionManifest.load(tmp_path / "gone").entry("water_001")
    assert [(a.status, a.file) for a in entry.attempts] == [("recorded", None)]
    assert "missing" in (entry.attempts[0].reason or "")


def test_a_swapped_recorded_log_stops_the_resume_and_is_never_overwritten(
    tmp_path: Path,
) -> None:
    result = _record(tmp_path, "swap", repetitions=2)
    first, second = result.episodes
    assert first.stat().st_size != second.stat().st_size
    shutil.copyfile(second, first)
    run = _cli("record", str(SMOKE), "--out", str(tmp_path), "--fast", "--yes", "--resume", "swap")
    assert run.returncode == 1 and run.stderr.count("\n") == 1, run.stderr
    assert str(first) in run.stderr and "replaced or changed" in run.stderr
    assert first.read_bytes() == second.read_bytes()
    assert not (tmp_path / "swap" / "episodes" / "attic").exists()
    listing = _cli("sessions", "--out", str(tmp_path), columns=200)
    assert "1/2" in listing.stdout and "1 log changed" in listing.stdout, listing.stdout
    first.rename(tmp_path / "set-aside.mcap")  # what the message says: then it is redone
    again = record_session(
        SMOKE,
        SessionOptions(out=tmp_path, fast=True, yes=True, console=_quiet(), resume="swap"),
    )
    assert again.complete and (tmp_path / "set-aside.mcap").read_bytes() == second.read_bytes()


def test_another_log_of_the_very_same_size_stops_the_resume(tmp_path: Path) -> None:
    """The size check alone would pass it: the recorded end (tail_sha256) does not."""
    result = _record(tmp_path, "same", repetitions=2)
    first, second = result.episodes
    size = first.stat().st_size
    other = second.read_bytes()
    other = other[:size] if len(other) >= size else other + bytes(size - len(other))
    original = first.read_bytes()
    first.write_bytes(other)
    assert first.stat().st_size == size
    run = _cli("record", str(SMOKE), "--out", str(tmp_path), "--fast", "--yes", "--resume", "same")
    assert run.returncode == 1 and run.stderr.count("\n") == 1, run.stderr
    assert str(first) in run.stderr and "has the recorded size" in run.stderr, run.stderr
    assert first.read_bytes() == other and not (tmp_path / "same" / "episodes" / "attic").exists()
    listing = _cli("sessions", "--out", str(tmp_path), columns=200)
    assert "1/2" in listing.stdout and "1 log changed" in listing.stdout, listing.stdout
    first.write_bytes(original)  # restored: the resume accepts it and records nothing
    again = record_session(
        SMOKE,
        SessionOptions(out=tmp_path, fast=True, yes=True, console=_quiet(), resume="same"),
    )
    assert again.complete and first.read_bytes() == original


@pytest.fixture(scope="module")
def recorded_session(tmp_path_factory: pytest.TempPathFactory) -> SessionManifest:
    out = tmp_path_factory.mktemp("tail")
    _record(out, "tail")
    return SessionManifest.load(out / "tail")


@settings(max_examples=40, deadline=None)
@given(from_end=st.integers(1, LOG_TAIL_BYTES), flip=st.integers(1, 255))
def test_any_byte_changed_in_a_logs_last_64_kib_is_seen(
    recorded_session: SessionManifest, from_end: int, flip: int
) -> None:
    from visclab.collection.resume import check_recorded_logs

    (entry,) = recorded_session.entries
    path = recorded_session.episode_path(entry.stem)
    content = path.read_bytes()
    assert check_recorded_logs(recorded_session).changed == []
    at = max(len(content) - from_end, 0)
    changed = bytearray(content)
    changed[at] ^= flip
    path.write_bytes(bytes(changed))
    try:
        logs = check_recorded_logs(recorded_session)
    finally:
        path.write_bytes(content)
    assert [c.stem for c in logs.changed] == [entry.stem] and logs.missing == []
    assert "ends in other bytes" in logs.changed[0].difference


def test_sessions_rows_are_folder_names_and_a_foreign_id_is_flagged_and_not_resumed(
    tmp_path: Path,
) -> None:
    _record(tmp_path, "s1")
    shutil.copytree(tmp_path / "s1", tmp_path / "bak")
    shutil.copytree(tmp_path / "s1", tmp_path / "edited")
    _edit(tmp_path / "edited", lambda d: d.update(session_id="other"))
    listing = _cli("sessions", "--out", str(tmp_path), columns=200)
    assert listing.returncode == 0, listing.stderr
    rows = {line.split("│")[1].strip(): line for line in listing.stdout.splitlines() if "│" in line}
    assert {"s1", "bak", "edited"} <= set(rows), listing.stdout
    assert "says id s1" in rows["bak"] and "says id other" in rows["edited"]
    assert "says id" not in rows["s1"]
    for folder, inside in (("bak", "s1"), ("edited", "other")):
        with pytest.raises(CollectionError, match=f"says session_id '{inside}', not '{folder}'"):
            record_session(
                SMOKE, SessionOptions(out=tmp_path, fast=True, console=_quiet(), resume=folder)
            )


def test_a_new_session_never_writes_into_a_folder_holding_the_users_files(tmp_path: Path) -> None:
    """Issue 38 item 4: ``--session-id mine`` over ``sx/mine/protocol.yaml`` (the user's
    own) overwrote it: only ``session.json`` was checked."""
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "protocol.yaml").write_text("# the user's own protocol\n")
    with pytest.raises(FormatError, match=r"mine already exists and holds files.*protocol\.yaml"):
        record_session(
            SMOKE,
            SessionOptions(
                out=tmp_path,
                fast=True,
                yes=True,
                resolution=(160, 120),
                session_id="mine",
                console=Console(file=io.StringIO()),
            ),
        )
    assert (folder / "protocol.yaml").read_text() == "# the user's own protocol\n"
    assert sorted(p.name for p in folder.iterdir()) == ["protocol.yaml"]


@pytest.fixture(scope="module")
def paths_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recorded smoke session, copied by each test that edits it."""
    out = tmp_path_factory.mktemp("paths")
    record_session(
        SMOKE,
        SessionOptions(
            out=out,
            fast=True,
            yes=True,
            resolution=(160, 120),
            session_id="s",
            console=Console(file=io.StringIO()),
        ),
    )
    return out / "s"


def _failed_with_file(recorded: Path, tmp_path: Path, file: str) -> Path:
    """A copy of ``recorded`` whose first episode is failed and names ``file``."""
    session = tmp_path / "s"
    shutil.copytree(recorded, session)
    manifest = json.loads((session / "session.json").read_text())
    entry = manifest["episodes"][0]
    entry["status"], entry["reason"], entry["file"] = "failed", "a fault", file
    (session / "session.json").write_text(json.dumps(manifest))
    return session


def _resume(out: Path) -> None:
    record_session(
        SMOKE,
        SessionOptions(
            out=out, fast=True, yes=True, resume="s", console=Console(file=io.StringIO())
        ),
    )


@pytest.mark.parametrize(
    "file", ["protocol.yaml", "session.json", "episodes/water_001.mcap", "episodes/x.mcap"]
)
def test_a_path_in_session_json_names_only_its_own_kind_of_file(
    paths_session: Path, tmp_path: Path, file: str
) -> None:
    """Issue 38 item 5: an entry naming protocol.yaml got an MCAP written over it on resume,
    one naming session.json moved the manifest to the attic, one naming another entry's
    log moved that log away under the wrong name."""
    session = _failed_with_file(paths_session, tmp_path, file)
    before = {p.relative_to(session): p.read_bytes() for p in session.rglob("*") if p.is_file()}
    with pytest.raises(
        SessionManifestError, match=r"episodes\[0\]\.file.*episodes/water_000\.mcap"
    ):
        _resume(tmp_path)
    after = {p.relative_to(session): p.read_bytes() for p in session.rglob("*") if p.is_file()}
    assert after == before


def test_an_attic_that_is_a_symlink_is_refused_and_nothing_leaves_the_session(
    paths_session: Path, tmp_path: Path
) -> None:
    """Issue 38 item 5: a symlinked ``episodes/attic`` moved the failed log out of it."""
    session = _failed_with_file(paths_session, tmp_path, "episodes/water_000.mcap")
    outside = tmp_path / "outside"
    outside.mkdir()
    (session / "episodes" / "attic").symlink_to(outside)
    with pytest.raises(CollectionError, match="attic"):
        _resume(tmp_path)
    assert list(outside.iterdir()) == []
    assert (session / "episodes" / "water_000.mcap").is_file()
