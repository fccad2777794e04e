"""A recording deadline stops a session between repetition rounds, never inside one."""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st
from rich.console import Console

from visclab.collection import parse_protocol, record_session
from visclab.collection.plan import plan_episodes
from visclab.collection.session import SessionOptions
from visclab.collection.session_runner import RoundDeadline, starts_a_round
from visclab.stock_protocols import stock_protocol

SMOKE_TEXT = stock_protocol("smoke.yaml").read_text()


def _smoke(order: str):
    return parse_protocol(SMOKE_TEXT.replace("order: blocked", f"order: {order}"))


def _statuses(session_dir: Path) -> dict[str, str]:
    entries = json.loads((session_dir / "session.json").read_text())["episodes"]
    return {entry["stem"]: entry["status"] for entry in entries}


@given(st.sampled_from(["interleaved", "blocked"]), st.integers(1, 5))
def test_round_boundaries_are_where_only_whole_later_rounds_are_left(order, repetitions) -> None:
    todo = plan_episodes(_smoke(order), repetitions=repetitions)
    boundaries = [i for i in range(len(todo)) if starts_a_round(todo, todo[i:])]
    samples = len({p.sample for p in todo})
    assert boundaries == (list(range(0, len(todo), samples)) if order == "interleaved" else [0])
    assert not starts_a_round(todo, [])


def test_a_deadline_stops_between_rounds_and_a_resume_records_the_rest(tmp_path: Path) -> None:
    quiet = Console(file=io.StringIO())
    protocol = _smoke("interleaved")
    passed = RoundDeadline(at_s=time.monotonic(), min_repetitions=1)
    result = record_session(
        protocol,
        SessionOptions(
            out=tmp_path,
            fast=True,
            yes=True,
            resolution=(320, 240),
            console=quiet,
            session_id="cut",
            deadline=passed,
        ),
    )
    assert result.stopped_by_deadline and not result.complete and not result.failed
    assert _statuses(tmp_path / "cut") == {
        "water_000": "recorded",
        "dish_soap_000": "recorded",
        "water_001": "pending",
        "dish_soap_001": "pending",
    }
    assert sorted(p.name for p in (tmp_path / "cut" / "episodes").glob("*.mcap")) == [
        "dish_soap_000.mcap",
        "water_000.mcap",
    ]
    done = record_session(
        protocol,
        SessionOptions(
            out=tmp_path,
            fast=True,
            yes=True,
            console=quiet,
            resume="cut",
            deadline=RoundDeadline(at_s=time.monotonic() + 3600, min_repetitions=1),
        ),
    )
    assert done.complete and not done.stopped_by_deadline
    assert set(_statuses(tmp_path / "cut").values()) == {"recorded"}


def test_no_deadline_stops_a_blocked_plan_or_one_below_its_minimum(tmp_path: Path) -> None:
    quiet = Console(file=io.StringIO())
    passed = RoundDeadline(at_s=time.monotonic(), min_repetitions=1)
    blocked = record_session(
        _smoke("blocked"),
        SessionOptions(
            out=tmp_path,
            fast=True,
            yes=True,
            resolution=(320, 240),
            console=quiet,
            session_id="blocked",
            deadline=passed,
        ),
    )
    assert blocked.complete and not blocked.stopped_by_deadline
    assert not RoundDeadline(at_s=0.0, min_repetitions=2).stops_before(1, 2, 2, 1.0)
    assert RoundDeadline(at_s=0.0, min_repetitions=2).stops_before(2, 2, 4, 1.0)
    assert not RoundDeadline(at_s=time.monotonic() + 60, min_repetitions=0).stops_before(
        3, 2, 6, 6.0
    )  # 2 episodes at 1 s each fit in the minute left
    assert RoundDeadline(at_s=time.monotonic() + 60, min_repetitions=0).stops_before(
        3, 2, 6, 600.0
    )  # at 100 s an episode they do not
