"""Episode quality control: every episode checked against its protocol, from its log.

Entry points: :func:`check_episode` (one log), :func:`check_logs` (several, with the
outlier check across each sample's repetitions) and :func:`qa_at_close` (the recorder's
hook). Limits: :class:`QaLimits` (a protocol's ``qa:`` block). Result: :class:`QaReport`,
stored in the log as the ``visclab.episode.qa`` metadata record. See docs/qa.md.
Heavy modules load when first used (the protocol imports the limits).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from visclab.formats.qa_limits import QaLimits
from visclab.qa.errors import QaError

if TYPE_CHECKING:
    from visclab.formats.qa_record import QaReport
    from visclab.qa.run import check_episode, check_logs, qa_at_close

__all__ = ["QaError", "QaLimits", "QaReport", "check_episode", "check_logs", "qa_at_close"]


def __getattr__(name: str) -> Any:
    if name == "QaReport":
        # Lazy: `visclab --help` loads only what lists the commands.
        from visclab.formats.qa_record import QaReport

        return QaReport
    if name in ("check_episode", "check_logs", "qa_at_close"):
        # Lazy: `visclab --help` must not load cv2 or mcap etc.
        from visclab.qa import run

        return getattr(run, name)
    raise AttributeError(f"module 'visclab.qa' has no attribute {name!r}")
