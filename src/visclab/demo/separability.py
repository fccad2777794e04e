"""How far apart the simulated samples are in the motion their masks show, as typed
results: the surface asymmetry (:func:`visclab.masks.surface.surface_asymmetry`) of every
stored video, early (clip frames 0–49) and late (the last 50), and two one-number
references that read the train and validation videos only (the test videos stay the
evaluation's)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from visclab.masks.errors import MaskError
from visclab.masks.surface import surface_asymmetry
from visclab.processing import DatasetStore

EDGE_FRAMES = 50  # early: the first 50 clip frames; late: the last 50


@dataclass(frozen=True)
class SampleMotion:
    """One sample's early and late asymmetry (% of the strip's length) over its videos."""

    sample: str
    videos: int
    cp_min: float
    cp_max: float
    early_mean: float
    early_std: float
    late_mean: float
    late_std: float


@dataclass(frozen=True)
class EarlyClassReference:
    """The early asymmetry alone, nearest class mean of the train videos, on validation."""

    train_videos: int
    right: int
    val_videos: int


@dataclass(frozen=True)
class EarlyRankReference:
    """Spearman ρ of the early asymmetry with viscosity (more viscous, stiller)."""

    videos: int
    rho: float | None


@dataclass(frozen=True)
class WindowReference:
    """One window's own motion, nearest class mean at its start, on validation windows."""

    window: int
    train_videos: int
    right: int
    total: int
    classes: int

    @property
    def accuracy(self) -> float:
        return self.right / self.total


@dataclass(frozen=True)
class TaskSeparability:
    task: str
    samples: list[SampleMotion]
    early: EarlyClassReference | EarlyRankReference
    window: WindowReference | None


def measure_separability(task_name: str, store: DatasetStore) -> TaskSeparability:
    """One dataset's samples in order of viscosity, and its references."""
    by_sample: dict[str, list[tuple[float, float, float]]] = {}
    early_of: dict[int, float] = {}
    window_motion_of: dict[int, np.ndarray] = {}
    window = store.config.window
    for index, video in enumerate(store.videos):
        frames = store.video_frames(index)
        try:
            early = surface_asymmetry(frames, 0).percent
            late = surface_asymmetry(frames, len(frames) - EDGE_FRAMES).percent
            whole = surface_asymmetry(frames, 0, len(frames))
        except MaskError:
            continue
        early_of[index] = early
        if not whole.skipped_frames and len(frames) >= window:
            window_motion_of[index] = window_motion_percent(whole, window)
        by_sample.setdefault(video.sample, []).append((video.viscosity_cp, early, late))
    samples = []
    for sample, values in sorted(by_sample.items(), key=lambda kv: np.mean(kv[1], axis=0)[0]):
        cp, early, late = (np.array(column) for column in zip(*values, strict=True))
        samples.append(
            SampleMotion(
                sample,
                len(values),
                float(cp.min()),
                float(cp.max()),
                float(early.mean()),
                float(early.std()),
                float(late.mean()),
                float(late.std()),
            )
        )
    return TaskSeparability(
        task_name,
        samples,
        early_reference(store, early_of),
        window_reference(store, window_motion_of),
    )


def window_motion_percent(measurement, window: int):
    """Per window start, the std of the surface asymmetry over that window's frames, in %
    of the strip's length: how much the surface rocks within one window."""
    frames = np.lib.stride_tricks.sliding_window_view(measurement.difference_px, window)
    return 100.0 * frames.std(axis=1) / measurement.strip_length_px


def window_reference(store, motion_of: dict) -> WindowReference | None:
    """What one window's own surface motion tells, on the train and validation videos
    only: per window start, the nearest class mean of the train videos' window motion at
    that start (so it is told where in the clip the window lies, which a window head is
    not), scored on every validation window. None for a dataset of one class."""
    train = [i for i in store.indices("train") if i in motion_of]
    val = [i for i in store.indices("val") if i in motion_of]
    classes = sorted({store.videos[i].fluid_class for i in train})
    if len(classes) < 2 or not val:
        return None
    starts = min(len(motion_of[i]) for i in train + val)
    means = np.stack(
        [
            np.mean([motion_of[i][:starts] for i in train if store.videos[i].fluid_class == c], 0)
            for c in classes
        ]
    )  # (classes, starts)
    right = sum(
        int(
            (
                np.abs(motion_of[i][:starts] - means).argmin(axis=0)
                == classes.index(store.videos[i].fluid_class)
            ).sum()
        )
        for i in val
        if store.videos[i].fluid_class in classes
    )
    total = starts * sum(store.videos[i].fluid_class in classes for i in val)
    if not total:
        return None
    return WindowReference(store.config.window, len(train), right, total, len(classes))


def early_reference(store, early_of: dict[int, float]) -> EarlyClassReference | EarlyRankReference:
    """What the early asymmetry alone tells, on the train and validation videos only: the
    nearest class mean fitted on the train videos, scored on the validation videos, or
    (one class) the rank correlation with viscosity."""
    train = [i for i in store.indices("train") if i in early_of]
    val = [i for i in store.indices("val") if i in early_of]
    if len({store.videos[i].fluid_class for i in train}) > 1:
        classes = sorted({store.videos[i].fluid_class for i in train})
        means = {
            c: float(np.mean([early_of[i] for i in train if store.videos[i].fluid_class == c]))
            for c in classes
        }
        right = sum(
            min(classes, key=lambda c: abs(early_of[i] - means[c])) == store.videos[i].fluid_class
            for i in val
        )
        return EarlyClassReference(len(train), right, len(val))
    videos = train + val
    cp = [store.videos[i].viscosity_cp for i in videos]
    rho = spearmanr(cp, [-early_of[i] for i in videos]).statistic if len(set(cp)) > 1 else None
    return EarlyRankReference(len(videos), None if rho is None else float(rho))
