"""The dataset store: layout, zero-copy windows, splits by video, atomic writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from visclab.formats.errors import FormatError
from visclab.processing import (
    DatasetStore,
    ProcessingConfig,
    ProcessingError,
    VideoEntry,
    WindowDataset,
    resplit,
    write_store,
)

CLASSES = ["water", "coffee", "oil", "mango_juice", "dish_soap"]


def _videos(n_per_class: int, config: ProcessingConfig, seed: int = 0):
    rng = np.random.default_rng(seed)
    entries, clips = [], []
    for c, name in enumerate(CLASSES):
        for r in range(n_per_class):
            entries.append(
                VideoEntry(
                    id=f"{name}_{r:02d}",
                    sample=name,
                    fluid_class=name,
                    viscosity_cp=float(c + 1),
                    source=f"/data/{name}_{r}.mcap",
                    sha256="0" * 64,
                )
            )
            clips.append(rng.integers(0, 2, (config.frames, config.height, config.width), np.uint8))
    return entries, clips


@pytest.fixture
def config() -> ProcessingConfig:
    return ProcessingConfig(frames=30, window=12, pixels_per_cm=10.0, scale_reference_width_px=640)


@pytest.mark.parametrize(("encoding", "row_bytes"), [("packbits", 13), ("uint8", 100)])
def test_layout_and_zero_copy_windows(
    tmp_path: Path, config: ProcessingConfig, encoding: str, row_bytes: int
) -> None:
    entries, clips = _videos(2, config)
    store = write_store(
        tmp_path / "ds", entries, clips, config, test_fraction=0.2, seed=1, encoding=encoding
    )
    assert sorted(p.name for p in (tmp_path / "ds").iterdir()) == [
        "build.json",
        "frames.npy",
        "manifest.json",
    ]
    assert not list(tmp_path.glob("ds.tmp-*"))
    raw = np.load(tmp_path / "ds" / "frames.npy")
    assert raw.shape == (10 * 30, 40, row_bytes) and raw.dtype == np.uint8
    assert store.classes == sorted(CLASSES)

    reopened = DatasetStore.open(tmp_path / "ds")
    windows = reopened.windows(3)
    assert windows.shape == (30 - 12, 12, 40, 100)
    assert np.shares_memory(windows, reopened.frames)  # a view, not a copy
    assert not windows.flags.writeable
    for start in (0, 7, 17):
        np.testing.assert_array_equal(windows[start], clips[3][start : start + 12])
    batch = reopened.window_batch([3, 0, 9], [17, 0, 5])
    np.testing.assert_array_equal(batch[0], clips[3][17:29])
    np.testing.assert_array_equal(batch[2], clips[9][5:17])
    with pytest.raises(ProcessingError, match="outside"):
        reopened.window_batch([0], [18])  # D − d = 18 windows: the 19th (start 18) is dropped


def test_window_dataset_items_and_loader(tmp_path: Path, config: ProcessingConfig) -> None:
    entries, clips = _videos(2, config)
    store = write_store(tmp_path / "ds", entries, clips, config, test_fraction=0.2, seed=0)
    train = WindowDataset(store, "train", target="class")
    val = WindowDataset(store, "val", target="class")
    test = WindowDataset(store, "test", target="class")
    assert len(train) + len(val) + len(test) == 10 * 18 and len(val) > 0
    window, label, video = test[5]
    assert window.dtype == torch.float32 and window.shape == (1, 12, 40, 100)
    assert store.classes[label] == store.videos[video].fluid_class
    torch.testing.assert_close(window[0], torch.from_numpy(clips[video][5:17]).float())
    loader = DataLoader(WindowDataset(store, "all", target="viscosity"), batch_size=64)
    windows, cps, videos = next(iter(loader))
    assert windows.shape == (64, 1, 12, 40, 100) and cps.dtype == torch.float32
    assert cps.tolist() == [store.videos[int(v)].viscosity_cp for v in videos]


def test_splits_by_video_stratified_and_folds(tmp_path: Path, config: ProcessingConfig) -> None:
    entries, clips = _videos(6, config)  # 30 videos: 6 per class
    store = write_store(tmp_path / "ds", entries, clips, config, test_fraction=0.2, seed=3, folds=3)
    train, val, test = store.indices("train"), store.indices("val"), store.indices("test")
    assert len(test) == 6 and len(val) == round(30 * 0.15)  # 4: validation after the test
    assert sorted(train + val + test) == list(range(30))
    val_classes = sorted(store.videos[i].fluid_class for i in val)
    assert len(set(val_classes)) == len(val_classes)  # stratified: 4 classes, one video each
    per_class = {c: sum(store.videos[i].fluid_class == c for i in test) for c in CLASSES}
    assert sorted(per_class.values()) == [1, 1, 1, 1, 2]  # 1.2 each: one per class + one more
    train_windows = {int(v) for v in WindowDataset(store, "train").index[:, 0]}
    test_windows = {int(v) for v in WindowDataset(store, "test").index[:, 0]}
    assert train_windows and test_windows and not train_windows & test_windows
    for k in range(3):
        held = set(store.indices("test", fold=k))
        rest = set(store.indices("train", fold=k))
        chosen = set(store.indices("val", fold=k))
        assert held and len(chosen) == 4 and not held & rest and not chosen & (held | rest)
        assert held | rest | chosen == set(range(30))
        assert all(store.videos[i].fold != k for i in chosen)  # drawn from the other folds
        held_classes = sorted(store.videos[i].fluid_class for i in held)
        assert held_classes == sorted(CLASSES * 2)  # stratified: 2 of each class per fold
    # Same seed → same split; another seed → another split, without rebuilding frames.
    again = resplit(store.path, test_fraction=0.2, seed=3, folds=3)
    assert again.indices("test") == test and again.indices("val") == val
    # Adding or removing the validation split never moves a test video.
    without = resplit(store.path, test_fraction=0.2, seed=3, val_fraction=0.0)
    assert without.indices("test") == test and without.indices("val") == []
    other = resplit(store.path, test_fraction=0.2, seed=4)
    assert other.indices("test") != test and len(other.indices("test")) == 6
    with pytest.raises(ProcessingError, match="no folds"):
        other.indices("test", fold=0)


def test_stratified_when_classes_are_balanced(tmp_path: Path, config: ProcessingConfig) -> None:
    entries, clips = _videos(5, config)
    for seed in range(5):
        store = write_store(
            tmp_path / f"ds{seed}", entries, clips, config, test_fraction=0.2, seed=seed
        )
        test_classes = sorted(store.videos[i].fluid_class for i in store.indices("test"))
        assert test_classes == sorted(CLASSES)  # exactly one of each of the 5 classes


def test_byte_identical_rewrite_and_refuses_overwrite(tmp_path: Path, config) -> None:
    entries, clips = _videos(2, config)
    write_store(tmp_path / "a", entries, clips, config, seed=2)
    write_store(tmp_path / "b", entries, clips, config, seed=2)
    for name in ("frames.npy", "manifest.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    before = (tmp_path / "a" / "manifest.json").read_bytes()
    with pytest.raises(ProcessingError, match=r"already exists.*--force"):
        write_store(tmp_path / "a", entries, clips, config, seed=5)
    assert (tmp_path / "a" / "manifest.json").read_bytes() == before
    write_store(tmp_path / "a", entries, clips, config, seed=5, force=True)
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["split"]["seed"] == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
    recordings = tmp_path / "sessions"
    recordings.mkdir()
    (recordings / "episode.mcap").write_bytes(b"precious")
    with pytest.raises(ProcessingError, match="not a visclab dataset"):
        write_store(recordings, entries, clips, config, force=True)
    assert (recordings / "episode.mcap").read_bytes() == b"precious"


def test_failed_write_leaves_nothing(tmp_path: Path, config: ProcessingConfig, monkeypatch) -> None:
    entries, clips = _videos(1, config)
    bad = list(clips)
    bad[2] = clips[2][:, :20]  # wrong shape
    with pytest.raises(ProcessingError, match=r"oil_00.*shape"):
        write_store(tmp_path / "ds", entries, bad, config)
    assert list(tmp_path.iterdir()) == []

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt  # as if the user pressed Ctrl-C while the frames were written

    monkeypatch.setattr("visclab.processing.store._manifest", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_store(tmp_path / "ds", entries, clips, config)
    assert list(tmp_path.iterdir()) == []


def test_open_rejects_damaged_or_foreign(tmp_path: Path, config: ProcessingConfig) -> None:
    with pytest.raises(FormatError, match="not a dataset"):
        DatasetStore.open(tmp_path)
    entries, clips = _videos(1, config)
    write_store(tmp_path / "ds", entries, clips, config)
    np.save(tmp_path / "ds" / "frames.npy", np.zeros((3, 40, 100), np.uint8))
    with pytest.raises(ProcessingError, match="damaged"):
        DatasetStore.open(tmp_path / "ds")


def test_regression_split_stratified_by_level(tmp_path: Path, config: ProcessingConfig) -> None:
    rng = np.random.default_rng(0)
    levels = {"vol0": 1.01, "vol40": 1.77, "vol60": 2.5, "vol80": 3.75}
    entries, clips = [], []
    for sample, cp in levels.items():
        for r in range(4):
            entries.append(
                VideoEntry(
                    id=f"{sample}_{r}",
                    sample=sample,
                    fluid_class="glycerol",
                    viscosity_cp=cp,
                    source=f"{sample}_{r}",
                    sha256="",
                )
            )
            clips.append(rng.integers(0, 2, (30, 40, 100), np.uint8).astype(bool))
    store = write_store(tmp_path / "reg", entries, clips, config, test_fraction=0.25, seed=9)
    assert store.manifest.split.stratified_by == "sample"
    test_levels = sorted(store.videos[i].sample for i in store.indices("test"))
    assert test_levels == sorted(levels)  # one video of each level held out
    item = WindowDataset(store, "test", target="viscosity")[0]
    assert float(item[1]) == pytest.approx(store.videos[item[2]].viscosity_cp)


_FILL_SMALL_DISK = """
import sys
import numpy as np
from visclab.processing import ProcessingConfig, ProcessingError, VideoEntry, write_store

config = ProcessingConfig(frames=30, window=12, pixels_per_cm=10.0, scale_reference_width_px=640)
entries = [
    VideoEntry(id=f"v{i}", sample="water", fluid_class="water", viscosity_cp=1.0,
               source=f"/data/v{i}.mcap", sha256="0" * 64)
    for i in range(4)
]
clips = [np.ones((30, 40, 100), np.uint8) for _ in entries]  # 480 kB as uint8
try:
    write_store(sys.argv[1], entries, clips, config, test_fraction=0.25, encoding="uint8")
except ProcessingError as error:
    print(error)
    sys.exit(1)
"""


def test_a_full_disk_is_one_message_and_leaves_no_temporary_folder(small_disk) -> None:
    """A real full disk (tmpfs); in a child process, as a memory-mapped write into a sparse
    file dies of SIGBUS there instead of raising."""
    import subprocess
    import sys

    disk = small_disk(64 * 1024)
    proc = subprocess.run(
        [sys.executable, "-c", _FILL_SMALL_DISK, str(disk / "ds")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert "disk full" in proc.stdout and f"cannot write dataset {disk / 'ds'}" in proc.stdout
    assert list(disk.iterdir()) == []


def test_an_empty_frames_file_says_so(tmp_path: Path, config: ProcessingConfig) -> None:
    entries, clips = _videos(1, config)
    write_store(tmp_path / "ds", entries, clips, config)
    (tmp_path / "ds" / "frames.npy").write_bytes(b"")
    with pytest.raises(ProcessingError, match=r"frames.npy is an empty file; rebuild it"):
        DatasetStore.open(tmp_path / "ds")


@pytest.mark.parametrize("seed", [-1, 2**32, 99999999999999999999999])
def test_split_seeds_outside_the_cli_bound_are_refused(
    tmp_path: Path, config: ProcessingConfig, seed: int
) -> None:
    entries, clips = _videos(1, config)
    with pytest.raises(ProcessingError, match=r"seed .* is outside 0…4294967295"):
        write_store(tmp_path / "ds", entries, clips, config, seed=seed)
    assert list(tmp_path.iterdir()) == []
    write_store(tmp_path / "ds", entries, clips, config, seed=2**32 - 1)
    with pytest.raises(ProcessingError, match="is outside"):
        resplit(tmp_path / "ds", test_fraction=0.2, seed=seed)
