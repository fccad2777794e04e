"""Whether this process was started to outlive its terminal (``nohup``).

``nohup`` starts a command with SIGHUP ignored: the operator asked that closing the
terminal not stop it. visclab's commands that take over the stop signals (a recording
session, the viewer) leave such an ignored SIGHUP alone; SIGINT and SIGTERM always stop
them (README, "Ctrl-C").
"""

from __future__ import annotations

import signal
from collections.abc import Iterable


def hangup_ignored() -> bool:
    """True when SIGHUP exists on this platform and is ignored now."""
    hangup = getattr(signal, "SIGHUP", None)
    return hangup is not None and signal.getsignal(hangup) is signal.SIG_IGN


def signals_to_take(signals: Iterable[int]) -> tuple[int, ...]:
    """``signals`` less a SIGHUP that is ignored now: the ones a command may handle."""
    hangup = getattr(signal, "SIGHUP", None)
    keep_ignored = hangup_ignored()
    return tuple(s for s in signals if not (keep_ignored and s == hangup))
