"""Train/test splits and k folds, always by video, stratified by label.

Windows of one video never land on both sides because a split is a property of a video
(the manifest stores it per video) and windows are only ever enumerated per video.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from visclab.processing.errors import ProcessingError


def _proportional_counts(sizes: list[int], total: int, rng: np.random.Generator) -> list[int]:
    """Split ``total`` over strata in proportion to ``sizes`` (largest remainder, seeded ties)."""
    n = sum(sizes)
    quotas = [size * total / n for size in sizes]
    counts = [min(int(q), s) for q, s in zip(quotas, sizes, strict=True)]
    remainders = [q - c for q, c in zip(quotas, counts, strict=True)]
    tiebreak = rng.random(len(sizes))
    order = sorted(range(len(sizes)), key=lambda i: (-remainders[i], tiebreak[i]))
    missing = total - sum(counts)
    for i in order:
        if missing <= 0:
            break
        if counts[i] < sizes[i]:
            counts[i] += 1
            missing -= 1
    return counts


def _strata(keys: Sequence[str]) -> dict[str, list[int]]:
    groups: dict[str, list[int]] = defaultdict(list)
    for index, key in enumerate(keys):
        groups[key].append(index)
    return dict(sorted(groups.items()))


def holdout_split(keys: Sequence[str], test_fraction: float, seed: int) -> list[str]:
    """``"train"`` / ``"test"`` per video, ``round(N * test_fraction)`` test videos in all.

    Each stratum (equal key) gives test videos in proportion to its size. With
    ``test_fraction > 0`` and at least two videos, at least one video is held out.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise ProcessingError(f"test fraction {test_fraction} must be in [0, 1)")
    n = len(keys)
    splits = ["train"] * n
    if n == 0 or test_fraction == 0.0:
        return splits
    n_test = round(n * test_fraction)
    n_test = min(max(n_test, 1), n - 1) if n >= 2 else 0
    rng = np.random.default_rng(seed)
    groups = _strata(keys)
    counts = _proportional_counts([len(g) for g in groups.values()], n_test, rng)
    for members, count in zip(groups.values(), counts, strict=True):
        chosen = rng.permutation(len(members))[:count]
        for position in chosen:
            splits[members[int(position)]] = "test"
    return splits


def k_folds(keys: Sequence[str], folds: int, seed: int) -> list[int]:
    """A fold index 0 … k−1 per video, stratified: each stratum is dealt round-robin."""
    if folds < 2:
        raise ProcessingError(f"folds must be at least 2 (got {folds})")
    if folds > len(keys):
        raise ProcessingError(
            f"{folds} folds need at least {folds} videos; the dataset has {len(keys)}"
        )
    rng = np.random.default_rng(seed + 1_000_003)
    assignment = [0] * len(keys)
    next_fold = 0
    for members in _strata(keys).values():
        for position in rng.permutation(len(members)):
            assignment[members[int(position)]] = next_fold
            next_fold = (next_fold + 1) % folds
    return assignment


def stratum_keys(fluid_classes: Sequence[str], samples: Sequence[str]) -> list[str]:
    """Stratify by fluid class; by sample (the viscosity level) when there is one class."""
    if len(set(fluid_classes)) > 1:
        return list(fluid_classes)
    return list(samples)
