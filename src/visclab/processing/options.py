"""``BuildOptions``: how a dataset is built from its inputs, whichever inputs they are.

One record for what :func:`~visclab.processing.build.build_dataset` (episode logs),
:func:`~visclab.processing.mask_videos.import_masks` (mask videos) and
:func:`~visclab.processing.runner.build_store` share: parallelism, strictness, the split
and what to do with an existing dataset.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from visclab.processing.engines import Engine
from visclab.processing.splits import DEFAULT_VAL_FRACTION

ProgressCallback = Callable[[str, str | None], None]
"""Called once per input with its source and, when it was skipped, the reason."""


@dataclass(frozen=True)
class BuildOptions:
    """How a build runs and splits (the processing itself is the ``ProcessingConfig``).

    Attributes:
        workers: local processes (ignored with an ``engine``).
        strict: the first unusable input is fatal instead of skipped.
        test_fraction: share of videos held out for testing, drawn first.
        val_fraction: share of all videos for validation, drawn after the test videos.
        seed: the split's seed.
        folds: cross-validation folds instead of one validation split.
        force: replace an existing visclab dataset at ``out`` (never other files).
        on_progress: called as each input finishes.
        engine: where inputs are processed (default: a local pool of ``workers``).
    """

    workers: int = 1
    strict: bool = False
    test_fraction: float = 0.2
    val_fraction: float = DEFAULT_VAL_FRACTION
    seed: int = 0
    folds: int | None = None
    force: bool = False
    on_progress: ProgressCallback | None = None
    engine: Engine | None = None


DEFAULT_OPTIONS = BuildOptions()
"""One worker, skip unusable inputs, 20 % test and the default validation share, seed 0."""
