"""``train-state-<part>.json``: where an interrupted training stands, so it can resume.

:class:`~visclab.models.training.LoopState` is the loop's live state; this is its
record on disk, written atomically after each epoch and validated when read.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from visclab.formats.base import StrictRecord


class TrainStateRecord(StrictRecord):
    """``train-state-<part>.json``: a :class:`LoopState` on disk."""

    epochs_done: Annotated[int, Field(ge=0)]
    best_val_loss: Annotated[float, Field(ge=0)] | None
    best_epoch: Annotated[int, Field(ge=-1)]
    windows_seen: Annotated[int, Field(ge=0)]
    train_s: Annotated[float, Field(ge=0)]
    stopped_by: str
    history: list[dict[str, float]]
    fp32_from_epoch: Annotated[int, Field(ge=1)] | None = None
