"""Windows for training and inference, gathered straight from the dataset store.

A batch is one vectorised fancy-index read of the store's frames
(:meth:`DatasetStore.window_batch`): no per-item ``Dataset`` loop, no materialised
windows. ``rows`` are (M, 2) int64 arrays of (video index, window start), as
:meth:`DatasetStore.window_index` returns them.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch

from visclab.models.errors import ModelError
from visclab.processing import DatasetStore
from visclab.processing.errors import ProcessingError


def open_store(path: Path | str):  # -> DatasetStore

    return DatasetStore.open(path)


def split_rows(store, split: str, fold: int | None = None, stride: int = 1) -> np.ndarray:
    """Windows of a split, keeping every ``stride``-th window start of each video.

    Raises:
        ModelError: a bad stride, or a fold the dataset does not have.
    """
    if stride < 1:
        raise ModelError(f"window stride must be ≥ 1, got {stride}")
    try:
        rows = store.window_index(split, fold)
    except ProcessingError as error:
        raise ModelError(str(error)) from None
    if stride > 1:
        rows = rows[rows[:, 1] % stride == 0]
    return rows


def cap_rows(rows: np.ndarray, limit: int | None) -> np.ndarray:
    """At most ``limit`` rows spread evenly over ``rows`` (deterministic)."""
    if limit is None or len(rows) <= limit:
        return rows
    keep = np.linspace(0, len(rows) - 1, num=limit).round().astype(np.int64)
    return rows[np.unique(keep)]


def windows_tensor(store, rows: np.ndarray, device: torch.device) -> torch.Tensor:
    """(B, 1, d, h, w) float32 0/1 tensor on ``device`` for ``rows``."""
    batch = store.window_batch(rows[:, 0], rows[:, 1])
    tensor = torch.from_numpy(batch)
    if device.type == "cuda":
        tensor = tensor.pin_memory().to(device, non_blocking=True)
    return tensor.to(device=device, dtype=torch.float32).unsqueeze(1)


def batches(rows: np.ndarray, batch_size: int) -> Iterator[np.ndarray]:
    for start in range(0, len(rows), batch_size):
        yield rows[start : start + batch_size]


def frames_to_windows(clip: np.ndarray, window: int) -> np.ndarray:
    """(D, h, w) → (D − d, d, h, w) zero-copy view, the dataset's window count."""
    if clip.shape[0] <= window:
        raise ModelError(
            f"the clip has {clip.shape[0]} frames; a window needs {window} and one more: "
            "use a longer recording"
        )
    view = np.lib.stride_tricks.sliding_window_view(clip, window, axis=0)
    return np.moveaxis(view, -1, 1)[: clip.shape[0] - window]
