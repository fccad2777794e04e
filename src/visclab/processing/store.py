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

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from visclab import __version__
from visclab.atomic_file import (
    FileWriteError,
    as_write_error,
    check_writable,
    make_dirs,
    make_temp_dir,
    names_format,
    write_text_atomic,
)
from visclab.cli_bounds import SEED_MAX
from visclab.formats.build_config import ProcessingConfig, parse_config
from visclab.formats.dataset_manifest import (
    BUILD_FILE,
    ENCODINGS,
    FORMAT_NAME,
    FORMAT_VERSION,
    FRAMES_FILE,
    MANIFEST_FILE,
    SPLITS,
    DatasetManifest,
    SkippedInput,
    SplitRecord,
    VideoDetails,
    VideoEntry,
    frames_path,
    load_manifest,
    save_manifest,
)
from visclab.formats.errors import FormatError
from visclab.processing.errors import ProcessingError
from visclab.processing.splits import (
    DEFAULT_VAL_FRACTION,
    holdout_split,
    k_folds,
    stratum_keys,
    validation_count,
    validation_members,
)

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FRAMES_FILE",
    "MANIFEST_FILE",
    "SPLITS",
    "DatasetManifest",
    "DatasetStore",
    "SkippedInput",
    "VideoDetails",
    "VideoEntry",
    "check_can_write",
    "resplit",
    "write_store",
]

Split = Literal["train", "val", "test", "all"]
Encoding = Literal["packbits", "uint8"]


def _dumps(data: Any) -> str:
    return json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n"


def rows_sha256(rows: np.ndarray) -> str:
    """sha256 of a video's rows exactly as stored in ``frames.npy``."""
    return hashlib.sha256(np.ascontiguousarray(rows).data).hexdigest()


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
) -> SplitRecord:
    """Assign ``split`` and ``fold`` in place; return the manifest's ``split`` record."""
    if not 0 <= seed <= SEED_MAX:
        raise ProcessingError(f"split seed {seed} is outside 0…{SEED_MAX}")
    classes = [e.fluid_class for e in entries]
    samples = [e.sample for e in entries]
    keys = stratum_keys(classes, samples)
    splits = holdout_split(keys, test_fraction, seed, val_fraction)
    fold_ids: list[int | None] = list(k_folds(keys, folds, seed)) if folds else [None] * len(keys)
    for entry, split, fold in zip(entries, splits, fold_ids, strict=True):
        entry.split = split
        entry.fold = fold
    return SplitRecord(
        test_fraction=test_fraction,
        val_fraction=val_fraction,
        seed=seed,
        folds=folds,
        stratified_by="fluid_class" if len(set(classes)) > 1 else "sample",
    )


def _manifest(
    entries: Sequence[VideoEntry],
    config: ProcessingConfig,
    split_block: SplitRecord,
    skipped: Sequence[SkippedInput],
    total_frames: int,
    kind: str,
    encoding: str,
) -> DatasetManifest:
    try:
        return DatasetManifest(
            kind=kind,
            software_version=__version__,
            config=config.model_dump(mode="json"),
            config_hash=config.config_hash(),
            window=config.window,
            frame_shape=(config.height, config.width),
            frames_file=FRAMES_FILE,
            frames_encoding=encoding,
            frames_total=total_frames,
            classes=sorted({e.fluid_class for e in entries}),
            split=split_block,
            videos=list(entries),
            skipped=list(skipped),
        )
    except ValueError as error:  # pydantic's ValidationError is a ValueError
        raise ProcessingError(f"cannot write this dataset: {error}") from None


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
    """A visclab dataset manifest is there (valid or not: an edited one is still ours)."""
    return names_format(path / MANIFEST_FILE, FORMAT_NAME)


def check_can_write(out: Path, force: bool) -> None:
    """Fail early (before any work) when ``out`` exists and may not be replaced.

    ``force`` replaces only a visclab dataset (or an empty folder): a typo such as
    ``--out sessions --force`` must never delete recordings.
    """
    if not out.exists():
        _check_parent_writable(out)
        return
    if not force:
        empty = out.is_dir() and not any(out.iterdir())
        if _is_dataset(out) or empty:
            what = "empty folder" if empty else "dataset"
            raise ProcessingError(
                f"{what} {out} already exists: choose another --out or pass --force to replace it"
            )
        raise ProcessingError(
            f"{out} already exists and is not a visclab dataset: choose another --out "
            "(--force replaces only a visclab dataset, never other files)"
        )
    if out.is_dir() and (_is_dataset(out) or not any(out.iterdir())):
        _check_parent_writable(out)
        return
    raise ProcessingError(
        f"{out} exists and is not a visclab dataset: not replacing it, even with --force; "
        "choose another --out"
    )


def _check_parent_writable(out: Path) -> None:
    """A dataset is built beside ``out`` and renamed: its parent must take new files."""
    try:
        check_writable(out.parent)
    except FileWriteError as error:
        raise ProcessingError(f"cannot write dataset {out}: {error}") from None


def _write_frames(
    path: Path,
    entries: Sequence[VideoEntry],
    clips: Sequence[np.ndarray],
    config: ProcessingConfig,
    encoding: Encoding,
) -> None:
    """Write ``frames.npy`` with ordinary writes and set each entry's ``frames_sha256``.

    Not through a memory map: a full disk then fails a ``write`` with ENOSPC (an OSError)
    instead of killing the process with SIGBUS when a page of a sparse file is touched.
    """
    row_bytes = config.width if encoding == "uint8" else (config.width + 7) // 8
    total_frames = sum(entry.frame_count for entry in entries)
    header = {
        "descr": np.lib.format.dtype_to_descr(np.dtype(np.uint8)),
        "fortran_order": False,
        "shape": (total_frames, config.height, row_bytes),
    }
    with open(path, "xb") as stream:
        np.lib.format.write_array_header_1_0(stream, header)
        for entry, clip in zip(entries, clips, strict=True):
            stored = np.ascontiguousarray(
                clip if encoding == "uint8" else np.packbits(clip, axis=-1)
            )
            stream.write(stored.data)
            entry.frames_sha256 = rows_sha256(stored)
        stream.flush()
        os.fsync(stream.fileno())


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

    try:
        make_dirs(out.parent)
        tmp = make_temp_dir(out.parent, out.name + ".tmp-")
    except FileWriteError as error:
        raise ProcessingError(f"cannot write dataset {out}: {error}") from None
    try:
        _write_frames(tmp / FRAMES_FILE, entries, clips, config, encoding)
        manifest = _manifest(entries, config, split_block, list(skipped), offset, kind, encoding)
        save_manifest(tmp, manifest)
        write_text_atomic(tmp / BUILD_FILE, _dumps(build_info or {}))
        _install(tmp, out, force)
    except OSError as error:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ProcessingError(f"cannot write dataset {out}: {as_write_error(out, error)}") from None
    except FileWriteError as error:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ProcessingError(f"cannot write dataset {out}: {error}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return DatasetStore.open(out)


class DatasetStore:
    """A dataset opened read-only; windows are zero-copy views of the frames.

    ``uint8`` datasets are memory-mapped; ``packbits`` datasets (the default: 1/8 of the
    bytes on disk) are unpacked into one in-memory uint8 array when opened.
    """

    def __init__(self, path: Path, manifest: DatasetManifest, frames: np.ndarray) -> None:
        self.path = path
        self.manifest = manifest
        self._frames = frames
        try:
            self.config: ProcessingConfig = parse_config(manifest.config, source=str(path))
        except FormatError as error:
            raise ProcessingError(
                f"{error}; the dataset was built by another visclab version: rebuild it"
            ) from error
        if (self.config.height, self.config.width) != manifest.frame_shape or (
            self.config.window != manifest.window
        ):
            raise ProcessingError(
                f"{path / MANIFEST_FILE}: field frame_shape = {list(manifest.frame_shape)} / "
                f"window = {manifest.window} disagree with its config "
                f"({self.config.height}x{self.config.width}, window {self.config.window}): "
                "the manifest was edited or is damaged; rebuild the dataset"
            )
        if self.config.config_hash() != manifest.config_hash:
            raise ProcessingError(
                f"{path / MANIFEST_FILE}: field config_hash = {manifest.config_hash!r} is not "
                f"the hash of its config ({self.config.config_hash()}): the manifest was edited "
                "or is damaged; rebuild the dataset"
            )
        self.config_hash: str = manifest.config_hash
        self.window: int = manifest.window
        self.frame_shape: tuple[int, int] = manifest.frame_shape
        self.videos: list[VideoEntry] = [v.model_copy(deep=True) for v in manifest.videos]
        self.classes: list[str] = list(manifest.classes)
        self.skipped: list[SkippedInput] = list(manifest.skipped)
        self._offsets = np.array([v.frame_offset for v in self.videos], dtype=np.int64)
        self._window_counts = (
            np.array([v.frame_count for v in self.videos], dtype=np.int64) - self.window
        )

    @classmethod
    def open(cls, path: Path | str, *, verify: bool = True) -> DatasetStore:
        """Open ``path`` (a dataset folder).

        ``verify`` re-hashes every video's stored rows against its ``frames_sha256``
        (one pass over ``frames.npy``) and refuses a video without one: frames that cannot
        be checked are never trained on. Without ``verify`` nothing is hashed (see
        :attr:`frames_verified`).

        Raises:
            ProcessingError: missing folder or files, foreign or newer format, an invalid
                manifest (naming the field and value), size mismatch, damaged frames.
        """
        path = Path(path)
        manifest = load_manifest(path)
        frames_file = frames_path(path, manifest)
        try:
            stored = np.load(frames_file, mmap_mode="r")
        except (OSError, ValueError, RuntimeError, EOFError) as error:
            raise ProcessingError(
                f"cannot read the frames of {path}: {_load_problem(frames_file, error)}; rebuild it"
            ) from error
        encoding = manifest.frames_encoding
        height, width = manifest.frame_shape
        row_bytes = width if encoding == "uint8" else (width + 7) // 8
        expected = (manifest.frames_total, height, row_bytes)
        if stored.shape != expected or stored.dtype != np.uint8:
            raise ProcessingError(
                f"{frames_file} has shape {stored.shape} {stored.dtype}, the manifest says "
                f"{expected} uint8 ({encoding}): the dataset is damaged, rebuild it"
            )
        verified = verify and _verify_frames(frames_file, manifest, stored)
        if encoding == "packbits":
            frames = np.unpackbits(stored, axis=-1, count=width)
            frames.flags.writeable = False
        else:
            frames = stored
        store = cls(path, manifest, frames)
        store.frames_verified = verified
        return store

    frames_verified: bool = False
    """True when :meth:`open` checked every video's ``frames_sha256`` (all present)."""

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
        folds = self.manifest.split.folds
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
        block = self.manifest.split
        keys = stratum_keys([v.fluid_class for v in self.videos], [v.sample for v in self.videos])
        others = [i for i, v in enumerate(self.videos) if v.fold != fold]
        count = validation_count(len(self.videos), block.val_fraction)
        return validation_members(keys, others, count, [block.seed, 2, fold])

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
    manifest = store.manifest.model_copy(update={"split": split_block, "videos": entries})
    try:
        save_manifest(store.path, DatasetManifest.model_validate(manifest.model_dump()))
    except FileWriteError as error:
        raise ProcessingError(f"cannot re-split {store.path}: {error}") from None
    return DatasetStore.open(store.path)


def _load_problem(frames_file: Path, error: Exception) -> str:
    """Why ``np.load`` failed, in words (an empty file raises a bare EOFError)."""
    try:
        if frames_file.stat().st_size == 0:
            return f"{frames_file.name} is an empty file"
    except OSError:
        pass
    return str(error) or type(error).__name__


def _verify_frames(frames_file: Path, manifest: DatasetManifest, stored: np.ndarray) -> bool:
    """Check each video's stored rows against its digest (one without is refused)."""
    for video in manifest.videos:
        if video.frames_sha256 is None:
            raise ProcessingError(
                f"{frames_file.parent / MANIFEST_FILE}: video {video.id!r} has no frames_sha256, "
                "so its frames cannot be checked (the digests were removed, or the dataset "
                "predates them): rebuild the dataset"
            )
        rows = stored[video.frame_offset : video.frame_offset + video.frame_count]
        if rows_sha256(rows) != video.frames_sha256:
            raise ProcessingError(
                f"{frames_file}: the frames of video {video.id!r} (rows {video.frame_offset}…"
                f"{video.frame_offset + video.frame_count - 1}) do not match their sha256 in "
                f"{MANIFEST_FILE}: the file is damaged; rebuild the dataset (a --reuse of it "
                "would copy the damage)"
            )
    return True
