"""The classification head: multinomial logistic regression on latents (scikit-learn).

The fitted model is stored as plain arrays in ``classifier.safetensors`` (standardiser
mean/scale, coefficients, intercepts; class names in the metadata), never pickled, and
applied with numpy at inference time: a softmax over standardised latents.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from sklearn.linear_model import LogisticRegression
from sklearn.preprocessing import StandardScaler

from visclab.models.checkpoint import load_tensors, save_tensors
from visclab.models.errors import ModelError

LINEAR_ARRAYS = ("mean", "scale", "coef", "intercept")
"""What a standardised linear model is stored as (a classifier's, a clip head's)."""


def linear_tensors(model) -> dict[str, torch.Tensor]:
    """The :data:`LINEAR_ARRAYS` of ``model`` as tensors for :func:`save_tensors`."""
    return {
        name: torch.from_numpy(np.ascontiguousarray(getattr(model, name))) for name in LINEAR_ARRAYS
    }


def linear_shapes_fit(arrays: dict[str, np.ndarray], features: int, outputs: int) -> bool:
    """Whether loaded :data:`LINEAR_ARRAYS` are a model of ``features`` inputs and
    ``outputs`` rows of coefficients."""
    return (
        arrays["mean"].shape == (features,)
        and arrays["scale"].shape == (features,)
        and arrays["coef"].shape == (outputs, features)
        and arrays["intercept"].shape == (outputs,)
    )


@dataclass
class LatentClassifier:
    classes: list[str]
    mean: np.ndarray  # (L,)
    scale: np.ndarray  # (L,)
    coef: np.ndarray  # (K, L), or (1, L) for two classes (sklearn's binary form)
    intercept: np.ndarray  # (K,) or (1,)

    @classmethod
    def fit(
        cls,
        latents: np.ndarray,
        labels: np.ndarray,
        classes: list[str],
        *,
        c: float = 1.0,
        max_iter: int = 2000,
        seed: int = 0,
    ) -> LatentClassifier:

        present = np.unique(labels)
        if len(present) < 2:
            raise ModelError(
                "the classifier needs train windows of at least two fluid classes; this "
                f"dataset's train split has only {[classes[i] for i in present]}: use a "
                "classification dataset (several fluids) or train a regressor instead"
            )
        scaler = StandardScaler().fit(latents)
        model = LogisticRegression(C=c, max_iter=max_iter, random_state=seed)
        model.fit(scaler.transform(latents), labels)
        # Map sklearn's classes_ (the present label indices) back onto the full class list.
        used = [classes[int(i)] for i in model.classes_]
        return cls(
            classes=used,
            mean=scaler.mean_.astype(np.float32),
            scale=scaler.scale_.astype(np.float32),
            coef=model.coef_.astype(np.float32),
            intercept=model.intercept_.astype(np.float32),
        )

    def logits(self, latents: np.ndarray) -> np.ndarray:
        scores = ((latents - self.mean) / self.scale) @ self.coef.T + self.intercept
        if scores.shape[1] == 1:  # binary: sklearn scores the second class against the first
            scores = np.concatenate([np.zeros_like(scores), scores], axis=1)
        return scores

    def predict_proba(self, latents: np.ndarray) -> np.ndarray:
        scores = self.logits(np.asarray(latents, dtype=np.float32))
        scores -= scores.max(axis=1, keepdims=True)
        exp = np.exp(scores)
        return exp / exp.sum(axis=1, keepdims=True)

    def predict(self, latents: np.ndarray) -> np.ndarray:
        """Indices into :attr:`classes`."""
        return self.predict_proba(latents).argmax(axis=1)

    def save(self, path: Path, latent_dim: int) -> str:
        return save_tensors(
            path,
            linear_tensors(self),
            kind="classifier",
            arch=None,
            extra={"classes": json.dumps(self.classes), "latent_dim": str(latent_dim)},
        )

    @classmethod
    def load(cls, path: Path, *, latent_dim: int, sha256: str | None) -> LatentClassifier:
        tensors, metadata = load_tensors(path, kind="classifier", arch=None, sha256=sha256)
        try:
            classes = json.loads(metadata["classes"])
            arrays = {k: tensors[k].numpy() for k in LINEAR_ARRAYS}
        except (KeyError, json.JSONDecodeError) as error:
            raise ModelError(f"classifier {path} is incomplete ({error}): retrain it") from error
        if not linear_shapes_fit(arrays, latent_dim, 1 if len(classes) == 2 else len(classes)):
            raise ModelError(
                f"classifier {path} has arrays of shapes "
                f"{ {k: v.shape for k, v in arrays.items()} } that do not fit latent size "
                f"{latent_dim} and {len(classes)} classes: it belongs to another run; retrain it"
            )
        return cls(classes=classes, **arrays)


def majority_vote(window_classes: np.ndarray, n_classes: int) -> tuple[int, float]:
    """(most frequent class index, its share of the windows); ties → lowest index."""
    counts = np.bincount(window_classes, minlength=n_classes)
    winner = int(counts.argmax())
    return winner, float(counts[winner] / max(counts.sum(), 1))
