"""The mask library's user-facing error."""

from __future__ import annotations

from visclab.errors import VisclabError


class MaskError(VisclabError):
    """A mask sequence cannot be measured or segmented as asked."""
