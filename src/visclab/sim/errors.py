"""The simulated lab's one exception type."""

from __future__ import annotations

from visclab.errors import VisclabError


class SimError(VisclabError):
    """A bad simulator configuration or command (what was wrong and what to do)."""
