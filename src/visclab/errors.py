"""The root of visclab's user-facing errors.

Every subpackage defines one exception type derived from :class:`VisclabError`. The CLI
prints such an error as one line (what was wrong and what to do) and exits non-zero
without a traceback; anything else is a bug and keeps its traceback.
"""


class VisclabError(Exception):
    """An error the user can cause and fix (bad file, bad argument, missing device)."""

    exit_code: int = 1
