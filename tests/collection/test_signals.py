"""Signals at any moment of a session: the session stops, the current log is closed
readable, the exit code says which signal (issue 38 item 1, issue 37 defect 15)."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rich.console import Console

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.collection.session_runner import SessionInterrupted
from visclab.collection.sim_backend import SimRobot
from visclab.episode_log import EpisodeReader
from visclab.formats.session_record import SessionManifest

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "protocols" / "smoke.yaml"
SMALL = (160, 120)
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _quiet() -> Console:
    return Console(file=io.StringIO())


def _interrupted(out: Path, session_id: str, **options: Any) -> int:
    """Record the smoke protocol in-process; the exit code of the signal that stopped it."""
    with pytest.raises(SessionInterrupted) as stopped:
        record_session(
            SMOKE,
            SessionOptions(
                out=out,
                fast=True,
                resolution=SMALL,
                session_id=session_id,
                console=_quiet(),
                **options,
            ),
        )
    return stopped.value.exit_code


def _statuses(session_dir: Path) -> list[str]:
    return [e["status"] for e in json.loads((session_dir / "session.json").read_text())["episodes"]]


def test_a_signal_during_the_qa_at_close_stops_before_the_next_episode(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The issue's reproduction, made deterministic: SIGTERM while the first episode's log
    is closed (its QA at close) used to be forgotten, and all four episodes recorded."""
    import visclab.collection.session_runner as episode_loop

    real_hook = episode_loop.session_qa_hook

    def hook(manifest: Any) -> Any:
        qa = real_hook(manifest)

        def signalled(path: Path) -> Any:
            os.kill(os.getpid(), signal.SIGTERM)
            return qa(path)

        return signalled

    monkeypatch.setattr(episode_loop, "session_qa_hook", hook)
    assert _interrupted(tmp_path, "qa", yes=True) == 143
    assert _statuses(tmp_path / "qa") == ["recorded", "pending", "pending", "pending"]
    reader = EpisodeReader(tmp_path / "qa" / "episodes" / "water_000.mcap")
    assert reader.close_status == "complete"
    assert reader.metadata_record("visclab.episode.qa") is not None  # the QA still ran


def test_a_second_ctrl_c_while_stopping_still_closes_the_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 37 defect 15: the second Ctrl-C, while the recorder logs the robot's stop,
    escaped ``except Exception`` and left the log a ``.partial``."""
    real_grasp, real_stop_done = SimRobot.grasp, SimRobot.is_stop_done

    def grasp(self: SimRobot, *args: Any) -> None:
        real_grasp(self, *args)
        os.kill(os.getpid(), signal.SIGINT)  # the first Ctrl-C, mid-episode

    def is_stop_done(self: SimRobot) -> bool:
        os.kill(os.getpid(), signal.SIGINT)  # the second one, while stopping
        return real_stop_done(self)

    monkeypatch.setattr(SimRobot, "grasp", grasp)
    monkeypatch.setattr(SimRobot, "is_stop_done", is_stop_done)
    assert _interrupted(tmp_path, "twice", yes=True) == 130
    episodes = tmp_path / "twice" / "episodes"
    assert not (episodes / "water_000.mcap.partial").exists()
    reader = EpisodeReader(episodes / "water_000.mcap")
    assert reader.close_status == "aborted"
    assert reader.events()[-1].name == "aborted"
    assert _statuses(tmp_path / "twice") == ["aborted", "pending", "pending", "pending"]


# -- the sweep: a real `visclab record`, one signal at a random moment --------------------


def _record_command(out: Path) -> list[str]:
    return [
        sys.executable, "-c", "from visclab.cli import main; main()",
        "record", str(SMOKE), "--out", str(out), "--yes", "--fast",
        "--resolution", f"{SMALL[0]}x{SMALL[1]}", "--session-id", "s",
    ]  # fmt: skip


def _start(out: Path, hangup: Any = signal.SIG_DFL) -> subprocess.Popen[str]:
    """``visclab record`` as a shell starts it, SIGHUP at ``hangup`` (``nohup``: ignored)
    whatever the test runner inherited."""
    return subprocess.Popen(
        _record_command(out),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "COLUMNS": "120"},
        preexec_fn=lambda: signal.signal(signal.SIGHUP, hangup),
    )


def _session_span_s() -> float:
    """How long one full run takes from its session.json to its exit, on this machine now."""
    with tempfile.TemporaryDirectory() as folder:
        process = _start(Path(folder))
        manifest = Path(folder) / "s" / "session.json"
        while not manifest.exists() and process.poll() is None:
            time.sleep(0.002)
        began = time.monotonic()
        output, _ = process.communicate(timeout=120)
        assert process.returncode == 0, output
        return time.monotonic() - began


SPAN_S: list[float] = []
PYTHON_STARTUP_S = 0.15
"""Before Python has run visclab's first line a signal gets Python's own handling (a
KeyboardInterrupt traceback for SIGINT): the sweep's earliest moment is after it."""


def _check_stopped(out: Path, signum: int, sent_ns: int, output: str, returncode: int) -> None:
    """Everything the sweep asks of one signalled run."""
    session = out / "s"
    assert "Traceback" not in output, output
    if returncode == -signum:  # killed by the default disposition (a shell says 128 + n):
        # while Python started, or after the command was over, everything closed
        assert not session.exists() or not list(session.rglob("*.partial")), output
        assert not session.exists() or "session s:" in output, output
        return
    assert returncode == 128 + signum, f"exit {returncode} after {signum!r}:\n{output}"
    if not session.exists():
        return
    assert not list(session.rglob("*.partial")), "a log was left open"
    manifest = SessionManifest.load(session)
    for entry in manifest.entries:
        path = manifest.episode_path(entry.stem)
        if entry.status.value in ("recorded", "aborted"):
            reader = EpisodeReader(path)  # every log readable
            start_ns = reader.events()[0].time_ns
            if entry.status.value == "recorded":
                assert reader.close_status == "complete"
                # begun before the signal (100 ms: the handler runs at the next bytecode)
                assert start_ns < sent_ns + 100_000_000, f"{entry.stem} recorded after it"
            else:
                assert reader.close_status == "aborted"
                assert reader.events()[-1].name == "aborted"  # the robot was stopped
        else:
            assert entry.status.value == "pending", entry
            assert not path.exists()
    for attic_log in session.glob("episodes/attic/*"):
        EpisodeReader(attic_log)
    assert sum(e.status.value == "aborted" for e in manifest.entries) <= 1


@settings(
    max_examples=12,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    signum=st.sampled_from(SIGNALS),
    fraction=st.floats(min_value=-0.25, max_value=1.0),
)
def test_a_signal_at_any_moment_stops_the_session(signum: int, fraction: float) -> None:
    """``fraction`` of the session's span after its session.json appears (negative: before
    it, while the process starts); each run must stop, closed and readable."""
    if not SPAN_S:
        SPAN_S.append(_session_span_s())
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        process = _start(out)
        if fraction >= 0:
            manifest = out / "s" / "session.json"
            while not manifest.exists() and process.poll() is None:
                time.sleep(0.002)
        time.sleep(abs(fraction) * SPAN_S[0] + (0 if fraction >= 0 else PYTHON_STARTUP_S))
        if process.poll() is not None:  # it finished first: nothing to stop
            process.communicate()
            return
        sent_ns = time.time_ns()
        process.send_signal(signum)
        output, _ = process.communicate(timeout=120)
        _check_stopped(out, signum, sent_ns, output, process.returncode)


def test_under_nohup_a_hangup_leaves_the_session_running_and_sigterm_still_stops_it() -> None:
    """``nohup`` asks a command to outlive its terminal: the session goes on after SIGHUP
    (it used to stop with 129), and SIGTERM still stops it, closed and readable."""
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        process = _start(out, hangup=signal.SIG_IGN)
        manifest = out / "s" / "session.json"
        while not manifest.exists() and process.poll() is None:
            time.sleep(0.002)
        process.send_signal(signal.SIGHUP)
        time.sleep(0.5)
        still_running = process.poll() is None
        sent_ns = time.time_ns()
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=120)
        assert still_running, f"SIGHUP stopped a session started under nohup:\n{output}"
        _check_stopped(out, signal.SIGTERM, sent_ns, output, process.returncode)


@pytest.mark.parametrize("prompt", ["confirm", "review"])
def test_a_signal_at_the_operator_prompt_stops_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, prompt: str
) -> None:
    """A prompt waits on the operator: a signal there cannot wait for a tick."""
    import visclab.collection.session_runner as episode_loop

    def asked(*args: Any) -> str:
        os.kill(os.getpid(), signal.SIGHUP)
        raise AssertionError("the signal did not stop the prompt")

    monkeypatch.setattr(
        episode_loop, "_confirm", asked if prompt == "confirm" else lambda *a: "record"
    )
    monkeypatch.setattr(episode_loop, "_review", asked)
    assert _interrupted(tmp_path, "p", prompt=True) == 129
    first = "pending" if prompt == "confirm" else "recorded"
    assert _statuses(tmp_path / "p") == [first, "pending", "pending", "pending"]
