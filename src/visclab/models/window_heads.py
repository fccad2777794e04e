"""The paper's window heads: the latent classifier and the viscosity regressor, trained on
every window of the train videos (schemes frozen, unfrozen, unpretrained)."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from rich.console import Console

from visclab.formats.run_config import (
    ClassifierRecord,
    NormalizationRecord,
    RegressorRecord,
    TrainingRecord,
)
from visclab.models.architecture import ViscosityRegressor
from visclab.models.augment import AugmentConfig, augment_batch
from visclab.models.autoencoder_training import (
    record_progress,
    validation_rows,
)
from visclab.models.checkpoint import load_module_state, load_tensors, save_tensors
from visclab.models.classifier import LatentClassifier, majority_vote
from visclab.models.data import batches, cap_rows, split_rows, windows_tensor
from visclab.models.device import memory_format, resolve_device, set_threads
from visclab.models.errors import ModelError
from visclab.models.head_data import (
    check_heads_can_learn,
    class_labels,
    ensure_window_range,
    frozen_encoder,
    open_run_store,
    save_window_range,
    viscosity_labels,
)
from visclab.models.latents import INFERENCE_BATCH_SIZE, encode_rows
from visclab.models.resume import ResumePoint
from visclab.models.run import AUTOENCODER_FILE, CLASSIFIER_FILE, Run, check_scheme, regressor_file
from visclab.models.targets import TargetNormalization, TargetSpace
from visclab.models.training import (
    LoopState,
    TrainConfig,
    autocast,
    epoch_metrics,
    fit,
    guarded_step,
    resumed_config,
)

PAPER_REGRESSOR = TrainConfig(epochs=200, batch_size=512, lr=3e-5, augment=False)


def classification_scores(
    classifier: LatentClassifier, latents: np.ndarray, rows: np.ndarray, true: np.ndarray
) -> dict[str, Any]:
    """Window accuracy, video accuracy by majority vote, and how many missed windows lie
    in the videos whose vote is wrong; ``true`` in classifier indices."""
    predicted = classifier.predict(latents)
    videos = np.unique(rows[:, 0])
    in_wrong, wrong_videos = missed_in_wrong_videos(rows, predicted, true, len(classifier.classes))
    return {
        "windows": len(rows),
        "window_accuracy": float((predicted == true).mean()),
        "videos": len(videos),
        "video_accuracy": (len(videos) - wrong_videos) / max(len(videos), 1),
        "missed_windows_in_wrong_videos": in_wrong,
        "wrong_videos": wrong_videos,
    }


def missed_in_wrong_videos(
    rows: np.ndarray, predicted: np.ndarray, true: np.ndarray, n_classes: int
) -> tuple[int, int]:
    """(missed windows that lie in videos whose majority vote is wrong, those videos)."""
    in_wrong = wrong_videos = 0
    for video in np.unique(rows[:, 0]):
        mask = rows[:, 0] == video
        winner, _ = majority_vote(predicted[mask], n_classes)
        if winner != true[mask][0]:
            wrong_videos += 1
            in_wrong += int((predicted[mask] != true[mask]).sum())
    return in_wrong, wrong_videos


C_GRID = (0.001, 0.01, 0.1, 1.0)


def train_classifier(
    run_path: Path | str,
    *,
    window_stride: int = 1,
    c: float | None = None,
    device: str = "auto",
    batch_size: int = INFERENCE_BATCH_SIZE,
    num_threads: int | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Fit the logistic-regression head on train latents; return its train and validation
    metrics (the test videos are left to ``evaluate``).

    ``c`` (inverse regularisation) given: used as is. ``None``: each of :data:`C_GRID` is
    fitted and the one with the best validation window accuracy (ties: the stronger
    regularisation) is kept.

    Raises:
        ModelError: no autoencoder in the run, fewer than two classes, dataset changed,
            no validation videos, a validation class with no train videos.
    """
    run, store, torch_device, encoder = frozen_encoder(run_path, device, num_threads)
    classes = run.classes
    fold = run.fold
    train_rows = split_rows(store, "train", fold, window_stride)
    val_rows = validation_rows(store, run.dataset_path, fold)[:: max(window_stride, 1)]
    check_heads_can_learn(store, train_rows, val_rows)
    train_latents = encode_rows(encoder, store, train_rows, torch_device, batch_size)
    val_latents = encode_rows(encoder, store, val_rows, torch_device, batch_size)
    train_labels = class_labels(store, train_rows, classes)
    candidates = [c] if c is not None else list(C_GRID)
    search: list[dict[str, float]] = []
    best: tuple[float, LatentClassifier, dict[str, Any]] | None = None
    for candidate in candidates:
        fitted = LatentClassifier.fit(train_latents, train_labels, classes, c=candidate, seed=seed)
        true = np.array(
            [fitted.classes.index(store.videos[int(v)].fluid_class) for v in val_rows[:, 0]]
        )
        scores = classification_scores(fitted, val_latents, val_rows, true)
        search.append({"c": candidate, "val_window_accuracy": scores["window_accuracy"]})
        if best is None or scores["window_accuracy"] > best[2]["window_accuracy"]:
            best = (candidate, fitted, scores)
    assert best is not None
    chosen_c, classifier, val_scores = best
    train_true = np.array(
        [classifier.classes.index(store.videos[int(v)].fluid_class) for v in train_rows[:, 0]]
    )
    metrics: dict[str, Any] = {
        "train": classification_scores(classifier, train_latents, train_rows, train_true),
        "val": val_scores,
    }
    sha = classifier.save(run.file(CLASSIFIER_FILE), run.arch.latent_dim)
    run.record_file(CLASSIFIER_FILE, sha)
    save_window_range(run, train_latents, train_rows, val_latents, val_rows)
    run.record.classifier = ClassifierRecord(
        classes=classifier.classes,
        c=chosen_c,
        c_search=search,
        selected_on="val",
        window_stride=window_stride,
        seed=seed,
        autoencoder_sha256=run.sha256(AUTOENCODER_FILE),
        metrics=metrics,
    )
    run.save()
    with run.file("metrics-classifier.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["split", "windows", "window_accuracy", "videos", "video_accuracy"])
        for split, values in metrics.items():
            writer.writerow(
                [
                    split,
                    values["windows"],
                    f"{values['window_accuracy']:.6g}",
                    values["videos"],
                    f"{values['video_accuracy']:.6g}",
                ]
            )
    return metrics


def load_classifier(run: Run) -> LatentClassifier:
    """The run's classifier (see :meth:`Run.classifier`, the one loader)."""
    return run.classifier()


class RegressorTask:
    """Head (+ encoder unless frozen) on z-scored viscosity targets; validation in cP too."""

    def __init__(
        self,
        run: Run,
        store,
        model: ViscosityRegressor,
        scheme: str,
        config: TrainConfig,
        norm: TargetNormalization,
        train_rows: np.ndarray,
        val_rows: np.ndarray,
        device: torch.device,
    ) -> None:
        self.run, self.store, self.model, self.scheme = run, store, model, scheme
        self.config, self.norm, self.device = config, norm, device
        self.val_rows = val_rows
        self.augment = AugmentConfig()
        self.frozen = scheme == "frozen"
        if self.frozen:
            model.encoder.requires_grad_(False)
        params = [p for p in model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)
        self.train_targets = torch.from_numpy(norm.encode(viscosity_labels(store, train_rows)))
        self.val_cp = viscosity_labels(store, val_rows)
        # A frozen encoder without augmentation gives the same latents every epoch: encode
        # once, then train only the head (the same function, many times faster).
        self.cache: tuple[torch.Tensor, torch.Tensor] | None = None
        if self.frozen and not config.augment:
            self.cache = (
                torch.from_numpy(encode_rows(model.encoder, store, train_rows, device)).to(device),
                torch.from_numpy(encode_rows(model.encoder, store, val_rows, device)).to(device),
            )

    def _set_train_mode(self) -> None:
        self.model.train()
        if self.frozen:
            self.model.encoder.eval()  # frozen means BatchNorm statistics too

    def train_batch(self, rows: np.ndarray, generator: torch.Generator) -> float:
        self._set_train_mode()
        target = self.train_targets[torch.from_numpy(rows[:, 2])].to(self.device)
        self.optimizer.zero_grad(set_to_none=True)
        with autocast(self.device, self.config.amp):
            if self.cache is not None:
                output = self.model.head(self.cache[0][torch.from_numpy(rows[:, 2])]).squeeze(1)
            else:
                x = windows_tensor(self.store, rows, self.device)
                if self.config.augment:
                    x = augment_batch(x, self.augment, generator)
                output = self.model(x)
            loss = F.mse_loss(output.float(), target)
        return guarded_step(self.optimizer, loss)

    def predict_val(self) -> np.ndarray:
        self.model.eval()
        outputs = []
        with torch.no_grad(), autocast(self.device, self.config.amp):
            if self.cache is not None:
                outputs.append(self.model.head(self.cache[1]).squeeze(1).float().cpu().numpy())
            else:
                for batch_rows in batches(self.val_rows, self.config.batch_size):
                    x = windows_tensor(self.store, batch_rows, self.device)
                    outputs.append(self.model(x).float().cpu().numpy())
        return np.concatenate(outputs)

    def validate(self) -> dict[str, float]:
        normalized = self.predict_val()
        target = self.norm.encode(self.val_cp)
        predicted_cp = self.norm.decode(normalized)
        return {
            "val_loss": float(np.mean((normalized - target) ** 2)),
            "val_mae_cp": float(np.mean(np.abs(predicted_cp - self.val_cp))),
        }

    def save_best(self, state: LoopState) -> None:
        name = regressor_file(self.scheme)
        sha = save_tensors(
            self.run.file(name),
            self.model.state_dict(),
            kind="regressor",
            arch=self.model.arch,
            extra={"scheme": self.scheme, "target": self.norm.space},
        )
        self.run.record_file(name, sha)
        record = self.run.record.regressors[self.scheme]  # type: ignore[index]
        record.best_epoch = state.best_epoch
        record.best_val_loss = state.best_val_loss
        record.best_val_mae_cp = state.history[-1].get("val_mae_cp")
        self.run.save()

    def save_last(self, state: LoopState) -> None:
        regressor_resume_point(self.run, self.scheme).save(self.model, self.optimizer, state)
        record_progress(self.run.record.regressors[self.scheme], state)  # type: ignore[index]
        self.run.save()


def regressor_resume_point(run: Run, scheme: str) -> ResumePoint:
    return ResumePoint(run, f"regressor-{scheme}", "regressor")


def train_regressor(
    run_path: Path | str,
    scheme: str = "unfrozen",
    config: TrainConfig | None = None,
    *,
    target: TargetSpace = "cp",
    resume: bool = False,
    force: bool = False,
    console: Console | None = None,
    show_progress: bool = True,
) -> dict[str, Any]:
    """Train ``regressor-<scheme>.safetensors``: frozen / unfrozen pretrained encoder, or an
    unpretrained one, with the paper's fully connected head. Returns the run's record.

    ``resume`` continues an interrupted training of this scheme with its stored config
    (``config`` may change only the epochs, the time budget and the threads) and target.

    Raises:
        ModelError: unknown scheme, no autoencoder for a pretrained scheme, empty splits,
            a scheme trained already (without ``resume``/``force``), or nothing to resume.
    """
    check_scheme(scheme)
    run = Run.open(run_path)
    store = open_run_store(run)
    previous = run.record.regressors.get(scheme)  # type: ignore[call-overload]
    norm: TargetNormalization | None = None
    if resume:
        config, target, norm = _resumed_regressor(run, scheme, previous, config)
    elif previous is not None and not force:
        raise ModelError(
            f"run {run.path} already has a {scheme} regressor: pass --resume to continue its "
            "training, --force to train it again from scratch"
        )
    config = config or PAPER_REGRESSOR
    if config.lr is None:
        config = replace(config, lr=PAPER_REGRESSOR.lr)
    set_threads(config.num_threads)
    device = resolve_device(config.device)
    fold = run.fold
    train_rows = split_rows(store, "train", fold, config.window_stride)
    val_rows = cap_rows(validation_rows(store, run.dataset_path, fold), config.val_max_windows)
    train_rows = np.concatenate([train_rows, np.arange(len(train_rows))[:, None]], axis=1)
    if norm is None:
        norm = TargetNormalization.fit(viscosity_labels(store, train_rows), target)
    torch.manual_seed(config.seed)
    arch = run.arch
    model = ViscosityRegressor(arch)
    if scheme != "unpretrained":
        _load_pretrained_encoder(run, scheme, model)
    memory_format(model.to(device), config.channels_last)
    if resume and previous is not None:
        previous.training.epochs = config.epochs
    else:
        regressor_resume_point(run, scheme).clear()
        run.record.regressors[scheme] = RegressorRecord(  # type: ignore[index]
            training=TrainingRecord(**config.to_dict()),
            target=target,
            normalization=NormalizationRecord(**norm.to_dict()),
            pretrained=scheme != "unpretrained",
            autoencoder_sha256=(run.sha256(AUTOENCODER_FILE) if scheme != "unpretrained" else None),
        )
    run.save()
    task = RegressorTask(run, store, model, scheme, config, norm, train_rows, val_rows, device)
    state = LoopState()
    if resume:
        state = regressor_resume_point(run, scheme).restore(model, task.optimizer)
    metrics = epoch_metrics(
        run.file(f"metrics-regressor-{scheme}.csv"),
        ("val_loss", "val_mae_cp"),
        keep_epochs=state.epochs_done if resume else None,
    )
    fit(
        task,
        train_rows,
        len(val_rows),
        config,
        state,
        metrics,
        label=f"regressor ({scheme})",
        console=console,
        show_progress=show_progress,
    )
    if not run.has(regressor_file(scheme)):
        raise ModelError("training stopped before one epoch finished: raise --time-budget-s")
    ensure_window_range(run, store, device)
    return run.record.regressors[scheme]  # type: ignore[index]


def _resumed_regressor(
    run: Run, scheme: str, previous: RegressorRecord | None, config: TrainConfig | None
) -> tuple[TrainConfig, TargetSpace, TargetNormalization]:
    """The stored config (``config`` may change only the epochs, the time budget and the
    threads), target and normalisation of an interrupted training, checked resumable."""
    if previous is None:
        raise ModelError(
            f"run {run.path} has no {scheme} regressor training to resume: start one "
            f"without --resume"
        )
    if previous.pretrained and previous.autoencoder_sha256 != run.sha256(AUTOENCODER_FILE):
        raise ModelError(
            f"the autoencoder of {run.path} was retrained after this {scheme} regressor "
            "was started: start the regressor again with --force"
        )
    resumed = resumed_config(TrainConfig.from_dict(previous.training.model_dump()), config)
    norm = TargetNormalization.from_dict(previous.normalization.model_dump())
    return resumed, previous.target or "cp", norm


def _load_pretrained_encoder(run: Run, scheme: str, model: ViscosityRegressor) -> None:
    """Start a pretrained scheme's encoder from the run's autoencoder."""
    if not run.has(AUTOENCODER_FILE):
        raise ModelError(
            f"scheme {scheme!r} needs the pretrained autoencoder, and {run.path} has none: "
            "train it first, or use --scheme unpretrained"
        )
    tensors, _ = load_tensors(
        run.file(AUTOENCODER_FILE),
        kind="autoencoder",
        arch=run.arch,
        sha256=run.sha256(AUTOENCODER_FILE),
    )
    encoder_state = {
        k.removeprefix("encoder."): v for k, v in tensors.items() if k.startswith("encoder.")
    }
    load_module_state(model.encoder, encoder_state, run.file(AUTOENCODER_FILE))


def load_regressor(
    run: Run, scheme: str, device: torch.device | str = "cpu"
) -> tuple[ViscosityRegressor, TargetNormalization]:
    """One scheme's regressor (see :meth:`Run.regressor`, the one loader)."""
    return run.regressor(scheme, device)
