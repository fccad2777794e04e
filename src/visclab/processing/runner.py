"""Run one per-input worker over many inputs on an engine (:mod:`.engines`) and store them.

Shared by :func:`build_dataset` (logs) and :func:`import_masks` (mask videos). The first
input that processes fixes the dataset's crop scale (unless the config pins it), then
the others run in parallel with that scale; results are kept in sorted-source order, so
the bytes do not depend on the engine nor the number of workers.
"""

from __future__ import annotations

import functools
import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from visclab import __version__
from visclab.errors import VisclabError
from visclab.formats.build_config import ProcessingConfig
from visclab.formats.dataset_manifest import SURFACE_MOTION_MEASURE
from visclab.masks.errors import MaskError
from visclab.path_problems import why_unusable
from visclab.processing.engines import Engine, LocalEngine, LostWork
from visclab.processing.errors import ProcessingError
from visclab.processing.options import BuildOptions, ProgressCallback
from visclab.processing.splits import check_fractions
from visclab.processing.store import (
    DatasetStore,
    SkippedInput,
    VideoDetails,
    VideoEntry,
    check_can_write,
    write_store,
)

"""Called after each input with (source, skip reason or None)."""


@dataclass
class ProcessedVideo:
    entry: VideoEntry
    frames: np.ndarray  # (D, h, w) uint8 0/1
    config: ProcessingConfig  # the config it was processed with (scale resolved)


@dataclass(frozen=True)
class ProcessedClip:
    """One source processed as a dataset's video, outside a dataset (for ``predict``):
    the stored frames, the surface motion its entry would carry, and why it carries none
    where its masks could not be measured."""

    frames: np.ndarray  # (D, h, w) uint8 0/1
    surface_motion_percent: tuple[float, ...] | None
    motion_problem: str | None = None


Worker = Callable[[Path, ProcessingConfig], ProcessedVideo]
Source = Path | str
"""A local file, or the URL of one in object storage (see :mod:`visclab.storage`)."""
Reuse = Callable[[Source, str], ProcessedVideo | None]
"""Looks an input (and its sha256) up in an earlier dataset: its stored result, or None."""


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


MOTION_NOT_MEASURED = "surface motion not measured"
"""How an entry's warning says its clip's surface motion could not be measured."""


@dataclass(frozen=True)
class CropFacts:
    """What cropping found for one video: the segmented image's (w, h), the crop box
    (x, y, w, h) in its pixels, the share of the clip's fluid pixels inside the box, and
    the clip's surface motion measured inside the box before the resize (None for a clip
    too short for it, or with why the masks could not be measured)."""

    source_size: tuple[int, int]
    crop_box: tuple[int, int, int, int]
    kept_fraction: float
    surface_motion_percent: tuple[float, ...] | None = None
    motion_problem: str | None = None


def crop_facts(masks: np.ndarray, crop) -> CropFacts:
    """The :class:`CropFacts` of ``crop`` (a :class:`~visclab.processing.crop.CropResult`)
    cut from the segmented ``masks`` (D, H, W)."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.masks.surface import MOTION_FRAMES, surface_motion_percent

    motion, problem = None, None
    if len(crop.window) >= MOTION_FRAMES:
        try:
            motion = surface_motion_percent(crop.window)
        except MaskError as error:
            problem = str(error)
    return CropFacts(
        source_size=(int(masks.shape[2]), int(masks.shape[1])),
        crop_box=tuple(int(v) for v in crop.box),  # type: ignore[arg-type]
        kept_fraction=round(float(crop.kept_fraction), 6),
        surface_motion_percent=motion,
        motion_problem=problem,
    )


def processed_video(
    path: Path,
    frames: np.ndarray,
    config: ProcessingConfig,
    facts: CropFacts,
    *,
    details: VideoDetails,
    warnings: Sequence[str] = (),
    **entry_fields: Any,
) -> ProcessedVideo:
    """A worker's result for ``path``: its entry with the crop ``facts`` and the file's
    sha256. A crop that keeps less than ``config.min_kept_fraction`` of the fluid pixels
    adds a warning before ``warnings``."""
    kept = facts.kept_fraction
    crop_warnings = []
    if kept < config.min_kept_fraction:
        crop_warnings.append(
            f"crop keeps {kept:.1%} of the fluid pixels (< {config.min_kept_fraction:.0%})"
        )
    if facts.motion_problem is not None:
        crop_warnings.append(f"{MOTION_NOT_MEASURED}: {facts.motion_problem}")
    try:
        entry = VideoEntry(
            **entry_fields,
            source=str(path),
            sha256=file_sha256(path),
            source_size=facts.source_size,
            crop_box=facts.crop_box,
            fluid_kept_fraction=kept,
            surface_motion_percent=facts.surface_motion_percent,
            surface_motion_measure=(
                None if facts.surface_motion_percent is None else SURFACE_MOTION_MEASURE
            ),
            details=details,
            warnings=[*crop_warnings, *warnings],
        )
    except ValueError as error:  # pydantic's ValidationError: a label or fact out of range
        raise _unusable(path, error) from None
    return ProcessedVideo(entry=entry, frames=frames, config=config)


def video_details(path: Path, **fields: Any) -> VideoDetails:
    """``path``'s :class:`VideoDetails`; a fact out of range makes the input unusable."""
    try:
        return VideoDetails(**fields)
    except ValueError as error:  # pydantic's ValidationError
        raise _unusable(path, error, "details.") from None


def _unusable(path: Path, error: ValueError, prefix: str = "") -> ProcessingError:
    first = error.errors()[0] if hasattr(error, "errors") else {"loc": (), "msg": str(error)}
    location = ".".join(map(str, first["loc"]))
    field = prefix + location if location else "entry"
    return ProcessingError(
        f"{path}: {field} = {first.get('input')!r}: {first['msg']}; this input cannot go "
        "into a dataset"
    )


def find_inputs(inputs: Sequence[Path | str], patterns: Sequence[str], what: str) -> list[Source]:
    """:func:`expand_inputs`, refusing an empty result (``what``: e.g. "episode logs (*.mcap)")."""
    sources = expand_inputs(inputs, patterns)
    if not sources:
        raise ProcessingError(f"no {what} found in {', '.join(map(str, inputs))}")
    return sources


def _attempt(
    worker: Worker, config: ProcessingConfig, source: Source
) -> ProcessedVideo | SkippedInput | str:
    """Run ``worker``; a user-fixable problem becomes its message (the skip reason), a QA
    failure under ``--qa strict`` the input left out with its checks.

    A URL is read into a local copy next to the worker first (:func:`staged`); the result
    and any message name the URL, not the copy.
    """
    # Lazy: `visclab --help` must not load cv2 or mcap etc.
    from visclab.processing.qa_filter import QaExcluded
    from visclab.storage import is_url, staged

    if not is_url(source):
        try:
            return worker(Path(source), config)
        except QaExcluded as excluded:
            return excluded.skipped(str(source))
        except VisclabError as error:
            return str(error)
    url = str(source)
    local = None
    try:
        with staged(url) as local:
            outcome = worker(local, config)
    except QaExcluded as excluded:
        return excluded.skipped(url)
    except VisclabError as error:
        return str(error).replace(str(local), url) if local is not None else str(error)
    outcome.entry.source = url
    return outcome


def source_sha256(source: Source) -> str | ProcessingError:
    """sha256 of a local file or a URL's object (an error is returned, for the engine)."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.storage import is_url, url_sha256

    try:
        return url_sha256(str(source)) if is_url(source) else file_sha256(Path(source))
    except VisclabError as error:
        return ProcessingError(str(error))
    except OSError as error:
        return ProcessingError(f"{source} cannot be read ({error.strerror or error})")


def _skip(source: Source, reason: str, strict: bool) -> SkippedInput:
    if strict:
        raise ProcessingError(f"{source}: {reason} (stopped because of --strict)")
    return SkippedInput(source=str(source), reason=reason)


def run_inputs(
    sources: Sequence[Source],
    worker: Worker,
    config: ProcessingConfig,
    *,
    workers: int = 1,
    strict: bool = False,
    on_progress: ProgressCallback | None = None,
    reuse: Reuse | None = None,
    engine: Engine | None = None,
) -> tuple[list[ProcessedVideo], list[SkippedInput], ProcessingConfig]:
    """Process ``sources`` (already sorted); return results, skipped inputs, resolved config.

    ``engine`` runs the work (default: a :class:`LocalEngine` of ``workers`` processes).
    With ``reuse`` (which needs a config with its scale pinned) inputs found in an
    earlier dataset take their stored result instead of being processed again (their
    sha256 is computed on the engine too: a URL is read where the work runs).
    """
    engine = engine or LocalEngine(workers)
    results: dict[int, ProcessedVideo] = {}
    skipped: dict[int, SkippedInput] = {}

    def record(index: int, outcome: ProcessedVideo | SkippedInput | str | LostWork) -> None:
        if isinstance(outcome, LostWork):
            outcome = outcome.reason
        if isinstance(outcome, SkippedInput):  # left out by QA: not a bad log, even --strict
            skipped[index] = outcome
            reason: str | None = outcome.reason
        elif isinstance(outcome, str):
            skipped[index] = _skip(sources[index], outcome, strict)
            reason = outcome
        else:
            results[index] = outcome
            reason = None
        if on_progress is not None:
            on_progress(str(sources[index]), reason)

    pending = list(range(len(sources)))
    if reuse is not None:
        if config.pixels_per_cm is None:
            raise ProcessingError("reusing an earlier dataset needs its crop scale in the config")
        # Where the work runs remotely, the bytes are read there; locally, hashing is
        # disk-bound and a pool would only add its start-up.
        hasher = engine if engine.name != "local" else LocalEngine(1)
        fresh = []
        for index, digest in sorted(hasher.imap_unordered(source_sha256, sources)):
            if isinstance(digest, LostWork):
                fresh.append(index)  # the worker processing it reports the failure
                continue
            if isinstance(digest, ProcessingError):
                raise digest
            found = reuse(sources[index], digest)
            if found is None:
                fresh.append(index)
            else:
                record(index, found)
        pending = fresh
    while pending and config.pixels_per_cm is None:  # the first good input sets the scale
        index = pending.pop(0)
        [(_, outcome)] = engine.imap_unordered(
            functools.partial(_attempt, worker, config), [sources[index]]
        )
        record(index, outcome)
        if isinstance(outcome, ProcessedVideo):
            config = outcome.config
    task = functools.partial(_attempt, worker, config)
    for position, outcome in engine.imap_unordered(task, [sources[i] for i in pending]):
        record(pending[position], outcome)
    ordered = [results[i] for i in sorted(results)]
    return ordered, [skipped[i] for i in sorted(skipped)], config


def _drop_duplicate_ids(
    results: list[ProcessedVideo], strict: bool
) -> tuple[list[ProcessedVideo], list[SkippedInput]]:
    """Keep the first input of each video id (e.g. a log and its recovered copy)."""
    first: dict[str, str] = {}
    kept, skipped = [], []
    for result in results:
        video_id = result.entry.id
        if video_id in first:
            reason = f"same video id {video_id!r} as {first[video_id]}: a copy of one episode"
            skipped.append(_skip(result.entry.source, reason, strict))
            continue
        first[video_id] = result.entry.source
        kept.append(result)
    return kept, skipped


def build_store(
    sources: Sequence[Source],
    out: Path,
    worker: Worker,
    config: ProcessingConfig,
    options: BuildOptions,
    *,
    kind: str,
    pre_skipped: Sequence[SkippedInput] = (),
    reuse: Reuse | None = None,
    reused_ids: Callable[[], list[str]] | None = None,
) -> DatasetStore:
    """Process ``sources`` and write the dataset at ``out`` (see :func:`write_store`)."""
    out = Path(out)
    check_can_write(out, options.force)
    check_folds(options.folds, len(sources))
    check_fractions(options.test_fraction, options.val_fraction)
    started = time.time()
    engine = options.engine
    results, skipped, resolved = run_inputs(
        sources,
        worker,
        config,
        workers=options.workers,
        strict=options.strict,
        on_progress=options.on_progress,
        reuse=reuse,
        engine=engine,
    )
    results, duplicates = _drop_duplicate_ids(results, options.strict)
    skipped = sorted([*pre_skipped, *skipped, *duplicates], key=lambda s: s.source)
    if not results:
        reasons = "; ".join(f"{_name(s.source)}: {s.reason}" for s in skipped[:5])
        total = len(sources) + len(pre_skipped)
        raise ProcessingError(f"none of the {total} inputs could be processed ({reasons})")

    build_info = {
        "built_at_unix_s": round(started, 3),
        "duration_s": round(time.time() - started, 3),
        "workers": engine.workers if engine else options.workers,
        "engine": engine.name if engine else "local",
        "software_version": __version__,
        "note": "not covered by the byte-identical rebuild promise (frames.npy, manifest.json)",
        "reused_videos": reused_ids() if reused_ids else [],
    }
    return write_store(
        out,
        [r.entry for r in results],
        [r.frames for r in results],
        resolved,
        test_fraction=options.test_fraction,
        seed=options.seed,
        folds=options.folds,
        val_fraction=options.val_fraction,
        skipped=skipped,
        force=options.force,
        kind=kind,
        build_info=build_info,
    )


def check_folds(folds: int | None, input_count: int) -> None:
    """Refuse, before any input is processed, more folds than inputs (each fold needs a
    video, and no input can give more than one)."""
    if folds is not None and folds > input_count:
        raise ProcessingError(
            f"--folds {folds} needs at least {folds} videos, but only {input_count} "
            f"{'input was' if input_count == 1 else 'inputs were'} found: use --folds "
            f"{input_count} or fewer, or add inputs"
        )


def _name(source: str) -> str:
    return source.rstrip("/").rsplit("/", 1)[-1]


def expand_inputs(inputs: Sequence[Path | str], patterns: Sequence[str]) -> list[Source]:
    """Files and folders (searched recursively for ``patterns``) → sorted unique files;
    URLs (``s3://…``, ``file://…``, globs) are listed through :mod:`visclab.storage`."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.storage import StorageError, expand_mixed, is_url

    if any(is_url(item) for item in inputs):
        try:
            return expand_mixed(inputs, patterns, _expand_paths)
        except StorageError as error:
            raise ProcessingError(str(error)) from None
    return list(_expand_paths(inputs, patterns))


def _expand_paths(inputs: Sequence[Path | str], patterns: Sequence[str]) -> list[Path]:
    """Files, and a folder's files (recursively) whose names match ``patterns`` as
    :func:`visclab.storage.name_matches` reads them."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.storage import name_matches

    found: set[Path] = set()
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found.update(
                p.resolve()
                for p in path.rglob("*")
                if name_matches(p.name, patterns) and p.is_file()
            )
        elif path.is_file():
            found.add(path.resolve())
        else:
            raise ProcessingError(
                f"input {path} {why_unusable(path)}: give log/video files or folders"
            )
    return sorted(found)
