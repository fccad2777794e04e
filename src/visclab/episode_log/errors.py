"""The episode log's user-facing errors: one base type, one subclass per failure.

Every message says what was wrong with which file and what to do about it.
"""

from __future__ import annotations

from visclab.errors import VisclabError


class LogError(VisclabError):
    """An episode log cannot be written, read or repaired as asked."""


class NotMcapError(LogError):
    """The file is empty or does not start with the MCAP magic bytes."""


class TruncatedLogError(LogError):
    """The file ends before its footer (the writer crashed or was killed)."""


class NotEpisodeLogError(LogError):
    """A valid MCAP file, but without the ``visclab.episode`` metadata record."""


class UnsupportedVersionError(LogError):
    """The log declares a ``log_format_version`` this visclab does not know."""


class MissingTopicError(LogError):
    """A topic every episode log must have is absent."""


class LogExistsError(LogError):
    """The output path already exists; logs are never overwritten."""


class CorruptLogError(LogError):
    """The file is damaged in a way other than a clean truncation."""
