"""``visclab view`` and Rerun's own tools on our logs (real Rerun, no viewer window)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from visclab.episode_log import LogError
from visclab.view.recordings import rrd_row_counts, verify_rrd

RERUN = str(Path(sys.executable).parent / "rerun")
QUIET = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}


def test_view_save_holds_every_frame_and_the_joint_and_wrench_series(
    episode, run_cli, tmp_path: Path
) -> None:
    out = tmp_path / "ep.rrd"
    result = run_cli("view", episode.path, "--save", out, env=QUIET)
    assert result.returncode == 0, result.stderr
    assert "300 frames" in result.stdout
    reader = RrdReader(out)
    assert [r.recording_id for r in reader.recordings()] == ["ep-0001"]
    assert len(reader.blueprints()) >= 1
    counts = rrd_row_counts(out)
    assert counts[("/camera/color", "EncodedImage:blob")] == 300
    assert counts[("/robot/joint_states/position", "Scalars:scalars")] == 1000
    assert counts[("/plots/wrench/force_n", "Scalars:scalars")] == 1000
    assert counts[("/plots/gripper/width_mm", "Scalars:scalars")] == 1000
    assert counts[("/episode/events", "TextLog:text")] == 5
    assert counts[("/episode/labels", "TextDocument:text")] == 1
    assert counts[("/plots/sim/surface_height_m", "Scalars:scalars")] == 300
    assert counts[("/plots/phase", "Scalars:scalars")] == 5  # one point per phase marker
    assert not list(tmp_path.glob("*.partial"))


def _times_ns(path: Path, entity: str, timeline: str = "wall_clock") -> np.ndarray:
    values: list[int] = []
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and timeline in batch.schema.names:
            values.extend(batch.column(timeline).cast(pa.int64()).to_pylist())
    return np.sort(np.asarray(values, dtype=np.int64))


def test_series_and_images_share_the_timelines(episode, run_cli, tmp_path: Path) -> None:
    """Wrench and joint states line up sample for sample, and the images sit at their
    capture times, on the wall clock and on the episode timeline (time since the first
    event), so the time cursor shows one instant everywhere."""
    out = tmp_path / "ep.rrd"
    assert run_cli("view", episode.path, "--save", out, env=QUIET).returncode == 0
    state_ns = np.asarray([s.time_ns for s in episode.states])
    np.testing.assert_array_equal(_times_ns(out, "/plots/wrench/force_n"), state_ns)
    np.testing.assert_array_equal(_times_ns(out, "/robot/joint_states/position"), state_ns)
    frame_ns = np.asarray([f.capture_time_ns for f in episode.frames])
    np.testing.assert_array_equal(_times_ns(out, "/camera/color"), frame_ns)
    start_ns = min(e.time_ns for e in episode.events)
    np.testing.assert_array_equal(
        _times_ns(out, "/plots/wrench/force_n", "episode"), state_ns - start_ns
    )


def test_view_save_refuses_to_overwrite(episode, run_cli, tmp_path: Path) -> None:
    out = tmp_path / "ep.rrd"
    out.write_bytes(b"keep me")
    result = run_cli("view", episode.path, "--save", out, env=QUIET)
    assert result.returncode == 1
    assert "already exists" in result.stderr and "Traceback" not in result.stderr
    assert out.read_bytes() == b"keep me"


def test_session_folder_gives_one_recording_per_episode(synth, run_cli, tmp_path: Path) -> None:
    episodes = tmp_path / "sessions" / "s1" / "episodes"
    episodes.mkdir(parents=True)
    for k in range(2):
        synth.write_episode(
            episodes / f"ep-{k}.mcap",
            n_frames=20 + k,
            n_states=70,
            meta=synth.metadata(episode_id=f"s1/ep-{k}"),  # ids are <session>/<stem>
        )
    out = tmp_path / "rrd"
    (episodes / "ep-9.mcap.partial").write_bytes(b"\x89MCAP0\r\n")  # a crashed one
    result = run_cli("view", tmp_path / "sessions" / "s1", "--save", out, env=QUIET)
    assert result.returncode == 0, result.stderr
    assert "skipping" in result.stdout and "visclab recover" in result.stdout
    names = ["s1_ep-0.rrd", "s1_ep-1.rrd", "sess-test_overview.rrd"]
    assert sorted(p.name for p in out.iterdir()) == names
    for k in range(2):
        path = out / f"s1_ep-{k}.rrd"
        assert [r.recording_id for r in RrdReader(path).recordings()] == [f"s1/ep-{k}"]
        assert rrd_row_counts(path)[("/camera/color", "EncodedImage:blob")] == 20 + k


def test_rerun_mcap_convert_yields_one_image_row_per_frame(episode, tmp_path: Path) -> None:
    """A client we did not write: Rerun's own CLI converter."""
    out = tmp_path / "converted.rrd"
    subprocess.run(
        [RERUN, "mcap", "convert", str(episode.path), "-o", str(out)],
        check=True,
        capture_output=True,
        env=QUIET,
        timeout=60,
    )
    counts = rrd_row_counts(out)
    assert counts[("/camera/color", "EncodedImage:blob")] == 300
    assert counts[("/robot/joint_states/position", "Scalars:scalars")] == 1000
    assert counts[("/robot/ee_pose", "InstancePoses3D:translations")] == 1000
    assert counts[("/episode/events", "TextLog:text")] == 5
    # log format 3 (issue 43): each quantity its own plot, in one unit
    for topic in (
        "/robot/gripper/width",
        "/robot/gripper/grasp_force",
        "/robot/gripper/grasped",
        "/robot/gripper/finger_positions",
        "/robot/ee_pose/position",
        "/robot/ee_wrench/force",
        "/robot/ee_wrench/torque",
    ):
        assert counts[(topic, "Scalars:scalars")] == 1000, topic
    assert ("/robot/gripper/position", "Scalars:scalars") not in counts
    arm = _scalars(out, "/robot/joint_states/velocity")
    assert arm.shape == (1000, 7) and np.isfinite(arm).all()  # no finger NaN any more
    assert _scalars(out, "/robot/gripper/grasped").shape == (1000, 1)


def _scalars(path: Path, entity: str) -> np.ndarray:
    rows: list[list[float]] = []
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and "Scalars:scalars" in batch.schema.names:
            rows.extend(batch.column("Scalars:scalars").to_pylist())
    return np.asarray(rows, dtype=np.float64)


def test_view_of_a_truncated_log_fails_and_writes_nothing(episode, run_cli, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = episode.path.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "cut.rrd"
    result = run_cli("view", cut, "--save", out, env=QUIET)
    assert result.returncode == 1
    assert "truncated" in result.stderr and "visclab recover" in result.stderr
    assert not out.exists() and not list(tmp_path.glob("*.rrd*"))


def test_view_without_display_suggests_save(episode, run_cli) -> None:
    env = {k: v for k, v in QUIET.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = run_cli("view", episode.path, env=env)
    assert result.returncode == 1
    assert "--save" in result.stderr and "Traceback" not in result.stderr


def test_view_with_an_unusable_display_suggests_save(episode, run_cli) -> None:
    """The viewer process is really started (bound to 127.0.0.1) and fails to open a window."""
    result = run_cli("view", episode.path, env={**QUIET, "DISPLAY": ":97"})
    assert result.returncode == 1
    assert "could not start" in result.stderr and "--save" in result.stderr


def test_verification_rejects_an_rrd_without_the_frames(tmp_path: Path) -> None:
    path = tmp_path / "empty.rrd"
    rec = rr.RecordingStream("visclab", recording_id="ep-x")
    rec.save(path)
    rec.log("/episode/labels", rr.TextDocument("only labels"), static=True)
    rec.flush()
    rec.disconnect()
    with pytest.raises(LogError, match="0 of 300 camera frames"):
        verify_rrd(path, "ep-x", frames=300, state_samples=1000)
    with pytest.raises(LogError, match="expected exactly"):
        verify_rrd(path, "ep-other", frames=0, state_samples=0)


def test_view_of_a_log_without_frames_fails(synth, run_cli, tmp_path: Path) -> None:
    path = synth.write_episode(tmp_path / "noframes.mcap", n_frames=0, n_states=30).path
    result = run_cli("view", path, "--save", tmp_path / "x.rrd", env=QUIET)
    assert result.returncode == 1 and "no camera frames" in result.stderr
    assert not (tmp_path / "x.rrd").exists()


LINGERING_VIEWER = """#!{python}
import os, socket, sys, time
open(sys.argv[0] + ".pid", "w").write(str(os.getpid()))
port = int(sys.argv[sys.argv.index("--port") + 1])
server = socket.socket()
server.bind(("127.0.0.1", port))
server.listen()
print("Error: winit EventLoopError: Failed to open connection to X server", file=sys.stderr,
      flush=True)
time.sleep(60)
"""


def test_a_viewer_that_fails_but_keeps_its_port_open_is_not_started(
    tmp_path: Path, monkeypatch, process_alive
) -> None:
    """The real binary opens its gRPC port before its window; one that then prints its fatal
    error without exiting must not count as started (nothing would ever show)."""
    from visclab.view import viewer as rerun_viewer

    binary = tmp_path / "rerun"
    binary.write_text(LINGERING_VIEWER.format(python=sys.executable))
    binary.chmod(0o755)
    monkeypatch.setattr(rerun_viewer, "rerun_binary", lambda: str(binary))
    monkeypatch.setenv("DISPLAY", ":97")
    began = time.monotonic()
    with pytest.raises(LogError, match=r"could not start .*Failed to open connection") as info:
        rerun_viewer.start_viewer(web=False, timeout_s=30)
    assert time.monotonic() - began < 20
    assert "--save" in str(info.value)
    pid = int((tmp_path / "rerun.pid").read_text())
    assert not process_alive(pid)  # the lingering process was ended


@pytest.mark.parametrize("free_bytes", [0, 256 << 10], ids=["full", "fills-while-writing"])
def test_view_save_on_a_full_disk_is_one_message_and_keeps_the_old_file(
    episode, run_cli, small_disk, fill_disk, free_bytes: int
) -> None:
    """Full before the save, or filling in the middle of it (Rerun's writer thread fails
    then): stderr is visclab's one message, none of Rerun's own lines about the failure."""
    disk = small_disk(8 << 20)
    new, old = disk / "new.rrd", disk / "old.rrd"
    old.write_bytes(b"an earlier recording")
    fill_disk(disk)
    if free_bytes:
        with open(disk / "filler", "r+b") as filler:
            filler.truncate(filler.seek(0, 2) - free_bytes)
    for target, extra in ((new, ()), (old, ("--overwrite",))):
        result = run_cli("view", episode.path, "--save", target, *extra, env=QUIET)
        assert result.returncode == 1, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: cannot save"), result.stderr
        assert "disk full" in lines[0], result.stderr
    assert sorted(p.name for p in disk.iterdir()) == ["filler", "old.rrd"]
    assert old.read_bytes() == b"an earlier recording"


def test_held_rerun_output_reaches_stderr_unless_dropped() -> None:
    """Rerun's output is held back during a save only to drop it on a failure: after a
    good write it reaches stderr (here lines written to descriptor 2 in the block)."""
    import subprocess
    import sys

    code = (
        "import os\n"
        "from visclab.view import recordings as rv\n"
        "with rv._stderr_held():\n"
        "    os.write(2, b'from rerun\\n')\n"
        "with rv._stderr_held() as held:\n"
        "    os.write(2, b'dropped\\n')\n"
        "    held.drop()\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0 and result.stderr == "from rerun\n", result.stderr


def test_a_rerun_write_failure_names_the_cause(tmp_path: Path) -> None:
    from visclab.view.recordings import rrd_write_error

    target, partial = tmp_path / "a.rrd", tmp_path / "a.rrd.partial"
    full = rrd_write_error(
        target, partial, RuntimeError("Failed to write: No space left on device (os error 28)")
    )
    assert str(full).startswith("cannot save .rrd files: disk full") and str(target) in str(full)
    denied = rrd_write_error(target, partial, RuntimeError("Permission denied (os error 13)"))
    assert "permission denied" in str(denied)
    other = rrd_write_error(target, partial, RuntimeError("File-writer thread shut down"))
    assert isinstance(other, LogError) and "shut down" in str(other)  # this disk has room


@pytest.mark.parametrize("option", ["--port", "--web-port"])
@pytest.mark.parametrize("port", ["-5", "0", "70000"])
def test_a_port_out_of_range_is_a_usage_error(episode, option: str, port: str) -> None:
    """Issue 38 item 7: ``view --web --port -5`` / ``70000`` was an OverflowError."""
    from typer.testing import CliRunner

    from visclab.cli import app

    result = CliRunner().invoke(app, ["view", str(episode.path), "--web", option, port])
    assert result.exit_code == 2, result.output
    assert option in result.output and "Traceback" not in result.output


def test_the_viewers_error_is_quoted_without_terminal_colour_codes() -> None:
    """Issue 38 item 12: a busy gRPC port printed rerun's raw ANSI colour codes."""
    import io

    from visclab.view.viewer import _StderrLines

    coloured = b"\x1b[1m\x1b[31m[ERROR]\x1b[0m Address already in use (os error 98)\x1b[K\n"
    lines = _StderrLines(io.BytesIO(coloured))
    assert lines.last() == "[ERROR] Address already in use (os error 98)"
