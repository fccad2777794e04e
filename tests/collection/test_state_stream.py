"""The bounded hand-off of streamed robot states: a full stream refuses and counts, never
waits (driven directly; the franky tests drive it from franky's own motion callback)."""

from __future__ import annotations

import pytest

from visclab.collection.state_stream import StateStream


def test_a_full_stream_counts_drops_and_keeps_the_oldest_states() -> None:
    stream: StateStream[int] = StateStream(capacity=3)
    accepted = [stream.offer(i) for i in range(5)]
    assert accepted == [True, True, True, False, False]
    assert stream.dropped == 2 and stream.offered == 5
    assert stream.take_all() == [0, 1, 2]
    assert stream.take_all() == []
    assert stream.offer(5) is True  # room again once taken
    assert stream.take_all() == [5]
    assert stream.dropped == 2  # never reset


def test_offering_to_a_stream_nobody_takes_returns_at_once_every_time() -> None:
    stream: StateStream[int] = StateStream(capacity=10)
    results = [stream.offer(i) for i in range(10_000)]  # a blocking queue would hang here
    assert results.count(True) == 10 and stream.dropped == 9_990
    assert len(stream) == 10


def test_a_stream_without_room_is_refused() -> None:
    with pytest.raises(ValueError, match="at least one state"):
        StateStream(capacity=0)
