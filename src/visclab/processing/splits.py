"""Train/validation/test splits and k folds, always by video, stratified by label.

Windows of one video never land on both sides because a split is a property of a video
(the manifest stores it per video) and windows are only ever enumerated per video.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from visclab.processing.errors import ProcessingError

DEFAULT_VAL_FRACTION = 0.15  # of all videos, drawn after the test videos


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


def _strata(keys: Sequence[str], members: Sequence[int] | None = None) -> dict[str, list[int]]:
    """Indices (of ``members``, default all) grouped by key, in key order."""
    groups: dict[str, list[int]] = defaultdict(list)
    for index in range(len(keys)) if members is None else members:
        groups[keys[index]].append(index)
    return dict(sorted(groups.items()))


def _choose(groups: dict[str, list[int]], total: int, rng: np.random.Generator) -> list[int]:
    """``total`` members drawn over the strata in proportion to their sizes."""
    counts = _proportional_counts([len(g) for g in groups.values()], total, rng)
    chosen: list[int] = []
    for members, count in zip(groups.values(), counts, strict=True):
        chosen += [members[int(p)] for p in rng.permutation(len(members))[:count]]
    return chosen


def check_fractions(test_fraction: float, val_fraction: float) -> None:
    """Refuse fractions that hold out nothing sensible or leave nothing to train on
    (called before any input is processed, and by every split).

    Raises:
        ProcessingError: a fraction outside [0, 1), or the two together reaching 1.
    """
    if not 0.0 <= test_fraction < 1.0:
        raise ProcessingError(f"test fraction {test_fraction} must be in [0, 1)")
    if not 0.0 <= val_fraction < 1.0 or test_fraction + val_fraction >= 1.0:
        raise ProcessingError(
            f"validation fraction {val_fraction} must be in [0, 1) and leave videos to train "
            f"on beside the test fraction {test_fraction}"
        )


def holdout_split(
    keys: Sequence[str], test_fraction: float, seed: int, val_fraction: float = 0.0
) -> list[str]:
    """``"train"`` / ``"val"`` / ``"test"`` per video.

    ``round(N * test_fraction)`` videos are held out for the final test, then
    ``round(N * val_fraction)`` of the rest for validation (model selection). Each stratum
    (equal key) gives videos in proportion to its size. A fraction > 0 holds out at least
    one video while at least one video is left to train on. The test videos depend only on
    (keys, test_fraction, seed), so adding a validation split never moves a test video.
    """
    check_fractions(test_fraction, val_fraction)
    n = len(keys)
    splits = ["train"] * n
    if n == 0:
        return splits
    rng = np.random.default_rng(seed)
    groups = _strata(keys)
    if test_fraction > 0.0 and n >= 2:
        n_test = min(max(round(n * test_fraction), 1), n - 1)
        for index in _choose(groups, n_test, rng):
            splits[index] = "test"
    left = [i for i in range(n) if splits[i] == "train"]
    for index in validation_members(keys, left, validation_count(n, val_fraction), [seed, 1]):
        splits[index] = "val"
    return splits


def validation_count(videos: int, val_fraction: float) -> int:
    """``round(videos × val_fraction)``, at least one when the fraction is > 0."""
    return max(round(videos * val_fraction), 1) if val_fraction > 0 and videos else 0


def validation_members(
    keys: Sequence[str], candidates: Sequence[int], count: int, seed: int | list[int]
) -> list[int]:
    """``count`` of ``candidates`` for validation, stratified by key, at least one when
    ``count`` > 0 and always leaving one candidate to train on."""
    if count <= 0 or len(candidates) < 2:
        return []
    count = min(count, len(candidates) - 1)
    return _choose(_strata(keys, candidates), count, np.random.default_rng(seed))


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
