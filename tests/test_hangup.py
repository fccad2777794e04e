"""A SIGHUP ignored under ``nohup`` stays ignored by the commands that take over the stop
signals; SIGINT and SIGTERM are always theirs."""

from __future__ import annotations

import signal
from collections.abc import Iterator

import pytest

from visclab.collection.interrupts import InterruptGuard
from visclab.hangup import hangup_ignored
from visclab.view.recordings import _stop_signals


@pytest.fixture
def nohup() -> Iterator[None]:
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_hangup_ignored_reads_the_disposition_now(nohup: None) -> None:
    assert hangup_ignored()
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    assert not hangup_ignored()


def test_a_session_guard_keeps_an_ignored_hangup_and_takes_the_others(nohup: None) -> None:
    with InterruptGuard() as guard:
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        for signum in (signal.SIGINT, signal.SIGTERM):
            assert signal.getsignal(signum) == guard._handler
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN


def test_a_session_guard_takes_a_hangup_that_is_not_ignored() -> None:
    previous = signal.signal(signal.SIGHUP, signal.SIG_DFL)
    try:
        with InterruptGuard() as guard:
            assert signal.getsignal(signal.SIGHUP) == guard._handler
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_DFL
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_the_viewer_wait_keeps_an_ignored_hangup(nohup: None) -> None:
    before = signal.getsignal(signal.SIGTERM)
    with _stop_signals() as stop:
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        signal.raise_signal(signal.SIGHUP)  # ignored: no stop
        assert not stop.is_set()
        signal.raise_signal(signal.SIGTERM)
        assert stop.is_set()
    assert signal.getsignal(signal.SIGTERM) == before
