"""Ctrl-C, SIGTERM and SIGHUP during a session: stop it, but never leave a log open.

:class:`InterruptGuard` holds the signal handlers for a whole ``record_session`` call.
Where the main thread is, decides what a signal does:

* in a **shielded** section (closing a log and its QA, saving ``session.json``, moving
  an attempt to the attic) every signal is only noted: these steps are short, and a log
  is always closed readable;
* in a **deferred** section (an episode's ticks and the robot's stop) the first signal is
  noted — the next tick aborts the episode — and a second one raises at once (the way
  out of a stop that hangs; :func:`~visclab.collection.episode.record_episode` still
  closes the log);
* anywhere else (a prompt, a move between episodes) a signal raises at once.

A noted signal is never forgotten: :meth:`InterruptGuard.check` raises it at the next
safe point, so the session stops before another episode begins. A SIGHUP the process was
started to ignore (``nohup``: the operator asked to outlive the terminal) stays ignored;
SIGINT and SIGTERM always stop the session.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType
from typing import Any

from visclab.hangup import signals_to_take

CTRL_C = "interrupted by the operator (Ctrl-C)"

STOP_SIGNALS: dict[int, str] = {
    signal.SIGINT: CTRL_C,
    signal.SIGTERM: "stopped by SIGTERM (the process was asked to terminate)",
}
if hasattr(signal, "SIGHUP"):
    STOP_SIGNALS[signal.SIGHUP] = "stopped by SIGHUP (the terminal was closed)"

SHIELDED = "shielded"
DEFERRED = "deferred"


class SessionInterrupted(KeyboardInterrupt):
    """The session was stopped by a signal; ``exit_code`` is the shell's 128 + signal."""

    def __init__(self, signum: int = signal.SIGINT) -> None:
        super().__init__(signal.Signals(signum).name)
        self.exit_code = 128 + int(signum)


class InterruptGuard:
    """The session's signal handlers (a context manager; a no-op off the main thread).

    ``requested`` is the reason of the first signal noted (None: none yet) and
    ``signum`` that signal, which sets the exit code.
    """

    def __init__(self) -> None:
        self.requested: str | None = None
        self.signum = int(signal.SIGINT)
        self._sections: list[str] = []
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        first = self.requested is None
        if first:
            self.signum, self.requested = signum, STOP_SIGNALS[signum]
        mode = self._sections[-1] if self._sections else None
        if mode == SHIELDED or (mode == DEFERRED and first):
            return
        raise SessionInterrupted(self.signum)

    def __enter__(self) -> InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            for signum in signals_to_take(STOP_SIGNALS):
                self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous.clear()

    @contextlib.contextmanager
    def section(self, mode: str) -> Iterator[None]:
        """Run the block as a :data:`SHIELDED` or :data:`DEFERRED` section."""
        self._sections.append(mode)
        try:
            yield
        finally:
            self._sections.pop()

    def shielded(self) -> contextlib.AbstractContextManager[None]:
        return self.section(SHIELDED)

    def check(self) -> None:
        """Raise :class:`SessionInterrupted` when a signal was noted."""
        if self.requested is not None:
            raise SessionInterrupted(self.signum)
