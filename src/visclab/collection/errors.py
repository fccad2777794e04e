"""The collection subpackage's one user-facing exception type."""

from __future__ import annotations

from visclab.errors import VisclabError


class CollectionError(VisclabError):
    """A recording problem the user can fix: bad protocol, missing device, full disk.

    The message says what was wrong and what to do about it.
    """
