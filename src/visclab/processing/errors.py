"""The one exception type of :mod:`visclab.processing`."""

from __future__ import annotations

from visclab.errors import VisclabError


class ProcessingError(VisclabError):
    """A dataset cannot be built, opened or split; the message says why and what to do."""
