"""A PyTorch ``Dataset`` of sliding windows over a :class:`DatasetStore`."""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from visclab.processing.errors import ProcessingError
from visclab.processing.store import DatasetStore, Split

Target = Literal["class", "viscosity"]


class WindowDataset(Dataset):
    """Windows of one split: items ``(window, label, video_index)``.

    ``window`` is a float32 tensor (1, d, h, w) of 0.0/1.0; ``label`` is the class index
    into ``store.classes`` (int, collates to int64) for ``target="class"``, or the
    viscosity in cP as a float32 0-d tensor for ``target="viscosity"``; ``video_index``
    indexes ``store.videos``. Windows of a video all belong to that video's split.
    """

    def __init__(
        self,
        store: DatasetStore,
        split: Split = "train",
        fold: int | None = None,
        target: Target = "class",
    ) -> None:
        if target not in ("class", "viscosity"):
            raise ProcessingError(f"unknown target {target!r}: use 'class' or 'viscosity'")
        self.store = store
        self.split = split
        self.fold = fold
        self.target = target
        self.index = store.window_index(split, fold)  # (M, 2): video, start
        self.video_indices = sorted({int(v) for v in self.index[:, 0]})

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def label(self, video_index: int) -> int | float:
        if self.target == "class":
            return self.store.class_index(video_index)
        return self.store.viscosity_cp(video_index)

    def labels(self) -> np.ndarray:
        """Label of every item, in item order (int64 class indices or float32 cP)."""
        per_video = {v: self.label(v) for v in self.video_indices}
        dtype = np.int64 if self.target == "class" else np.float32
        return np.array([per_video[int(v)] for v in self.index[:, 0]], dtype=dtype)

    def __getitem__(self, item: int) -> tuple[torch.Tensor, int | torch.Tensor, int]:
        video, start = (int(x) for x in self.index[item])
        window = self.store.video_frames(video)[start : start + self.store.window]
        tensor = torch.from_numpy(window.astype(np.float32))[None]
        label = self.label(video)
        if self.target == "viscosity":
            return tensor, torch.tensor(label, dtype=torch.float32), video
        return tensor, label, video
