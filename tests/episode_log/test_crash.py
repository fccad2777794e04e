"""A writer killed with SIGKILL mid-episode: the log is recoverable up to the last second."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from visclab.episode_log import EpisodeReader, TruncatedLogError, inspect_log, recover

CHILD = Path(__file__).with_name("crash_writer.py")


def _kill_mid_episode(path: Path, run_s: float) -> list[str]:
    """Start the writer, SIGKILL it after ``run_s`` of recording; return its output lines."""
    child = subprocess.Popen(
        [sys.executable, str(CHILD), str(path)], stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    first = child.stdout.readline()  # recording has started
    assert first.startswith(("state", "frame")), first
    time.sleep(run_s)
    os.kill(child.pid, signal.SIGKILL)
    rest, _ = child.communicate(timeout=10)
    assert child.returncode == -signal.SIGKILL
    return [first, *rest.splitlines()]


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    folder = tmp_path_factory.mktemp("crash")
    lines = _kill_mid_episode(folder / "ep.mcap", run_s=2.3)
    assert not (folder / "ep.mcap").exists(), "a killed writer must not leave a finished name"
    return folder / "ep.mcap.partial", lines


def test_unrepaired_log_is_reported_truncated(killed, run_cli) -> None:
    partial, _ = killed
    with pytest.raises(TruncatedLogError, match="visclab recover"):
        EpisodeReader(partial)
    result = run_cli("info", "--json", partial)
    assert result.returncode == 0, result.stderr
    (summary,) = json.loads(result.stdout)
    assert summary["truncated"] is True and summary["episode_id"] == "crash-1"
    assert summary["frames"] > 0
    table = run_cli("info", partial)
    assert "TRUNCATED" in table.stdout
    # a folder listing finds the crashed recording too
    (listed,) = json.loads(run_cli("info", "--json", partial.parent).stdout)
    assert listed["path"] == str(partial) and listed["truncated"] is True


def test_recover_keeps_all_but_the_last_second(killed, tmp_path: Path, run_cli) -> None:
    partial, lines = killed
    written_state_ns = [int(line.split()[1]) for line in lines if line.startswith("state")]
    written_frames = [int(line.split()[1]) for line in lines if line.startswith("frame")]
    fixed = tmp_path / "fixed.mcap"
    result = run_cli("recover", partial, "-o", fixed)
    assert result.returncode == 0, result.stderr
    assert "wrote" in result.stdout

    reader = EpisodeReader(fixed)
    state = reader.robot_state()
    frames = reader.frame_indices()
    # Everything kept is exactly a prefix of what was written ...
    np.testing.assert_array_equal(state.time_ns, written_state_ns[: len(state)])
    np.testing.assert_array_equal(frames, np.arange(len(frames)))
    # ... and what is missing spans at most one second of data.
    lost_state_s = (written_state_ns[-1] - int(state.time_ns[-1])) * 1e-9
    print(f"lost {lost_state_s:.3f} s of state")
    assert lost_state_s <= 1.0, lost_state_s
    assert written_frames[-1] - int(frames[-1]) <= 30
    assert len(state) >= 100  # the episode ran > 2 s: more than one second was kept
    assert inspect_log(fixed).recovered and not inspect_log(fixed).truncated


def test_recover_report_via_api(killed, tmp_path: Path) -> None:
    partial, _ = killed
    report = recover(partial, tmp_path / "api.mcap")
    assert report.was_truncated and report.messages_recovered > 0
    assert (
        report.messages_per_topic["/robot/joint_states"]
        == report.messages_per_topic["/robot/ee_pose"]
    )
    assert report.last_time_ns is not None and report.first_time_ns is not None


DISK_FULL_CHILD = """
import resource, signal, sys
import numpy as np
from visclab.formats.log_schema import CameraFrame, EpisodeMetadata
from visclab.episode_log.writer import EpisodeWriter
from visclab.episode_log import LogError

signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # get EFBIG instead of being killed
resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))  # a 'disk' of 400 kB
meta = EpisodeMetadata("full-1", "full", "water", 0, "water", 1.0, "catalog")
jpeg = bytes(range(256)) * 40  # 10 kB
writer = EpisodeWriter(sys.argv[1], meta)
try:
    for k in range(1000):
        writer.write_frame(CameraFrame(jpeg, 1_000_000_000 + k * 33_333_333, k, 64, 48))
except LogError as error:
    print("ERROR", error)
    try:
        writer.close()
    except LogError as error:
        print("CLOSE", error)
"""


def test_disk_full_is_a_log_error_and_keeps_what_was_written(tmp_path: Path) -> None:
    path = tmp_path / "ep.mcap"
    result = subprocess.run(
        [sys.executable, "-c", DISK_FULL_CHILD, str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "ERROR writing" in result.stdout and "visclab recover" in result.stdout
    assert "CLOSE" in result.stdout and not path.exists()
    partial = tmp_path / "ep.mcap.partial"
    report = recover(partial, tmp_path / "fixed.mcap")
    frames = EpisodeReader(tmp_path / "fixed.mcap").frame_indices()
    assert report.messages_per_topic["/camera/color"] == frames.size > 20
    np.testing.assert_array_equal(frames, np.arange(frames.size))


def test_recover_beside_its_source_into_the_name_it_was_meant_to_have(
    killed, tmp_path: Path, run_cli
) -> None:
    """Issue 38 item 3: ``recover X.mcap.partial -o X.mcap`` refused ("X.mcap.partial
    already exists; remove it") — its temporary name was the source, the only copy."""
    partial, _ = killed
    source = tmp_path / "ep.mcap.partial"
    source.write_bytes(partial.read_bytes())
    result = run_cli("recover", source, "-o", tmp_path / "ep.mcap")
    assert result.returncode == 0, result.stderr
    assert source.read_bytes() == partial.read_bytes()  # the source is kept as it was
    assert inspect_log(tmp_path / "ep.mcap").recovered
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.mcap", "ep.mcap.partial"]
