"""One episode log → one processed clip (trim → reduced decode → segment → crop)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from visclab.episode_log import EpisodeReader, inspect_log
from visclab.episode_log.summary import label_problem
from visclab.formats.build_config import ProcessingConfig
from visclab.formats.log_schema import EVENT_SETTLE_END
from visclab.masks.segmenters import make_segmenter
from visclab.processing.crop import crop_and_resize, resolve_scale
from visclab.processing.errors import ProcessingError
from visclab.processing.qa_filter import apply_qa
from visclab.processing.runner import (
    CropFacts,
    ProcessedClip,
    ProcessedVideo,
    crop_facts,
    processed_video,
    video_details,
)
from visclab.processing.trim import PushEnd, find_push_end, motion_resumes_ns

if TYPE_CHECKING:
    from visclab.episode_log import EpisodeReader
    from visclab.episode_log.written import WrittenLog
    from visclab.formats.log_schema import EpisodeMetadata
    from visclab.masks.segmenters.base import Segmenter

REDUCE_FACTORS = (8, 4, 2, 1)


def choose_reduce(image_width_px: int, config: ProcessingConfig) -> int:
    """The largest JPEG reduced-decode factor keeping ≥ ``segment_min_width_px`` columns."""
    for factor in REDUCE_FACTORS:
        if image_width_px / factor >= config.segment_min_width_px:
            return factor
    return 1


def _check_log(path: Path, camera: str | None = None) -> None:
    """Refuse truncated or frameless logs with a message that says what to do."""
    summary = inspect_log(path)
    if summary.truncated:
        raise ProcessingError(
            f"{path} is truncated (the recording crashed); repair it with "
            f"`visclab recover {path} -o FIXED.mcap` and build from the repaired file"
        )
    names = summary.metadata.camera_names()
    if camera is not None and camera not in names:
        raise ProcessingError(unknown_camera_message(camera, {str(path): names}))
    frames = summary.frames
    if camera is not None and camera != names[0]:
        found = summary.cameras.get(camera)
        frames = found.frames if found is not None else 0
    if frames == 0:
        which = "" if camera is None else f" from camera {camera!r}"
        raise ProcessingError(f"{path} has no camera frames{which}; record the episode again")


def camera_backend_of(meta: EpisodeMetadata, camera: str | None) -> str:
    """The backend a dataset entry names: the primary camera's, or for a further camera
    ``<its backend> (camera <name>)``."""
    if camera is None or camera == meta.camera_names()[0]:
        return meta.camera_backend
    return f"{meta.extra.get(f'camera.{camera}.backend', '')} (camera {camera})".lstrip()


def unknown_camera_message(camera: str, cameras: dict[str, list[str]]) -> str:
    """One message for ``--camera NAME`` that logs lack: the cameras they have."""
    have = sorted({name for names in cameras.values() for name in names})
    where = next(iter(cameras)) if len(cameras) == 1 else f"{len(cameras)} logs"
    return (
        f"--camera {camera}: {where} {'has' if len(cameras) == 1 else 'have'} no camera "
        f"{camera!r}; cameras: {', '.join(have)} (the default is each log's primary, its "
        "first camera)"
    )


def open_log(path: Path, camera: str | None = None) -> EpisodeReader:
    """Check the log (:func:`inspect_log` first: truncation, frames) and open it on
    ``camera`` (None: the primary camera)."""
    _check_log(path, camera)
    return EpisodeReader(path, camera=camera)


def clip_positions(
    reader: EpisodeReader | WrittenLog, config: ProcessingConfig
) -> tuple[int, PushEnd]:
    """Logged position of the clip's first frame, and the push end it follows.

    The clip must fit between the push end and the next motion (the measured speed rising
    again, or the ``settle_end`` event, whichever comes first).

    Raises:
        ProcessingError: no push found, or fewer than ``config.frames`` still frames.
    """
    events: dict[str, int] = {}
    for event in reader.events():
        events.setdefault(event.name, event.time_ns)
    state = reader.robot_state()
    push = find_push_end(state, events, config, str(reader.path))
    limits = [
        t
        for t in (motion_resumes_ns(state, push.time_ns, config), events.get(EVENT_SETTLE_END))
        if t is not None and t > push.time_ns
    ]
    times = reader.frame_times_ns()
    first = int(np.searchsorted(times, push.time_ns)) + config.offset_frames
    end = int(np.searchsorted(times, min(limits), side="right")) if limits else times.size
    available = max(end - first, 0)
    if available < config.frames:
        until = (
            f"before the robot moves again ({(min(limits) - push.time_ns) * 1e-9:.2f} s after "
            "the push end)"
            if limits and end < times.size
            else "in the log"
        )
        raise ProcessingError(
            f"{reader.path}: only {available} frames after the push end (+ offset "
            f"{config.offset_frames}) {until}, need {config.frames}; record a longer settle"
        )
    return first, push


def segment_clip(
    reader: EpisodeReader | WrittenLog, first: int, config: ProcessingConfig
) -> tuple[np.ndarray, int]:
    """Segmented masks (D, H/k, W/k) of the clip's frames, and the decode reduction k."""
    masks, reduce = segment_frames(reader, first, first + config.frames, config)
    if len(masks) != config.frames:
        raise ProcessingError(
            f"{reader.path}: decoded {len(masks)} frames, expected {config.frames}"
        )
    return masks, reduce


def segment_frames(
    reader: EpisodeReader | WrittenLog,
    start: int,
    stop: int,
    config: ProcessingConfig,
    segmenter: Segmenter | None = None,
) -> tuple[np.ndarray, int]:
    """Masks (n, H/k, W/k) of the logged frames ``start:stop`` (decoded reduced, by the
    largest k that keeps ``segment_min_width_px``, and segmented), and k."""
    width = next(reader.jpeg_frames(start, start + 1)).width
    reduce = choose_reduce(width, config)
    segmenter = segmenter or make_segmenter(config)
    images = [f.image for f in reader.frames(start, stop, reduce=reduce)]
    if not images:
        return np.zeros((0, 0, 0), dtype=np.uint8), reduce
    return segmenter.segment_many(images), reduce


@dataclass(frozen=True)
class ClipFacts:
    """What processing one log found: where its clip starts and how it was cut."""

    metadata: EpisodeMetadata
    push_end_ns: int
    push_end_method: str  # "state" (measured speed) or "event"
    first_position: int  # position of the clip's first frame among the log's frames
    first_frame_index: int  # that frame's camera index
    dropped_in_clip: int
    start_delay_s: float  # first clip frame's capture time after the push end (+ offset)
    reduce: int  # JPEG reduced-decode factor
    crop: CropFacts


def _process(
    path: Path, config: ProcessingConfig, *, labelled: bool = False, camera: str | None = None
) -> tuple[np.ndarray, ProcessingConfig, ClipFacts]:
    """Trim, segment, crop; ``labelled``: refuse a log whose label cannot go into a dataset
    (checked first, before any frame is decoded); ``camera``: whose frames (None: the
    primary camera's)."""
    reader = open_log(path, camera)
    if labelled:
        problem = label_problem(reader.metadata)
        if problem is not None:
            raise ProcessingError(f"{problem}; fix the episode's label and record it again")
    return _process_reader(reader, config)


def _process_reader(
    reader: EpisodeReader | WrittenLog, config: ProcessingConfig
) -> tuple[np.ndarray, ProcessingConfig, ClipFacts]:
    path = reader.path
    first, push = clip_positions(reader, config)
    masks, reduce = segment_clip(reader, first, config)
    config = resolve_scale(config, masks, str(path))
    crop = crop_and_resize(masks, config, str(path))
    indices = reader.frame_indices()[first : first + config.frames]
    times = reader.frame_times_ns()
    start_ns = int(times[first - config.offset_frames])
    facts = ClipFacts(
        metadata=reader.metadata,
        push_end_ns=int(push.time_ns),
        push_end_method=push.method,
        first_position=int(first),
        first_frame_index=int(indices[0]),
        dropped_in_clip=int(indices[-1] - indices[0] + 1 - indices.size),
        start_delay_s=round((start_ns - push.time_ns) * 1e-9, 6),
        reduce=int(reduce),
        crop=crop_facts(masks, crop),
    )
    return crop.frames, config, facts


def clip_from_log(path: Path | str, config: ProcessingConfig | None = None) -> np.ndarray:
    """One episode log processed as in a dataset: (D, h, w) uint8 0/1.

    Give a dataset's ``store.config`` to reproduce its processing (scale included).
    """
    return processed_clip_from_log(path, config).frames


def processed_clip_from_log(
    path: Path | str, config: ProcessingConfig | None = None
) -> ProcessedClip:
    """:func:`clip_from_log` with the surface motion its dataset entry would carry."""
    return _clip(_process(Path(path), config or ProcessingConfig()))


def processed_clip_from_reader(
    reader: EpisodeReader | WrittenLog, config: ProcessingConfig
) -> ProcessedClip:
    """:func:`processed_clip_from_log` on an open log, or on what a writer has written so
    far (the live estimate's final answer, computed before the log closes)."""
    return _clip(_process_reader(reader, config))


def _clip(processed: tuple[np.ndarray, ProcessingConfig, ClipFacts]) -> ProcessedClip:
    frames, _, facts = processed
    return ProcessedClip(frames, facts.crop.surface_motion_percent, facts.crop.motion_problem)


def process_log(path: Path, config: ProcessingConfig, camera: str | None = None) -> ProcessedVideo:
    """One input of :func:`build_dataset` (module-level, so a process pool can run it);
    ``camera``: the camera whose frames the clip is cut from (None: the primary camera).

    Raises:
        QaExcluded: ``--qa strict`` and the log fails QA (checked first: it costs less).
    """
    qa_failed = apply_qa(path, config)
    frames, config, facts = _process(path, config, labelled=True, camera=camera)
    meta = facts.metadata
    warnings = []
    if facts.start_delay_s > 2.5 / 30:
        warnings.append(
            f"the first frame after the push end comes {facts.start_delay_s:.3f} s after it "
            "(frames missing there)"
        )
    if facts.dropped_in_clip:
        warnings.append(f"{facts.dropped_in_clip} camera frames were dropped inside the clip")
    if facts.push_end_method == "event":
        warnings.append("push end taken from the push_end event (no settled speed in state)")
    if qa_failed is not None:
        warnings.append(qa_failed)
    details = video_details(
        path,
        session_id=meta.session_id,
        viscosity_provenance=meta.viscosity_provenance,
        concentration_percent=meta.concentration_percent,
        concentration_basis=meta.concentration_basis,
        temperature_c=meta.temperature_c,
        protocol_name=meta.protocol_name,
        robot_backend=meta.robot_backend,
        camera_backend=camera_backend_of(meta, camera),
        push_end_ns=facts.push_end_ns,
        push_end_method=facts.push_end_method,
        first_frame_index=facts.first_frame_index,
        dropped_frames_in_clip=facts.dropped_in_clip,
        clip_start_delay_s=facts.start_delay_s,
        decode_reduce=facts.reduce,
    )
    return processed_video(
        path,
        frames,
        config,
        facts.crop,
        details=details,
        warnings=warnings,
        id=meta.episode_id,
        sample=meta.sample,
        fluid_class=meta.fluid_class,
        viscosity_cp=float(meta.viscosity_cp),
        repetition=meta.repetition,
        source_frame_start=facts.first_position,
    )
