"""``build_dataset``: episode logs (files or session folders) → a dataset."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from visclab.processing.config import ProcessingConfig
from visclab.processing.errors import ProcessingError
from visclab.processing.from_logs import process_log
from visclab.processing.runner import ProgressCallback, build_store, expand_inputs
from visclab.processing.store import DatasetStore

LOG_PATTERNS = ("*.mcap", "*.mcap.partial")  # partial = a crashed recording: reported


def build_dataset(
    inputs: Sequence[Path | str],
    out: Path | str,
    config: ProcessingConfig | None = None,
    *,
    workers: int = 1,
    strict: bool = False,
    test_fraction: float = 0.2,
    seed: int = 0,
    folds: int | None = None,
    force: bool = False,
    on_progress: ProgressCallback | None = None,
) -> DatasetStore:
    """Process every log (``*.mcap`` found under folders, recursively) into ``out``.

    Bad logs (truncated, no frames, no push, too few frames, unreadable) are skipped and
    listed with their reason in the manifest; ``strict`` makes the first one fatal.

    Raises:
        ProcessingError: no logs found, ``out`` exists (without ``force``), no log usable,
            a bad log under ``strict``.
    """
    sources = expand_inputs(inputs, LOG_PATTERNS)
    if not sources:
        raise ProcessingError(f"no episode logs (*.mcap) found in {', '.join(map(str, inputs))}")
    return build_store(
        sources,
        Path(out),
        process_log,
        config or ProcessingConfig(),
        kind="logs",
        workers=workers,
        strict=strict,
        test_fraction=test_fraction,
        seed=seed,
        folds=folds,
        force=force,
        on_progress=on_progress,
    )
