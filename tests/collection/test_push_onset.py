"""Issue 37 defect 7: ``push_start`` is stamped when the move command returns; a real
Control PC starts the motion 0.1–0.2 s later. The recorder stamps the measured onset
(``push_onset``) and QA's t = 0 is that onset."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.collection.sim_backend import SimRobot
from visclab.episode_log import EpisodeReader
from visclab.formats.log_schema import EVENT_PUSH_ONSET, EVENT_PUSH_START
from visclab.qa import check_episode
from visclab.qa.checks import CHECKS
from visclab.qa.inputs import read_qa_inputs
from visclab.qa.run import limits_for

REPO = Path(__file__).resolve().parents[2]
DELAY_S = 0.15


@pytest.fixture(scope="module")
def late_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A smoke water episode on a simulated robot that starts each move ``DELAY_S``
    after the command returns (franka-interface's run loop, run_loop.cpp:509-526)."""
    real_move, real_read, real_done = (
        SimRobot.move_linear,
        SimRobot.read_state,
        SimRobot.is_motion_done,
    )
    pending: dict[int, tuple[int, tuple[Any, ...]]] = {}

    def move_linear(self: SimRobot, *args: Any) -> None:
        pending[id(self)] = (self._rig.clock.now_ns() + int(DELAY_S * 1e9), args)

    def read_state(self: SimRobot) -> Any:
        due = pending.get(id(self))
        if due is not None and self._rig.clock.now_ns() >= due[0]:
            del pending[id(self)]
            real_move(self, *due[1])
        return real_read(self)

    def is_motion_done(self: SimRobot) -> bool:
        return id(self) not in pending and real_done(self)

    out = tmp_path_factory.mktemp("onset")
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(SimRobot, "move_linear", move_linear)
        patch.setattr(SimRobot, "read_state", read_state)
        patch.setattr(SimRobot, "is_motion_done", is_motion_done)
        result = record_session(
            REPO / "protocols" / "smoke.yaml",
            SessionOptions(
                out=out,
                only=["water"],
                repetitions=1,
                fast=True,
                yes=True,
                resolution=(320, 240),
                console=Console(file=io.StringIO(), width=120),
                session_id="late",
            ),
        )
    assert result.complete
    return out / "late" / "episodes" / "water_000.mcap"


def test_the_onset_of_a_late_motion_is_stamped(late_log: Path) -> None:
    events = {e.name: e.time_ns for e in EpisodeReader(late_log).events()}
    assert EVENT_PUSH_ONSET in events, sorted(events)
    late_s = (events[EVENT_PUSH_ONSET] - events[EVENT_PUSH_START]) * 1e-9
    # the motion starts DELAY_S (+ one 10 ms tick) after the command; the stamp is the
    # last sample still within 0.1 mm of the rest position (≤ ~35 ms into a min-jerk push)
    assert DELAY_S <= late_s <= DELAY_S + 0.05


def test_qa_times_the_push_from_the_onset_and_passes(late_log: Path) -> None:
    report = check_episode(late_log)
    assert report.verdict == "pass", report.short()
    for name in ("motion.tracking_error", "motion.peak_speed", "motion.peak_acceleration"):
        check = report.check(name)
        assert check is not None and check.verdict == "pass", check
    inputs = read_qa_inputs(late_log)
    episode = limits_for(inputs)[0]
    assert episode.motion_start_ns == inputs.event_ns(EVENT_PUSH_ONSET)
    # the plan started with the motion: the hand is not measured 7 cm "behind" it
    lag_m = float(
        report.check("motion.tracking_error").detail.split(" m largest lag")[0].split()[-1]
    )  # type: ignore[union-attr]
    assert lag_m < 0.01


def test_an_older_log_without_the_onset_times_the_push_from_push_start(late_log: Path) -> None:
    inputs = read_qa_inputs(late_log)
    older = dataclasses.replace(
        inputs, events=[e for e in inputs.events if e.name != EVENT_PUSH_ONSET]
    )
    episode = limits_for(older)[0]
    assert episode.motion_start_ns == inputs.event_ns(EVENT_PUSH_START)
    tracking = CHECKS["motion.tracking_error"](episode)
    assert tracking.ok and "largest lag" in tracking.detail
