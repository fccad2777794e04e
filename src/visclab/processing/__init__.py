"""Processing: episode logs and mask videos → segmented, windowed datasets.

Entry points: :func:`build_dataset` (logs), :func:`import_masks` (the paper's mask
videos), :class:`DatasetStore` / :class:`WindowDataset` (reading), :func:`write_store`
(the one writer). Heavy modules (torch, OpenCV, MCAP) load on first use.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from visclab.formats.build_config import ProcessingConfig, load_config
from visclab.processing.errors import ProcessingError
from visclab.processing.store import (
    DatasetStore,
    SkippedInput,
    VideoEntry,
    resplit,
    write_store,
)

_LAZY = {
    "WindowDataset": "visclab.processing.window_dataset",
    "build_dataset": "visclab.processing.build",
    "clip_from_log": "visclab.processing.from_logs",
    "import_masks": "visclab.processing.mask_videos",
    "clip_from_mask_video": "visclab.processing.mask_videos",
    "processed_clip_from_log": "visclab.processing.from_logs",
    "processed_clip_from_mask_video": "visclab.processing.mask_videos",
    "Segmenter": "visclab.masks.segmenters",
    "make_segmenter": "visclab.masks.segmenters",
    "dataset_info": "visclab.processing.info",
    "BuildOptions": "visclab.processing.options",
}

__all__ = [
    "DatasetStore",
    "ProcessingConfig",
    "ProcessingError",
    "SkippedInput",
    "VideoEntry",
    "load_config",
    "resplit",
    "write_store",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'visclab.processing' has no attribute {name!r}")
    return getattr(import_module(module), name)
