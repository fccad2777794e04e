"""The formats layer's user-facing error: a document that is missing, unreadable or invalid."""

from __future__ import annotations

from visclab.errors import VisclabError


class FormatError(VisclabError):
    """A document on disk (or a user's file) cannot be read as the record it should be.

    The message names the file, the field and the value, and what to do about it.
    """
