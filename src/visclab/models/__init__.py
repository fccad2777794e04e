"""Models: the paper's 3D convolutional autoencoder and two families of heads on it.

* the window heads (:mod:`~visclab.models.window_heads`), the paper's: a classifier and a
  viscosity regressor on every window's latent, a video's answer their vote or mean;
* the clip head (:mod:`~visclab.models.clip_head`, trained by
  :mod:`~visclab.models.clip_head_training`): one call per video from its windows'
  latents and the surface motion.

Entry points: :func:`train_autoencoder` (``models.train``), :func:`train_classifier`,
:func:`train_regressor`, :func:`train_clip_head`, :func:`evaluate`, :func:`predict`,
:class:`OnlineEstimator`.
torch loads on first use of any of them, so ``import visclab.models`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from visclab.models.errors import ModelError

_LAZY = {
    "ArchitectureConfig": "visclab.models.architecture",
    "Autoencoder": "visclab.models.architecture",
    "Encoder": "visclab.models.architecture",
    "Decoder": "visclab.models.architecture",
    "ViscosityRegressor": "visclab.models.architecture",
    "AugmentConfig": "visclab.models.augment",
    "TrainConfig": "visclab.models.training",
    "train_autoencoder": "visclab.models.autoencoder_training",
    "load_autoencoder": "visclab.models.autoencoder_training",
    "train_classifier": "visclab.models.window_heads",
    "train_regressor": "visclab.models.window_heads",
    "train_clip_head": "visclab.models.clip_head_training",
    "evaluate": "visclab.models.evaluation",
    "predict": "visclab.models.prediction",
    "predict_clip": "visclab.models.prediction",
    "Prediction": "visclab.models.prediction",
    "OnlineEstimator": "visclab.models.online",
    "Estimate": "visclab.models.online",
    "Run": "visclab.models.run",
}

__all__ = ["ModelError", "train", *_LAZY]


def train(*args: Any, **kwargs: Any) -> Any:
    """The subpackage's main entry: :func:`train_autoencoder`."""
    # Lazy: `visclab --help` must not load safetensors or scipy etc.
    from visclab.models.autoencoder_training import train_autoencoder

    return train_autoencoder(*args, **kwargs)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'visclab.models' has no attribute {name!r}")
    return getattr(import_module(module), name)
