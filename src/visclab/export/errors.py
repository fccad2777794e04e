"""The one exception type of :mod:`visclab.export`."""

from __future__ import annotations

from visclab.errors import VisclabError


class ExportError(VisclabError):
    """An export cannot be written: bad input (a session, a log) or a bad destination;
    the message says which and what to do."""
