"""The dataset store: every video's mask frames once, a manifest, windows as views.

On-disk layout (see ``docs/dataset-format.md``)::

    datasets/<name>/frames.npy      all videos' frames concatenated: (N_total, h, ceil(w/8))
                                    np.packbits along w (default) or uint8 0/1 (N_total, h, w)
    datasets/<name>/manifest.json   per-video entries, config + hash, splits, skipped inputs
    datasets/<name>/build.json      when/how it was built (not part of the byte-identity promise)

:func:`write_store` is the only writer; it writes into ``<out>.tmp-XXXX/`` and renames at
the end, so an interrupted build never leaves a half dataset under ``<out>``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from visclab.processing.config import ProcessingConfig, parse_config
from visclab.processing.errors import ProcessingError
from visclab.processing.splits import (
    DEFAULT_VAL_FRACTION,
    holdout_split,
    k_folds,
    stratum_keys,
    validation_count,
    validation_members,
)

FORMAT_NAME = "visclab.dataset"
FORMAT_VERSION = 1
FRAMES_FILE = "frames.npy"
MANIFEST_FILE = "manifest.json"
BUILD_FILE = "build.json"

Split = Literal["train", "val", "test", "all"]
SPLITS = ("train", "val", "test")
Encoding = Literal["packbits", "uint8"]
ENCODINGS = ("packbits", "uint8")


@dataclass
class VideoEntry:
    """One processed video of a dataset (one row of the manifest).

    ``crop_box`` is ``(x, y, w, h)`` in pixels of the segmented source image, whose size
    is ``source_size`` ``(w, h)``; ``fluid_kept_fraction`` is the share of the cleaned
    fluid pixels of the whole clip that fall inside the crop.
    """

    id: str
    sample: str
    fluid_class: str
    viscosity_cp: float
    source: str
    sha256: str
    frame_count: int = 0
    frame_offset: int = 0
    split: str = "train"
    fold: int | None = None
    repetition: int | None = None
    source_frame_start: int | None = None
    source_size: tuple[int, int] | None = None
    crop_box: tuple[int, int, int, int] | None = None
    fluid_kept_fraction: float | None = None
    details: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> VideoEntry:
        known = {f.name for f in fields(cls)}
        kwargs = {k: v for k, v in data.items() if k in known}
        for name in ("source_size", "crop_box"):
            if kwargs.get(name) is not None:
                kwargs[name] = tuple(kwargs[name])
        return cls(**kwargs)


@dataclass(frozen=True)
class SkippedInput:
    """An input that is not in the dataset, and why."""

    source: str
    reason: str


def _dumps(data: Any) -> str:
    return json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n"


def _check_frames(entry: VideoEntry, clip: np.ndarray, config: ProcessingConfig) -> np.ndarray:
    shape = (config.height, config.width)
    if clip.ndim != 3 or clip.shape[1:] != shape:
        raise ProcessingError(
            f"video {entry.id}: frames have shape {clip.shape}, "
            f"expected (D, {shape[0]}, {shape[1]})"
        )
    if clip.shape[0] <= config.window:
        raise ProcessingError(
            f"video {entry.id}: {clip.shape[0]} frames, need more than the window ({config.window})"
        )
    if clip.dtype == np.bool_:
        return clip.astype(np.uint8)
    if clip.dtype != np.uint8 or int(clip.max(initial=0)) > 1:
        raise ProcessingError(f"video {entry.id}: frames must be uint8 0/1 or bool masks")
    return clip


def _split_block(
    entries: Sequence[VideoEntry],
    test_fraction: float,
    seed: int,
    folds: int | None,
    val_fraction: float = 0.0,
) -> dict[str, Any]:
    """Assign ``split`` and ``fold`` in place; return the manifest's ``split`` record."""
    classes = [e.fluid_class for e in entries]
    samples = [e.sample for e in entries]
    keys = stratum_keys(classes, samples)
    splits = holdout_split(keys, test_fraction, seed, val_fraction)
    fold_ids: list[int | None] = list(k_folds(keys, folds, seed)) if folds else [None] * len(keys)
    for entry, split, fold in zip(entries, splits, fold_ids, strict=True):
        entry.split = split
        entry.fold = fold
    return {
        "test_fraction": test_fraction,
        "val_fraction": val_fraction,
        "seed": seed,
        "folds": folds,
        "stratified_by": "fluid_class" if len(set(classes)) > 1 else "sample",
    }


def _manifest(
    entries: Sequence[VideoEntry],
    config: ProcessingConfig,
    split_block: dict[str, Any],
    skipped: Sequence[SkippedInput],
    total_frames: int,
    kind: str,
    encoding: str,
) -> dict[str, Any]:
    from visclab import __version__

    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "software_version": __version__,
        "config": config.model_dump(mode="json"),
        "config_hash": config.config_hash(),
        "window": config.window,
        "frame_shape": [config.height, config.width],
        "frames_file": FRAMES_FILE,
        "frames_dtype": "uint8",
        "frames_encoding": encoding,
        "frames_total": total_frames,
        "windows_per_video": "frame_count - window (D - d, as in the paper)",
        "classes": sorted({e.fluid_class for e in entries}),
        "split": split_block,
        "videos": [e.to_json() for e in entries],
        "skipped": [asdict(s) for s in skipped],
    }


def _install(tmp: Path, out: Path, force: bool) -> None:
    """Rename the finished ``tmp`` folder to ``out`` (replacing it only with ``force``)."""
    if out.exists():
        check_can_write(out, force)
        old = Path(tempfile.mkdtemp(prefix=out.name + ".old-", dir=out.parent))
        old.rmdir()
        out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(out)


def _is_dataset(path: Path) -> bool:
    try:
        return json.loads((path / MANIFEST_FILE).read_text()).get("format") == FORMAT_NAME
    except (OSError, ValueError, AttributeError):
        return False


def check_can_write(out: Path, force: bool) -> None:
    """Fail early (before any work) when ``out`` exists and may not be replaced.

    ``force`` replaces only a visclab dataset (or an empty folder): a typo such as
    ``--out sessions --force`` must never delete recordings.
    """
    if not out.exists():
        return
    if not force:
        raise ProcessingError(
            f"dataset {out} already exists: choose another --out or pass --force to replace it"
        )
    if out.is_dir() and (_is_dataset(out) or not any(out.iterdir())):
        return
    raise ProcessingError(
        f"{out} exists and is not a visclab dataset: not replacing it, even with --force; "
        "choose another --out"
    )


def write_store(
    out: Path | str,
    videos: Sequence[VideoEntry],
    frames: Sequence[np.ndarray],
    config: ProcessingConfig,
    *,
    test_fraction: float = 0.2,
    seed: int = 0,
    folds: int | None = None,
    val_fraction: float = DEFAULT_VAL_FRACTION,
    skipped: Iterable[SkippedInput] = (),
    force: bool = False,
    kind: str = "logs",
    build_info: dict[str, Any] | None = None,
    encoding: Encoding = "packbits",
) -> DatasetStore:
    """Write a dataset atomically and return it opened.

    Args:
        out: the dataset folder to create.
        videos: one entry per video; ``frame_offset``, ``frame_count``, ``split`` and
            ``fold`` are (re)computed here. Order is kept: callers sort for determinism.
        frames: per video a (D, h, w) uint8 0/1 (or bool) array matching ``config``.
        config: the resolved processing config stored with the dataset.
        test_fraction, seed, folds, val_fraction: the video-level split (see
            :mod:`.splits`).
        skipped: inputs left out, with their reasons, recorded in the manifest.
        force: replace an existing dataset at ``out``.
        kind: ``"logs"`` or ``"mask_videos"`` (recorded).
        build_info: extra non-deterministic facts for ``build.json`` (times, command).
        encoding: ``"packbits"`` (8 pixels a byte along w, 1/8 of the bytes; unpacked
            into memory once at open) or ``"uint8"`` (one byte a pixel, memory-mapped).

    Raises:
        ProcessingError: bad shapes or values, duplicate ids, no videos, ``out`` exists.
    """
    out = Path(out)
    check_can_write(out, force)
    if encoding not in ENCODINGS:
        raise ProcessingError(f"unknown frames encoding {encoding!r}: use one of {ENCODINGS}")
    if len(videos) != len(frames):
        raise ProcessingError(f"{len(videos)} video entries but {len(frames)} frame arrays")
    if not videos:
        raise ProcessingError(f"no video could be processed for {out}: nothing to write")
    ids = [v.id for v in videos]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        raise ProcessingError(
            f"duplicate video ids {duplicates}: each input must be a different episode/video"
        )
    entries = [VideoEntry.from_json(v.to_json()) for v in videos]
    clips = [_check_frames(e, np.asarray(c), config) for e, c in zip(entries, frames, strict=True)]
    offset = 0
    for entry, clip in zip(entries, clips, strict=True):
        entry.frame_offset = offset
        entry.frame_count = int(clip.shape[0])
        offset += entry.frame_count
    split_block = _split_block(entries, test_fraction, seed, folds, val_fraction)

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=out.name + ".tmp-", dir=out.parent))
    try:
        row_bytes = config.width if encoding == "uint8" else (config.width + 7) // 8
        array = np.lib.format.open_memmap(
            tmp / FRAMES_FILE, mode="w+", dtype=np.uint8, shape=(offset, config.height, row_bytes)
        )
        for entry, clip in zip(entries, clips, strict=True):
            stored = clip if encoding == "uint8" else np.packbits(clip, axis=-1)
            array[entry.frame_offset : entry.frame_offset + entry.frame_count] = stored
        array.flush()
        del array
        manifest = _manifest(entries, config, split_block, list(skipped), offset, kind, encoding)
        (tmp / MANIFEST_FILE).write_text(_dumps(manifest))
        (tmp / BUILD_FILE).write_text(_dumps(build_info or {}))
        _install(tmp, out, force)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return DatasetStore.open(out)


class DatasetStore:
    """A dataset opened read-only; windows are zero-copy views of the frames.

    ``uint8`` datasets are memory-mapped; ``packbits`` datasets (the default: 1/8 of the
    bytes on disk) are unpacked into one in-memory uint8 array when opened.
    """

    def __init__(self, path: Path, manifest: dict[str, Any], frames: np.ndarray) -> None:
        self.path = path
        self.manifest = manifest
        self._frames = frames
        try:
            self.config: ProcessingConfig = parse_config(manifest["config"], source=str(path))
        except ProcessingError as error:
            raise ProcessingError(
                f"{error}; the dataset was built by another visclab version: rebuild it"
            ) from error
        self.config_hash: str = manifest["config_hash"]
        self.window: int = int(manifest["window"])
        self.frame_shape: tuple[int, int] = tuple(manifest["frame_shape"])  # type: ignore[assignment]
        self.videos: list[VideoEntry] = [VideoEntry.from_json(v) for v in manifest["videos"]]
        self.classes: list[str] = list(manifest["classes"])
        self.skipped: list[SkippedInput] = [SkippedInput(**s) for s in manifest["skipped"]]
        self._offsets = np.array([v.frame_offset for v in self.videos], dtype=np.int64)
        self._window_counts = (
            np.array([v.frame_count for v in self.videos], dtype=np.int64) - self.window
        )

    @classmethod
    def open(cls, path: Path | str) -> DatasetStore:
        """Open ``path`` (a dataset folder).

        Raises:
            ProcessingError: missing folder or files, foreign or newer format, size mismatch.
        """
        path = Path(path)
        manifest_path = path / MANIFEST_FILE
        if not manifest_path.is_file():
            raise ProcessingError(
                f"{path} is not a dataset (no {MANIFEST_FILE}): build one with "
                "`visclab build-dataset` or `visclab import-masks`"
            )
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ProcessingError(
                f"cannot read {manifest_path}: {error}; rebuild the dataset"
            ) from error
        if manifest.get("format") != FORMAT_NAME:
            raise ProcessingError(f"{manifest_path} is not a visclab dataset manifest")
        version = manifest.get("format_version")
        if version != FORMAT_VERSION:
            raise ProcessingError(
                f"{path} has dataset format version {version}; this visclab reads version "
                f"{FORMAT_VERSION}: rebuild the dataset or upgrade visclab"
            )
        try:
            frames = np.load(path / manifest["frames_file"], mmap_mode="r")
        except (OSError, ValueError) as error:
            raise ProcessingError(
                f"cannot read the frames of {path}: {error}; rebuild it"
            ) from error
        encoding = manifest.get("frames_encoding", "uint8")
        height, width = manifest["frame_shape"]
        row_bytes = width if encoding == "uint8" else (width + 7) // 8
        expected = (manifest["frames_total"], height, row_bytes)
        if frames.shape != expected or frames.dtype != np.uint8 or encoding not in ENCODINGS:
            raise ProcessingError(
                f"{path}/{FRAMES_FILE} has shape {frames.shape} {frames.dtype}, the manifest says "
                f"{expected} uint8 ({encoding}): the dataset is damaged, rebuild it"
            )
        if encoding == "packbits":
            frames = np.unpackbits(frames, axis=-1, count=width)
            frames.flags.writeable = False
        return cls(path, manifest, frames)

    # -- frames and windows -------------------------------------------------------------
    @property
    def frames(self) -> np.ndarray:
        """All frames, (N_total, h, w) uint8 0/1, read-only."""
        return self._frames

    def __len__(self) -> int:
        return len(self.videos)

    def video_frames(self, i: int) -> np.ndarray:
        """Video ``i``'s frames (D, h, w) uint8 0/1: a read-only view, no copy."""
        entry = self.videos[i]
        return self._frames[entry.frame_offset : entry.frame_offset + entry.frame_count]

    def window_count(self, i: int) -> int:
        """D − d windows (the paper's count; the last possible window is dropped)."""
        return self.videos[i].frame_count - self.window

    def windows(self, i: int) -> np.ndarray:
        """Video ``i``'s sliding windows (D − d, d, h, w): a zero-copy, read-only view."""
        clip = self.video_frames(i)
        view = np.lib.stride_tricks.sliding_window_view(clip, self.window, axis=0)
        # sliding_window_view puts the window axis last and yields D − d + 1 windows.
        return np.moveaxis(view, -1, 1)[: self.window_count(i)]

    def window_batch(
        self, video_indices: Sequence[int] | np.ndarray, starts: Sequence[int] | np.ndarray
    ) -> np.ndarray:
        """Windows ``(video_indices[k], starts[k])`` as one (B, d, h, w) uint8 array (a copy).

        One fancy-indexing read of the frames: the fast path for training loops.
        """
        videos = np.asarray(video_indices, dtype=np.int64)
        starts_arr = np.asarray(starts, dtype=np.int64)
        if videos.shape != starts_arr.shape or videos.ndim != 1:
            raise ProcessingError("window_batch needs two 1-D sequences of equal length")
        if np.any(videos < 0) or np.any(videos >= len(self.videos)):
            raise ProcessingError("window_batch: a video index is outside the dataset")
        counts = self._window_counts[videos]
        if np.any(starts_arr < 0) or np.any(starts_arr >= counts):
            raise ProcessingError("window_batch: a start is outside its video's windows")
        first = self._offsets[videos] + starts_arr
        index = first[:, None] + np.arange(self.window, dtype=np.int64)[None, :]
        return np.asarray(self._frames[index])

    # -- selections and labels ----------------------------------------------------------
    def indices(self, split: Split = "all", fold: int | None = None) -> list[int]:
        """Video indices of a split.

        Without ``fold``: the manifest's train/val/test split. With ``fold=k`` (a dataset
        built with K folds): ``"test"`` is fold k, ``"val"`` a stratified share
        (the split's ``val_fraction``) of the other folds, ``"train"`` the rest.
        """
        if split not in (*SPLITS, "all"):
            raise ProcessingError(f"unknown split {split!r}: use train, val, test or all")
        if split == "all":
            return list(range(len(self.videos)))
        if fold is None:
            return [i for i, v in enumerate(self.videos) if v.split == split]
        folds = self.manifest["split"].get("folds")
        if not folds:
            raise ProcessingError(
                f"{self.path} has no folds: re-split it with `visclab dataset split --folds K`"
            )
        if not 0 <= fold < folds:
            raise ProcessingError(
                f"fold {fold} does not exist: {self.path} has folds 0…{folds - 1}"
            )
        if split == "test":
            return [i for i, v in enumerate(self.videos) if v.fold == fold]
        validation = set(self._fold_validation(fold))
        return [
            i
            for i, v in enumerate(self.videos)
            if v.fold != fold and ((i in validation) == (split == "val"))
        ]

    def _fold_validation(self, fold: int) -> list[int]:
        """Fold ``fold``'s validation videos: ``val_fraction`` of all videos, drawn
        (stratified, seeded by the split seed and the fold) from the other folds."""
        block = self.manifest["split"]
        keys = stratum_keys([v.fluid_class for v in self.videos], [v.sample for v in self.videos])
        others = [i for i, v in enumerate(self.videos) if v.fold != fold]
        count = validation_count(len(self.videos), float(block.get("val_fraction", 0.0)))
        return validation_members(keys, others, count, [int(block["seed"]), 2, fold])

    def window_index(self, split: Split = "all", fold: int | None = None) -> np.ndarray:
        """(M, 2) int64 array of (video index, window start) for every window of a split."""
        rows = [
            np.stack([np.full(self.window_count(i), i), np.arange(self.window_count(i))], axis=1)
            for i in self.indices(split, fold)
        ]
        if not rows:
            return np.zeros((0, 2), dtype=np.int64)
        return np.concatenate(rows).astype(np.int64)

    def class_index(self, i: int) -> int:
        """Index of video ``i``'s fluid class in :attr:`classes`."""
        return self.classes.index(self.videos[i].fluid_class)

    def viscosity_cp(self, i: int) -> float:
        return float(self.videos[i].viscosity_cp)

    @property
    def nbytes(self) -> int:
        """Bytes on disk of the dataset folder."""
        return sum(p.stat().st_size for p in self.path.iterdir() if p.is_file())


def resplit(
    path: Path | str,
    *,
    test_fraction: float,
    seed: int,
    folds: int | None = None,
    val_fraction: float = DEFAULT_VAL_FRACTION,
) -> DatasetStore:
    """Re-assign splits/folds of an existing dataset without rebuilding its frames."""
    store = DatasetStore.open(path)
    entries = store.videos
    split_block = _split_block(entries, test_fraction, seed, folds, val_fraction)
    manifest = dict(store.manifest)
    manifest["split"] = split_block
    manifest["videos"] = [e.to_json() for e in entries]
    target = store.path / MANIFEST_FILE
    fd, tmp_name = tempfile.mkstemp(prefix=MANIFEST_FILE + ".tmp-", dir=store.path)
    with os.fdopen(fd, "w") as handle:
        handle.write(_dumps(manifest))
    os.replace(tmp_name, target)
    return DatasetStore.open(store.path)
