"""Whole sessions in the simulated lab: logs, labels, manifest, resume, faults."""

from __future__ import annotations

import errno
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console

from visclab.collection import CollectionError, SessionResult, load_protocol, record_session
from visclab.collection.labels import sample_label
from visclab.collection.session import SessionOptions
from visclab.episode_log import EpisodeReader, inspect_log
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import PHASE_EVENTS, TOPIC_CALIBRATION

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"
SMALL = (160, 120)


def _console() -> Console:
    return Console(file=io.StringIO(), width=120)


def _record(out: Path, **options: Any) -> SessionResult:
    """The smoke protocol in the simulated lab, small, fast, no prompts, into ``out``."""
    return record_session(
        SMOKE,
        SessionOptions(
            out=out, fast=True, yes=True, resolution=SMALL, console=_console(), **options
        ),
    )


def test_full_smoke_session_gives_four_valid_logs_with_protocol_labels(tmp_path: Path) -> None:
    console = _console()
    result = record_session(
        SMOKE,
        SessionOptions(
            out=tmp_path,
            fast=True,
            yes=True,
            resolution=SMALL,
            console=console,
            session_id="smoke-1",
        ),
    )
    protocol = load_protocol(SMOKE)
    assert result.complete
    assert [p.name for p in result.episodes] == [
        "water_000.mcap",
        "water_001.mcap",
        "dish_soap_000.mcap",
        "dish_soap_001.mcap",
    ]
    manifest = json.loads((tmp_path / "smoke-1" / "session.json").read_text())
    assert manifest["protocol"]["sha256"] == protocol.sha256
    assert (tmp_path / "smoke-1" / "protocol.yaml").read_text() == SMOKE.read_text()
    assert [e["status"] for e in manifest["episodes"]] == ["recorded"] * 4
    for path in result.episodes:
        reader = EpisodeReader(path)
        meta = reader.metadata
        label = sample_label(protocol.sample(meta.sample), protocol.seed)
        assert meta.fluid_class == label.fluid_class
        assert meta.viscosity_cp == pytest.approx(label.viscosity_cp)
        assert meta.viscosity_provenance == label.provenance
        assert meta.protocol_sha256 == protocol.sha256
        assert meta.session_id == "smoke-1"
        assert (meta.robot_backend, meta.camera_backend) == ("sim", "sim")
        assert reader.protocol_yaml == SMOKE.read_text()
        names = [e.name for e in reader.events()]
        assert names == list(PHASE_EVENTS)
        # Frames: every 1/30 s from the episode start, frame 0 included, none dropped.
        indices = reader.frame_indices()
        assert indices[0] == 0 and np.all(np.diff(indices) == 1)
        times = reader.frame_times_ns()
        assert np.allclose(np.diff(times), 1e9 / 30, atol=1)
        push_end = reader.event_time_ns("push_end")
        assert np.sum(times >= push_end) >= 150
        state = reader.robot_state()
        assert np.allclose(np.diff(state.time_ns), 1e7)
        # The push end was detected where the measured hand stopped, ~0.3 m from the start.
        at_end = np.searchsorted(state.time_ns, push_end)
        travel = state.ee_position_m[at_end, 0] - state.ee_position_m[0, 0]
        assert travel == pytest.approx(0.30, abs=0.005)
        assert state.ee_speed_m_s()[at_end] < protocol.motion.push_end_speed_m_s * 1.5
        assert reader.message_count(TOPIC_CALIBRATION) == 1
        assert reader.fluid_surface() is not None
        summary = inspect_log(path)
        assert summary.warnings == [] and summary.dropped_frames == 0
    # different repetitions are different episodes (nuisances seeded per repetition)
    a, b = (next(EpisodeReader(p).frames()).image for p in result.episodes[:2])
    assert a.shape == (120, 160, 3) and not np.array_equal(a, b)
    assert "4 recorded" in console.file.getvalue()


def test_only_and_repetitions_and_resume_skip_recorded(tmp_path: Path) -> None:
    first = _record(
        tmp_path,
        only=["dish_soap"],
        repetitions=1,
        session_id="pilot",
    )
    assert first.statuses == {"dish_soap_000": "recorded"}
    before = first.episodes[0].stat().st_mtime_ns
    again = record_session(
        SMOKE,
        SessionOptions(out=tmp_path, fast=True, yes=True, console=_console(), resume="pilot"),
    )
    assert again.statuses == {"dish_soap_000": "recorded"}
    assert first.episodes[0].stat().st_mtime_ns == before  # skipped, not re-recorded
    with pytest.raises(FormatError, match="already exists"):
        record_session(
            SMOKE,
            SessionOptions(
                out=tmp_path, fast=True, yes=True, console=_console(), session_id="pilot"
            ),
        )
    with pytest.raises(CollectionError, match="--repetitions 3 does not match the plan"):
        record_session(
            SMOKE,
            SessionOptions(
                out=tmp_path, fast=True, console=_console(), resume="pilot", repetitions=3
            ),
        )
    same = record_session(
        SMOKE,
        SessionOptions(
            out=tmp_path,
            fast=True,
            console=_console(),
            resume="pilot",
            repetitions=1,
            only=["dish_soap"],
        ),
    )  # the plan it has: accepted
    assert same.statuses == {"dish_soap_000": "recorded"}
    with pytest.raises(CollectionError, match="records at 160x120"):
        record_session(
            SMOKE,
            SessionOptions(
                out=tmp_path, fast=True, console=_console(), resume="pilot", resolution=(320, 240)
            ),
        )
    changed = tmp_path / "changed.yaml"
    changed.write_text(SMOKE.read_text().replace("seed: 0", "seed: 1"))
    with pytest.raises(CollectionError, match="differs from the one session pilot"):
        record_session(
            changed, SessionOptions(out=tmp_path, fast=True, console=_console(), resume="pilot")
        )
    with pytest.raises(FormatError, match="no session at"):
        record_session(
            SMOKE, SessionOptions(out=tmp_path, fast=True, console=_console(), resume="nope")
        )


def test_bad_backend_combinations_are_refused_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(CollectionError, match="--robot franky:<host>"):
        record_session(SMOKE, SessionOptions(robot="franky", out=tmp_path, console=_console()))
    with pytest.raises(CollectionError, match="--fast needs"):
        record_session(
            SMOKE, SessionOptions(camera="opencv:0", fast=True, out=tmp_path, console=_console())
        )
    with pytest.raises(CollectionError, match="unknown camera"):
        record_session(SMOKE, SessionOptions(camera="webcam", out=tmp_path, console=_console()))
    with pytest.raises(CollectionError, match="unknown robot"):
        record_session(SMOKE, SessionOptions(robot="ur5", out=tmp_path, console=_console()))
    assert list(tmp_path.iterdir()) == []


def test_a_camera_that_cannot_open_leaves_no_session_folder(tmp_path: Path) -> None:
    not_a_video = tmp_path / "notes.avi"
    not_a_video.write_text("not a video")
    out = tmp_path / "sessions"
    out.mkdir()
    with pytest.raises(CollectionError, match="neither a device index"):
        record_session(
            SMOKE,
            SessionOptions(camera=f"opencv:{tmp_path / 'gone.avi'}", out=out, console=_console()),
        )
    with pytest.raises(CollectionError, match="OpenCV cannot open camera"):
        record_session(
            SMOKE, SessionOptions(camera=f"opencv:{not_a_video}", out=out, console=_console())
        )
    assert list(out.iterdir()) == []


class _FakeDisk:
    """A disk of ``capacity_bytes`` shared by every file the log writer opens: the
    lowest seam where a full disk shows (``write`` raising ENOSPC)."""

    def __init__(self, capacity_bytes: int) -> None:
        self.capacity_bytes = capacity_bytes
        self.used_bytes = 0

    def open(self, path: object, mode: str = "r", *args: object, **kwargs: object):
        disk, stream = self, open(path, mode, *args, **kwargs)  # noqa: SIM115

        class QuotaFile:
            def write(self, data: bytes) -> int:
                if disk.used_bytes + len(data) > disk.capacity_bytes:
                    raise OSError(errno.ENOSPC, "No space left on device")
                disk.used_bytes += len(data)
                return stream.write(data)

            def __getattr__(self, name: str) -> object:
                return getattr(stream, name)

        return QuotaFile()


def test_disk_full_stops_cleanly_and_keeps_earlier_episodes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import visclab.episode_log.writer as writer_module

    probe = _record(
        tmp_path,
        only=["water"],
        repetitions=1,
        session_id="p",
    )
    episode_bytes = probe.episodes[0].stat().st_size
    disk = _FakeDisk(capacity_bytes=int(2.5 * episode_bytes))
    monkeypatch.setattr(writer_module, "open", disk.open, raising=False)
    with pytest.raises(CollectionError, match="No space left on device") as caught:
        _record(
            tmp_path,
            session_id="full",
        )
    assert "--resume full" in str(caught.value)
    manifest = json.loads((tmp_path / "full" / "session.json").read_text())
    statuses = [e["status"] for e in manifest["episodes"]]
    assert statuses == ["recorded", "recorded", "failed", "pending"]
    assert "No space left on device" in manifest["episodes"][2]["reason"]
    for name in ("water_000.mcap", "water_001.mcap"):
        assert EpisodeReader(tmp_path / "full" / "episodes" / name).frame_count > 150
    partial = tmp_path / "full" / "episodes" / "dish_soap_000.mcap.partial"
    assert partial.exists() and inspect_log(partial).frames > 0
    # Space freed: resume moves the partial aside and finishes the session.
    monkeypatch.undo()
    done = record_session(
        SMOKE,
        SessionOptions(out=tmp_path, fast=True, yes=True, console=_console(), resume="full"),
    )
    assert done.complete
    attic = sorted(p.name for p in (tmp_path / "full" / "episodes" / "attic").iterdir())
    assert attic == ["dish_soap_000.attempt1-failed.mcap.partial"]


def test_live_view_to_rrd_file_does_not_disturb_recording(tmp_path: Path) -> None:
    folder = tmp_path / "live"
    result = _record(
        tmp_path,
        only=["water"],
        repetitions=1,
        live=folder,
        session_id="s",
    )
    assert result.complete
    assert EpisodeReader(result.episodes[0]).frame_count > 150
    rrd = folder / "s_water_000.rrd"  # one recording per episode, named by its id
    assert rrd.stat().st_size > 10_000

    from rerun.chunk import RrdReader

    entities = {chunk.entity_path for chunk in RrdReader(str(rrd)).stream()}
    assert {"/camera/color", "/plots/ee/position_m", "/episode/events"} <= entities


@pytest.mark.parametrize(
    ("fault", "reason"),
    [
        ({"kind": "weak_grasp", "value": -1.0, "sample": "water"}, "friction_coefficient"),
        ({"kind": "wrong_fill", "value": 5.0, "repetitions": [1]}, "fill"),
    ],
)
def test_a_sim_fault_the_lab_refuses_stops_before_anything_is_written(
    tmp_path: Path, make_protocol, fault: dict[str, Any], reason: str
) -> None:
    protocol = make_protocol(sim_faults=[fault])
    with pytest.raises(CollectionError, match=rf"refuses these episodes.*{reason}"):
        record_session(
            protocol,
            SessionOptions(out=tmp_path, fast=True, yes=True, resolution=SMALL, console=_console()),
        )
    assert list(tmp_path.iterdir()) == []  # no session folder, no pending episode
