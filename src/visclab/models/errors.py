"""The one exception type of :mod:`visclab.models`."""

from __future__ import annotations

from visclab.errors import VisclabError


class ModelError(VisclabError):
    """A model-side error the user can fix: bad run folder, checkpoint, dataset or argument."""
