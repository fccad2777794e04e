"""The clip head: one linear model per video on the statistics of its window latents.

The paper's heads read one 12-frame window at a time and vote. In the simulated lab a
single window says little about the fluid: 0.4 s of a ~1 Hz slosh whose phase and decay
the window cannot place, while the per-video nuisances (the bottle's tilt in the hand, its
fill) are as large as the differences between fluids. What tells the fluids apart is how
much the surface moves over the clip, and the encoder's latents carry that in how they
*vary* from window to window. The clip head therefore describes a video by the mean and
the standard deviation, latent by latent, of the latents of its first ``first_windows``
window starts (every other start), and fits on those features:

- classification: multinomial logistic regression (:class:`LatentClassifier`, the same
  standardiser + softmax), one prediction per video;
- regression: ridge regression of log10 cP, standardised features.

The encoder stays the run's, frozen; the head is fitted on the train videos, and its
regularisation and ``first_windows`` are chosen on the validation videos (never the test
videos, which only ``evaluate`` reads). ``clip-head.safetensors`` holds plain arrays,
never a pickle; ``config.json``'s ``clip_head`` says what was chosen and on what.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from visclab.models.checkpoint import load_tensors, save_tensors
from visclab.models.classifier import (
    LINEAR_ARRAYS,
    LatentClassifier,
    linear_shapes_fit,
    linear_tensors,
)
from visclab.models.errors import ModelError

CLIP_HEAD_FILE = "clip-head.safetensors"
FEATURE_STRIDE = 2
FIRST_WINDOWS_GRID = (40, 70, 0)  # 0: every window start of the clip
C_GRID = (0.01, 0.1, 1.0)
ALPHA_GRID = (1.0, 10.0, 100.0, 1000.0)
Task = Literal["classification", "regression"]


def span_text(first_windows: int) -> str:
    """The window starts a head reads, in words ("the first 40 window starts")."""
    return f"the first {first_windows} window starts" if first_windows else "all window starts"


def feature_rows(rows: np.ndarray) -> np.ndarray:
    """The window rows a clip head reads: every :data:`FEATURE_STRIDE`-th window start."""
    return rows[rows[:, 1] % FEATURE_STRIDE == 0]


def clip_features(
    latents: np.ndarray, rows: np.ndarray, first_windows: int
) -> tuple[np.ndarray, np.ndarray]:
    """(videos, (V, 2L) features): per video, the mean and std of the latents of its window
    starts below ``first_windows`` (0: all of them). ``rows`` are :func:`feature_rows`."""
    videos = np.unique(rows[:, 0])
    features = np.empty((len(videos), 2 * latents.shape[1]), dtype=np.float64)
    for i, video in enumerate(videos):
        keep = rows[:, 0] == video
        if first_windows:
            early = keep & (rows[:, 1] < first_windows)
            keep = early if early.any() else keep
        chosen = latents[keep].astype(np.float64)
        features[i] = np.concatenate([chosen.mean(axis=0), chosen.std(axis=0)])
    return videos, features


@dataclass
class ClipRegressor:
    """Ridge regression of log10 cP on standardised clip features."""

    mean: np.ndarray  # (F,)
    scale: np.ndarray  # (F,)
    coef: np.ndarray  # (1, F)
    intercept: np.ndarray  # (1,)

    @classmethod
    def fit(cls, features: np.ndarray, viscosity_cp: np.ndarray, alpha: float) -> ClipRegressor:
        from sklearn.linear_model import Ridge
        from sklearn.preprocessing import StandardScaler

        scaler = StandardScaler().fit(features)
        model = Ridge(alpha=alpha).fit(scaler.transform(features), np.log10(viscosity_cp))
        return cls(
            mean=scaler.mean_.astype(np.float32),
            scale=scaler.scale_.astype(np.float32),
            coef=np.asarray(model.coef_, dtype=np.float32).reshape(1, -1),
            intercept=np.asarray([model.intercept_], dtype=np.float32),
        )

    def predict_cp(self, features: np.ndarray) -> np.ndarray:
        standardised = (features - self.mean) / self.scale
        return 10.0 ** (standardised @ self.coef[0] + self.intercept[0])


@dataclass
class ClipHead:
    """A fitted clip head: the task, the window span it reads, and its linear model."""

    task: Task
    first_windows: int
    model: LatentClassifier | ClipRegressor

    @property
    def classes(self) -> list[str]:
        return self.model.classes if isinstance(self.model, LatentClassifier) else []

    def features(self, latents: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return clip_features(latents, rows, self.first_windows)

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Class indices (classification) or viscosities in cP (regression), per video."""
        if isinstance(self.model, LatentClassifier):
            return self.model.predict(features.astype(np.float32))
        return self.model.predict_cp(features)

    def save(self, path: Path, latent_dim: int) -> str:
        extra = {
            "task": self.task,
            "first_windows": str(self.first_windows),
            "classes": json.dumps(self.classes),
            "latent_dim": str(latent_dim),
        }
        return save_tensors(
            path, linear_tensors(self.model), kind="clip-head", arch=None, extra=extra
        )

    @classmethod
    def load(cls, path: Path, *, latent_dim: int, sha256: str | None) -> ClipHead:
        tensors, metadata = load_tensors(path, kind="clip-head", arch=None, sha256=sha256)
        try:
            task = metadata["task"]
            first_windows = int(metadata["first_windows"])
            classes = json.loads(metadata["classes"])
            arrays = {k: tensors[k].numpy() for k in LINEAR_ARRAYS}
        except (KeyError, ValueError) as error:
            raise ModelError(f"clip head {path} is incomplete ({error}): retrain it") from error
        outputs = 1 if task == "regression" or len(classes) == 2 else len(classes)
        if (
            task not in ("classification", "regression")
            or first_windows < 0
            or not linear_shapes_fit(arrays, 2 * latent_dim, outputs)
        ):
            raise ModelError(
                f"clip head {path} does not fit this run (latent size {latent_dim}): it "
                "belongs to another run; retrain it with `visclab train clip-head`"
            )
        model: LatentClassifier | ClipRegressor = (
            LatentClassifier(classes=classes, **arrays)
            if task == "classification"
            else ClipRegressor(**arrays)
        )
        return cls(task=task, first_windows=first_windows, model=model)  # type: ignore[arg-type]
