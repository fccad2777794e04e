"""``build_dataset``: episode logs (files or session folders) → a dataset."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from visclab.episode_log import EpisodeReader
from visclab.episode_log.errors import LogError
from visclab.formats.build_config import ProcessingConfig
from visclab.masks.errors import MaskError
from visclab.masks.segmenters import make_segmenter
from visclab.masks.surface import MOTION_FRAMES
from visclab.processing.attempts import excluded_by_sessions
from visclab.processing.errors import ProcessingError
from visclab.processing.from_logs import process_log, unknown_camera_message
from visclab.processing.options import DEFAULT_OPTIONS, BuildOptions
from visclab.processing.remote_sessions import excluded_by_remote_sessions
from visclab.processing.runner import (
    MOTION_NOT_MEASURED,
    ProcessedVideo,
    Reuse,
    Source,
    build_store,
    find_inputs,
)
from visclab.processing.store import DatasetStore, SkippedInput, VideoEntry

LOG_PATTERNS = ("*.mcap", "*.mcap.partial")  # partial = a crashed recording: reported


def build_dataset(
    inputs: Sequence[Path | str],
    out: Path | str,
    config: ProcessingConfig | None = None,
    options: BuildOptions = DEFAULT_OPTIONS,
    *,
    reuse: Path | str | None = None,
    camera: str | None = None,
) -> DatasetStore:
    """Process every log (``*.mcap`` found under folders, recursively) into ``out``.

    Bad logs (truncated, no frames, no push, too few frames, unreadable) are skipped and
    listed with their reason in the manifest; ``strict`` makes the first one fatal.

    ``options.engine``: where logs are processed (default: a local pool of
    ``options.workers``); inputs may be URLs (``s3://bucket/sessions/``, globs), read by
    the worker that processes them.

    ``reuse``: an earlier dataset built from logs with the same config (its crop scale is
    adopted when ``config`` leaves it open): logs whose sha256 it already holds are taken
    from it instead of being decoded and segmented again; the result is the same as a
    full build with that dataset's config (the ids reused are listed in ``build.json``).

    ``camera``: the camera of each log whose frames make its clip (``build-dataset
    --camera NAME``); None: each log's primary camera. A name no local log has is one
    error listing the cameras they have; a log without it is skipped with that reason.

    Raises:
        ProcessingError: no logs found, ``out`` exists (without ``force``), no log usable,
            a bad log under ``strict``.
    """
    sources = find_inputs(inputs, LOG_PATTERNS, "episode logs (*.mcap)")
    # Of a session, only each episode's recorded attempt (visclab.processing.attempts).
    named = {str(item) for item in inputs}
    excluded: dict[Source, str] = {}
    local = [s for s in sources if isinstance(s, Path)]
    excluded.update(
        excluded_by_sessions(local, [Path(item) for item in named if Path(item).is_file()])
    )
    urls = [s for s in sources if not isinstance(s, Path)]
    if urls:
        excluded.update(excluded_by_remote_sessions(urls, named))
    sources = [s for s in sources if s not in excluded]
    config = config or ProcessingConfig()
    check_segmenter(config)
    lookup, reused = None, []
    if camera is not None:
        _check_camera(camera, [s for s in sources if isinstance(s, Path)])
    if reuse is not None:
        config, lookup, reused = _reuse_lookup(Path(reuse), config, camera)
    worker = process_log if camera is None else functools.partial(process_log, camera=camera)
    return build_store(
        sources,
        Path(out),
        worker,
        config,
        options,
        kind="logs",
        reuse=lookup,
        reused_ids=lambda: list(reused),
        pre_skipped=[SkippedInput(source=str(p), reason=r) for p, r in excluded.items()],
    )


def _check_camera(camera: str, logs: list[Path]) -> None:
    """``--camera NAME`` that none of the (local) logs has: one error naming theirs."""

    cameras: dict[str, list[str]] = {}
    for path in logs:
        try:
            names = EpisodeReader(path).cameras
        except LogError:  # an unreadable log is skipped later, with its own reason
            continue
        if camera in names:
            return
        cameras[str(path)] = names
    if cameras:
        raise ProcessingError(unknown_camera_message(camera, cameras))


def check_segmenter(config: ProcessingConfig) -> None:
    """Load the configured segmenter once, before any log: a bad model file or setting is
    one error for the whole build, not the same skip reason for every log."""
    if config.segmenter == "color":
        return

    try:
        make_segmenter(config)
    except MaskError as error:
        raise ProcessingError(f"segmenter {config.segmenter!r}: {error}") from None


def _reuse_lookup(
    path: Path, config: ProcessingConfig, camera: str | None = None
) -> tuple[ProcessingConfig, Reuse, list[str]]:
    """The config to build with, a sha256 lookup into the old dataset, the ids it reused."""
    old = DatasetStore.open(path)
    if old.manifest.kind != "logs":
        raise ProcessingError(f"--reuse {path}: it was not built from logs")
    if config.pixels_per_cm is None:
        config = config.model_copy(
            update={
                "pixels_per_cm": old.config.pixels_per_cm,
                "scale_reference_width_px": old.config.scale_reference_width_px,
            }
        )
    if config.config_hash() != old.config_hash:
        new, before = config.model_dump(), old.config.model_dump()
        changed = sorted(k for k in new if new[k] != before.get(k))
        raise ProcessingError(
            f"--reuse {path}: its processing config differs ({', '.join(changed)}); "
            "build without --reuse to reprocess everything"
        )
    by_sha = {video.sha256: i for i, video in enumerate(old.videos)}
    reused: list[str] = []

    def lookup(source: Source, sha256: str) -> ProcessedVideo | None:
        index = by_sha.get(sha256)
        if index is None or _lacks_motion(old.videos[index], config):
            return None
        backend = old.videos[index].details.camera_backend or ""
        if backend.endswith(")") != (camera is not None) or (
            camera is not None and not backend.endswith(f"(camera {camera})")
        ):
            return None  # built from another camera: processed again
        entry = VideoEntry.from_json(old.videos[index].to_json())
        entry.source = str(source)
        reused.append(entry.id)
        return ProcessedVideo(entry=entry, frames=np.array(old.video_frames(index)), config=config)

    return config, lookup, reused


def _lacks_motion(entry: VideoEntry, config: ProcessingConfig) -> bool:
    """Whether an earlier dataset's entry misses the surface motion a build now measures
    (a dataset built before it was, or before today's measure): such an input is processed
    again, not reused."""

    return (
        entry.current_surface_motion() is None
        and config.frames >= MOTION_FRAMES
        and not any(w.startswith(MOTION_NOT_MEASURED) for w in entry.warnings)
    )
