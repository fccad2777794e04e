"""Loaded heads for inference: the pieces ``predict`` and ``OnlineEstimator`` share."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from visclab.models.classifier import LatentClassifier
from visclab.models.errors import ModelError
from visclab.models.run import CLASSIFIER_FILE, Run, check_scheme
from visclab.models.targets import TargetNormalization


@dataclass
class ClassHead:
    encoder: nn.Module
    classifier: LatentClassifier


@dataclass
class ViscosityHead:
    scheme: str
    encoder: nn.Module
    head: nn.Module
    normalization: TargetNormalization


def best_scheme(run: Run) -> str | None:
    """The trained scheme with the lowest validation MAE (cP); ``None`` if there is none."""
    schemes = run.regressor_schemes()
    if not schemes:
        return None
    records = run.record.regressors

    def mae(scheme: str) -> float:
        record = records.get(scheme)  # type: ignore[call-overload]
        value = None if record is None else record.best_val_mae_cp
        return float("inf") if value is None else value

    return min(schemes, key=mae)


def load_heads(
    run_path: Path | str,
    *,
    want_class: bool = True,
    want_viscosity: bool = True,
    scheme: str | None = None,
    device: torch.device | str = "cpu",
) -> tuple[Run, ClassHead | None, ViscosityHead | None]:
    """The run's classifier (with the autoencoder's encoder) and/or one regressor."""
    if scheme is not None:
        check_scheme(scheme)
    run = Run.open(run_path)
    class_head = viscosity_head = None
    if want_class and run.has(CLASSIFIER_FILE):
        class_head = ClassHead(run.autoencoder(device).encoder, run.classifier())
    if want_viscosity:
        chosen = scheme or best_scheme(run)
        if chosen is not None:
            model, norm = run.regressor(chosen, device)
            viscosity_head = ViscosityHead(chosen, model.encoder, model.head, norm)
    if scheme is not None and viscosity_head is None:
        raise ModelError(f"run {run.path} has no {scheme} regressor: train it first")
    if class_head is None and viscosity_head is None:
        raise ModelError(
            f"run {run.path} has no trained head: run `visclab train classifier {run.path}` "
            f"or `visclab train regressor {run.path} --scheme unfrozen` first"
        )
    return run, class_head, viscosity_head
