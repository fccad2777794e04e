"""``meta/stats.json`` and the episodes' ``stats/…`` columns, as LeRobot computes them:
per feature ``min``, ``max``, ``mean``, ``std``, ``count`` and the quantiles ``q01``,
``q10``, ``q50``, ``q90``, ``q99``, over the frames (a vector feature per component).

Images are counted per RGB channel over frames sampled from each episode (at most
:data:`MAX_IMAGE_SAMPLES`, spatially strided to about 150 px), scaled to [0, 1] and
shaped (3, 1, 1). Table features' dataset statistics are computed over every frame of
the dataset at once (exact quantiles); a video's are the episodes' combined as LeRobot
combines them (counts weight means, variances and quantiles). NaN (a log without a
wrench topic, say) is left out of every statistic.
"""

from __future__ import annotations

import warnings

import numpy as np

QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
MAX_IMAGE_SAMPLES = 100
IMAGE_STATS_SIZE_PX = 150

Stats = dict[str, np.ndarray]


def array_stats(values: np.ndarray) -> Stats:
    """Statistics of (N,) or (N, d) values along the frames; each (1,) or (d,)."""
    data = values.astype(np.float64).reshape(values.shape[0], -1)
    quantile = np.nanquantile if np.isnan(data).any() else np.quantile
    with np.errstate(invalid="ignore"), _quiet():
        stats = {
            "min": np.nanmin(data, axis=0),
            "max": np.nanmax(data, axis=0),
            "mean": np.nanmean(data, axis=0),
            "std": np.nanstd(data, axis=0),
            "count": np.array([data.shape[0]]),
        }
        levels = quantile(data, list(QUANTILES.values()), axis=0)
        for key, level in zip(QUANTILES, levels, strict=True):
            stats[key] = level
    return stats


def image_sample_step(length: int) -> int:
    return max(1, -(-length // MAX_IMAGE_SAMPLES))


def image_stats(images: list[np.ndarray]) -> Stats:
    """Per-channel statistics of RGB uint8 frames (H, W, 3), shaped (3, 1, 1), in [0, 1]."""
    height, width = images[0].shape[:2]
    stride = max(1, max(height, width) // IMAGE_STATS_SIZE_PX)
    pixels = np.stack([im[::stride, ::stride] for im in images]).reshape(-1, 3)
    levels = np.arange(256, dtype=np.float64)
    columns: dict[str, list[float]] = {k: [] for k in ("min", "max", "mean", "std", *QUANTILES)}
    for channel in range(3):  # uint8: a histogram gives every statistic exactly, fast
        counts = np.bincount(pixels[:, channel], minlength=256).astype(np.float64)
        total = counts.sum()
        mean = float((counts * levels).sum() / total)
        present = np.flatnonzero(counts)
        cumulative = np.cumsum(counts)
        columns["min"].append(float(present[0]))
        columns["max"].append(float(present[-1]))
        columns["mean"].append(mean)
        columns["std"].append(float(np.sqrt((counts * (levels - mean) ** 2).sum() / total)))
        for key, q in QUANTILES.items():  # the lowest level with at least q of the pixels
            columns[key].append(float(np.searchsorted(cumulative, q * total)))
    shaped = {k: (np.asarray(v) / 255.0).reshape(3, 1, 1) for k, v in columns.items()}
    shaped["count"] = np.array([len(images)])
    return shaped


def combine(parts: list[Stats]) -> Stats:
    """Episodes' statistics of one feature combined (LeRobot's ``aggregate_stats``)."""
    counts = np.array([float(p["count"][0]) for p in parts])
    total = counts.sum()
    shape = (-1,) + (1,) * (parts[0]["mean"].ndim)
    weights = (counts / total).reshape(shape)
    means = np.stack([p["mean"] for p in parts])
    mean = (means * weights).sum(axis=0)
    variance = ((np.stack([p["std"] for p in parts]) ** 2 + (means - mean) ** 2) * weights).sum(
        axis=0
    )
    combined = {
        "min": np.min(np.stack([p["min"] for p in parts]), axis=0),
        "max": np.max(np.stack([p["max"] for p in parts]), axis=0),
        "mean": mean,
        "std": np.sqrt(variance),
        "count": np.array([int(total)]),
    }
    for key in QUANTILES:
        combined[key] = (np.stack([p[key] for p in parts]) * weights).sum(axis=0)
    return combined


def to_json(stats: Stats) -> dict[str, list]:
    return {key: value.tolist() for key, value in stats.items()}


class _quiet:
    """All-NaN columns: numpy's RuntimeWarnings say what the NaN result already says."""

    def __enter__(self) -> None:
        self._catch = warnings.catch_warnings()
        self._catch.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc: object) -> None:
        self._catch.__exit__(*exc)
