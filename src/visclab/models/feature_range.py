"""The training range of a head: whether an input's features lie where the training
videos' did, so that an answer far outside them is said to be so, not given as sound.

A range is one Gaussian over a head's per-video input features, standardised on the
train videos, its covariance shrunk by Ledoit–Wolf; an input's distance is its
Mahalanobis distance from the train videos' mean. The threshold is the
:data:`RANGE_QUANTILE` quantile of the validation videos' distances (videos the Gaussian
was not fitted on): a validation-like input is in range, a far one is not. Why this
measure: docs/models.md, "The training range".

Two ranges per run, each a file beside its head (plain arrays and a typed record in the
safetensors metadata, written atomically, its sha256 in ``config.json``):

- :data:`WINDOW_RANGE_FILE`: the window heads' input, the best autoencoder's latents, as
  the mean and the standard deviation latent by latent over every other window start;
- :data:`CLIP_HEAD_RANGE_FILE`: the clip head's own features (its span and encoder), with
  its surface motion once (not weighted) where it reads it.

A run saved before ranges were stored has neither file: its answers get the verdict
:data:`NO_RANGE`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from sklearn.covariance import LedoitWolf

from visclab.formats.range_verdict import NO_RANGE, RangeVerdict
from visclab.models.checkpoint import load_tensors, save_tensors
from visclab.models.clip_head import FEATURE_STRIDE, clip_features
from visclab.models.errors import ModelError

RANGE_QUANTILE = 0.99  # docs/models.md, "The training range"
MEASURE = "mahalanobis-ledoit-wolf"
KIND = "feature-range"
RECORD_KEY = "visclab.range"
WINDOW_RANGE_FILE = "range-windows.safetensors"
CLIP_HEAD_RANGE_FILE = "range-clip-head.safetensors"
SCALE_FLOOR = 1e-2
"""A feature's scale is at least this share of the median feature's: a latent constant
over the train videos would otherwise make any difference in it infinitely far."""
VARIANCE_FLOOR = 1e-3
"""Added to the shrunk covariance of the standardised features (each of variance 1 over
the train videos): with as few train videos as features, Ledoit–Wolf may shrink by
nothing and leave the covariance singular."""
ARRAYS = ("mean", "scale", "precision")

Features = Literal["window latents", "clip head"]


class RangeRecord(BaseModel):
    """What a range file says of itself (its metadata), validated on load."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    measure: Literal["mahalanobis-ledoit-wolf"] = MEASURE
    features: Features
    dim: Annotated[int, Field(ge=1)]
    threshold: Annotated[float, Field(gt=0)]
    quantile: Annotated[float, Field(gt=0, le=1)] = RANGE_QUANTILE
    shrinkage: Annotated[float, Field(ge=0, le=1)]
    train_videos: Annotated[int, Field(ge=2)]
    val_videos: Annotated[int, Field(ge=1)]
    encoder_sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")] | None = None
    """The autoencoder file whose latents the range was fitted on."""


@dataclass
class FeatureRange:
    """A fitted range: standardiser, shrunk precision, threshold (see module docstring)."""

    record: RangeRecord
    mean: np.ndarray  # (F,)
    scale: np.ndarray  # (F,)
    precision: np.ndarray  # (F, F), of the standardised features

    def distances(self, features: np.ndarray) -> np.ndarray:
        """(V,) Mahalanobis distances of (V, F) features from the train videos' mean."""
        x = np.asarray(features, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.record.dim:
            raise ModelError(
                f"features of shape {x.shape} given to a training range of {self.record.dim} "
                "features: the range belongs to another head; retrain the head"
            )
        z = (x - self.mean) / self.scale
        squared = np.einsum("vi,ij,vj->v", z, self.precision.astype(np.float64), z)
        return np.sqrt(np.maximum(squared, 0.0))

    def verdicts(self, features: np.ndarray) -> list[RangeVerdict]:
        threshold = self.record.threshold
        return [
            RangeVerdict(bool(d <= threshold), float(d), threshold)
            for d in self.distances(features)
        ]

    def save(self, path: Path) -> str:
        """Write the range atomically; return its sha256."""
        tensors = {
            name: torch.from_numpy(np.ascontiguousarray(getattr(self, name), dtype=np.float32))
            for name in ARRAYS
        }
        return save_tensors(
            path, tensors, kind=KIND, arch=None, extra={RECORD_KEY: self.record.model_dump_json()}
        )

    @classmethod
    def load(
        cls, path: Path, *, dim: int, sha256: str | None, features: Features | None = None
    ) -> FeatureRange:
        """Read and check a range file: its record (of ``features``, where given), finite
        arrays of ``dim`` features.

        Raises:
            ModelError: damaged, edited (sha256), foreign, or values that are not a range.
        """
        tensors, metadata = load_tensors(path, kind=KIND, arch=None, sha256=sha256)
        try:
            record = RangeRecord.model_validate_json(metadata.get(RECORD_KEY, ""))
        except ValidationError as error:
            first = error.errors()[0]
            where = ".".join(str(part) for part in first["loc"]) or "record"
            raise ModelError(
                f"training range {path} is not a valid range ({where}: {first['msg']}): "
                "retrain the head"
            ) from None
        if features is not None and record.features != features:
            raise ModelError(
                f"training range {path} is the {record.features}' range, not the "
                f"{features}': the file was renamed or copied; retrain the head"
            )
        arrays = {name: tensors[name].numpy() for name in ARRAYS if name in tensors}
        problem = _array_problem(arrays, dim, record.dim)
        if problem is not None:
            raise ModelError(f"training range {path} {problem}: retrain the head")
        return cls(record, **{name: arrays[name].astype(np.float64) for name in ARRAYS})


def _array_problem(arrays: dict[str, np.ndarray], dim: int, record_dim: int) -> str | None:
    """What is wrong with loaded :data:`ARRAYS` (None: nothing)."""
    missing = [name for name in ARRAYS if name not in arrays]
    if missing:
        return f"lacks {', '.join(missing)}"
    if record_dim != dim:
        return f"is of {record_dim} features, the head reads {dim}: it belongs to another head"
    shapes = {"mean": (dim,), "scale": (dim,), "precision": (dim, dim)}
    for name, shape in shapes.items():
        if arrays[name].shape != shape:
            return f"holds {name} of shape {arrays[name].shape}, expected {shape}"
        if not np.isfinite(arrays[name]).all():
            return f"holds a non-finite {name}"
    if (arrays["scale"] <= 0).any():
        return "holds a scale that is not positive"
    return None


def fit_feature_range(
    train: np.ndarray,
    val: np.ndarray,
    *,
    features: Features,
    encoder_sha256: str | None,
    quantile: float = RANGE_QUANTILE,
) -> FeatureRange:
    """The range of ``train`` (V, F) features, its threshold the ``quantile`` of the
    ``val`` videos' distances.

    Raises:
        ModelError: fewer than two train videos, or no validation video.
    """
    train = np.asarray(train, dtype=np.float64)
    val = np.asarray(val, dtype=np.float64)
    if len(train) < 2 or len(val) < 1:
        raise ModelError(
            "a training range needs at least 2 train videos and 1 validation video; "
            f"this run has {len(train)} and {len(val)}"
        )
    mean = train.mean(axis=0)
    std = train.std(axis=0)
    floor = SCALE_FLOOR * float(np.median(std)) if np.median(std) > 0 else 1.0
    scale = np.maximum(std, max(floor, 1e-12))
    fitted = LedoitWolf(assume_centered=True).fit((train - mean) / scale)
    covariance = fitted.covariance_ + VARIANCE_FLOOR * np.eye(train.shape[1])
    precision = np.linalg.inv(covariance)
    precision = (precision + precision.T) / 2
    draft = RangeRecord(
        features=features,
        dim=train.shape[1],
        threshold=1.0,
        quantile=quantile,
        shrinkage=min(max(float(fitted.shrinkage_), 0.0), 1.0),  # rounding
        train_videos=len(train),
        val_videos=len(val),
        encoder_sha256=encoder_sha256,
    )
    # float32 as stored, so that the threshold is set on the distances loading gives
    stored = [np.asarray(a, dtype=np.float32).astype(np.float64) for a in (mean, scale, precision)]
    val_distances = FeatureRange(draft, *stored).distances(val)
    threshold = max(float(np.quantile(val_distances, quantile)), 1e-9)
    return FeatureRange(draft.model_copy(update={"threshold": threshold}), *stored)


@dataclass(frozen=True)
class HeadRange:
    """A head's range as its run holds it: ``fitted`` None when it holds none (``reason``
    says why, the verdict's unknown)."""

    fitted: FeatureRange | None
    reason: str = NO_RANGE

    def verdict(self, features: np.ndarray) -> RangeVerdict:
        """One video's verdict (``features`` (1, F))."""
        if self.fitted is None:
            return RangeVerdict.unknown(self.reason)
        return self.fitted.verdicts(features)[0]

    def verdicts(self, features: np.ndarray) -> list[RangeVerdict]:
        if self.fitted is None:
            return [RangeVerdict.unknown(self.reason)] * len(features)
        return self.fitted.verdicts(features)


RANGE_FEATURES: dict[str, Features] = {
    WINDOW_RANGE_FILE: "window latents",
    CLIP_HEAD_RANGE_FILE: "clip head",
}


def load_range(run, name: str, dim: int, encoder_file: str) -> HeadRange:
    """The run's range ``name``: none in a run saved before ranges were stored, nor when
    the autoencoder it was fitted on was retrained since.

    Raises:
        ModelError: the file is damaged, edited or foreign (see :meth:`FeatureRange.load`).
    """
    if name not in run.record.files:
        return HeadRange(None)
    loaded = FeatureRange.load(
        run.file(name), dim=dim, sha256=run.sha256(name), features=RANGE_FEATURES[name]
    )
    fitted_on = loaded.record.encoder_sha256
    if fitted_on is not None and fitted_on != run.sha256(encoder_file):
        return HeadRange(None, "unknown (range fitted on an earlier encoder; retrain)")
    return HeadRange(loaded)


def save_range(run, name: str, fitted: FeatureRange) -> None:
    """Write ``fitted`` as the run's range ``name`` and record its sha256 (the caller
    saves ``config.json``)."""
    run.record_file(name, fitted.save(run.file(name)))


def window_range_features(latents: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(videos, (V, 2L) features) the window range reads: per video, the mean and the
    standard deviation of the best encoder's latents over every other window start of
    ``rows`` (video, start)."""
    keep = rows[:, 1] % FEATURE_STRIDE == 0
    return clip_features(latents[keep], rows[keep], 0)
