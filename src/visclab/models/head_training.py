"""Training the downstream heads: ``train_classifier`` and ``train_regressor``."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from rich.console import Console

from visclab.models.architecture import ViscosityRegressor
from visclab.models.augment import AugmentConfig, augment_batch
from visclab.models.autoencoder_training import (
    SNAPSHOT_EPOCHS,
    load_autoencoder,
    record_progress,
    split_digest,
    validation_rows,
)
from visclab.models.checkpoint import load_module_state, load_tensors, save_tensors
from visclab.models.classifier import LatentClassifier, majority_vote
from visclab.models.clip_head import (
    ALPHA_GRID,
    CLIP_HEAD_FILE,
    FIRST_WINDOWS_GRID,
    LEVEL_ESTIMATES,
    LEVEL_REGRESSORS,
    MOTION_GRID,
    ClipHead,
    ClipRegressor,
    LevelRegressor,
    clip_features,
    cross_validated,
    dataset_motion,
    feature_rows,
    fit_shrunk_lda,
    motion_rows,
    with_motion,
)
from visclab.models.data import batches, cap_rows, open_store, split_rows, windows_tensor
from visclab.models.device import memory_format, resolve_device, set_threads
from visclab.models.errors import ModelError
from visclab.models.feature_range import (
    CLIP_HEAD_RANGE_FILE,
    WINDOW_RANGE_FILE,
    fit_feature_range,
    save_range,
    window_range_features,
)
from visclab.models.latents import INFERENCE_BATCH_SIZE, encode_rows
from visclab.models.resume import ResumePoint
from visclab.models.run import (
    AUTOENCODER_FILE,
    CLASSIFIER_FILE,
    ClassifierRecord,
    ClipHeadRecord,
    NormalizationRecord,
    RegressorRecord,
    Run,
    TrainingRecord,
    autoencoder_file,
    check_scheme,
    regressor_file,
)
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


def open_run_store(run: Run):
    """The run's dataset, checked to be the one it was trained on."""
    store = open_store(run.dataset_path)
    trained_on = run.record.dataset
    if store.config_hash != trained_on.config_hash:
        raise ModelError(
            f"dataset {run.dataset_path} now has processing config {store.config_hash}, the run "
            f"was trained on {trained_on.config_hash}: the dataset was rebuilt; "
            "retrain the run on it"
        )
    recorded = trained_on.split_digest
    if recorded is not None and recorded != split_digest(store):
        raise ModelError(
            f"dataset {run.dataset_path} was re-split after this run was trained: its test "
            "videos may have been training videos; train a new run on the new split"
        )
    return store


def class_labels(store, rows: np.ndarray, classes: list[str]) -> np.ndarray:
    per_video = {
        int(v): classes.index(store.videos[int(v)].fluid_class) for v in np.unique(rows[:, 0])
    }
    return np.array([per_video[int(v)] for v in rows[:, 0]], dtype=np.int64)


def viscosity_labels(store, rows: np.ndarray) -> np.ndarray:
    return np.array([store.videos[int(v)].viscosity_cp for v in rows[:, 0]], dtype=np.float64)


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
MOTION_TASKS = ("classification", "regression")
"""The clip heads offered the surface motion; regression too since the build measures it
before the resize (docs/models.md, "The surface motion")."""
REGRESSION_CANDIDATES = [
    (regressor, a) for regressor in ("ridge", *LEVEL_REGRESSORS) for a in ALPHA_GRID
]


def check_heads_can_learn(store, train_rows: np.ndarray, val_rows: np.ndarray) -> None:
    """A head needs train videos, and train videos of every class it is validated on."""
    if len(train_rows) == 0:
        raise ModelError("no training windows: the dataset's train split is empty")
    names = {store.videos[int(v)].fluid_class for v in np.unique(val_rows[:, 0])}
    train_names = {store.videos[int(v)].fluid_class for v in np.unique(train_rows[:, 0])}
    if names - train_names:
        raise ModelError(
            f"validation videos of class {sorted(names - train_names)} have no train videos: "
            "re-split the dataset so every class is in the train split"
        )


def save_window_range(
    run: Run,
    train_latents: np.ndarray,
    train_rows: np.ndarray,
    val_latents: np.ndarray,
    val_rows: np.ndarray,
) -> None:
    """Fit and store the window heads' training range on the best encoder's latents of
    the train videos, its threshold on the validation videos' (the caller saves
    ``config.json``)."""
    _, train_x = window_range_features(train_latents, train_rows)
    _, val_x = window_range_features(val_latents, val_rows)
    fitted = fit_feature_range(
        train_x,
        val_x,
        features="window latents",
        encoder_sha256=run.sha256(AUTOENCODER_FILE),
    )
    save_range(run, WINDOW_RANGE_FILE, fitted)


def _frozen_encoder(run_path: Path | str, device: str, num_threads: int | None):
    """The run, its (checked) dataset, the device and the trained encoder a head reads."""
    run = Run.open(run_path)
    store = open_run_store(run)
    set_threads(num_threads)
    torch_device = resolve_device(device)
    return run, store, torch_device, load_autoencoder(run, torch_device).encoder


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
    run, store, torch_device, encoder = _frozen_encoder(run_path, device, num_threads)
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
        config = resumed_config(TrainConfig.from_dict(previous.training.model_dump()), config)
        target = previous.target or "cp"
        norm = TargetNormalization.from_dict(previous.normalization.model_dump())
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
        if not run.has(AUTOENCODER_FILE):
            raise ModelError(
                f"scheme {scheme!r} needs the pretrained autoencoder, and {run.path} has none: "
                "train it first, or use --scheme unpretrained"
            )
        tensors, _ = load_tensors(
            run.file(AUTOENCODER_FILE),
            kind="autoencoder",
            arch=arch,
            sha256=run.sha256(AUTOENCODER_FILE),
        )
        encoder_state = {
            k.removeprefix("encoder."): v for k, v in tensors.items() if k.startswith("encoder.")
        }
        load_module_state(model.encoder, encoder_state, run.file(AUTOENCODER_FILE))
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
    _ensure_window_range(run, store, device)
    return run.record.regressors[scheme]  # type: ignore[index]


def _ensure_window_range(run: Run, store, device: torch.device) -> None:
    """The window range, fitted on the best encoder unless the run holds one fitted on it
    already (a run without an autoencoder has none: its verdicts stay unknown)."""
    from visclab.models.feature_range import FeatureRange

    if not run.has(AUTOENCODER_FILE):
        return
    if run.has(WINDOW_RANGE_FILE):
        try:
            stored = FeatureRange.load(
                run.file(WINDOW_RANGE_FILE),
                dim=2 * run.arch.latent_dim,
                sha256=run.sha256(WINDOW_RANGE_FILE),
            )
        except ModelError:  # damaged or edited: fitted again below
            stored = None
        if stored is not None and stored.record.encoder_sha256 == run.sha256(AUTOENCODER_FILE):
            return
    encoder = load_autoencoder(run, device).encoder
    train_rows = feature_rows(split_rows(store, "train", run.fold))
    val_rows = feature_rows(validation_rows(store, run.dataset_path, run.fold))
    save_window_range(
        run,
        encode_rows(encoder, store, train_rows, device),
        train_rows,
        encode_rows(encoder, store, val_rows, device),
        val_rows,
    )
    run.save()


def load_regressor(
    run: Run, scheme: str, device: torch.device | str = "cpu"
) -> tuple[ViscosityRegressor, TargetNormalization]:
    """One scheme's regressor (see :meth:`Run.regressor`, the one loader)."""
    return run.regressor(scheme, device)


def _snapshot_epochs(run: Run) -> list[int]:
    """The epochs of the autoencoder snapshots the run kept, less the best epoch's (the
    best checkpoint holds the same weights)."""
    best_epoch = run.record.autoencoder.best_epoch
    return [
        epoch
        for epoch in SNAPSHOT_EPOCHS
        if epoch != best_epoch and run.has(autoencoder_file(epoch))
    ]


def train_clip_head(
    run_path: Path | str,
    *,
    device: str = "auto",
    batch_size: int = INFERENCE_BATCH_SIZE,
    num_threads: int | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Fit the clip head (:mod:`visclab.models.clip_head`) on the latents of the run's
    train and validation videos; return its figures: cross-validated (what chose it), on
    the validation videos when fitted on the train videos alone, and on the videos it was
    finally fitted on.

    Classification runs (two or more classes) get a shrunk LDA per video, its span chosen
    by cross-validated video accuracy; regression runs a log10-cP ridge (each α of
    :data:`ALPHA_GRID`, plain or read against the levels), span and regressor chosen by
    the cross-validated mean absolute log10 error (ties: the shorter span, then the first
    of :data:`REGRESSION_CANDIDATES`). A regression head is also offered the autoencoder
    snapshots the run kept (:data:`SNAPSHOT_EPOCHS`): the cross-validation chooses which
    encoder it reads (ties: the best checkpoint's).

    Raises:
        ModelError: no autoencoder, dataset changed, no validation videos, a validation
            class with no train videos, a class or level with a single video.
    """
    run, store, torch_device, best_encoder = _frozen_encoder(run_path, device, num_threads)
    fold = run.fold
    train_rows = split_rows(store, "train", fold)
    val_rows = validation_rows(store, run.dataset_path, fold)
    check_heads_can_learn(store, train_rows, val_rows)
    train_rows, val_rows = feature_rows(train_rows), feature_rows(val_rows)
    classification = len(run.classes) >= 2
    task = "classification" if classification else "regression"
    metric = "video_accuracy" if classification else "mean_abs_log10_error"
    figure_of = _clip_class_figures if classification else _clip_regression_figures

    def labels_of(videos: np.ndarray) -> np.ndarray:
        if classification:
            return class_labels(store, videos[:, None], run.classes)
        return viscosity_labels(store, videos[:, None])

    def fit(x: np.ndarray, labels: np.ndarray, candidate: tuple[str, float] | None):
        """The head's model: ``candidate`` (regressor, α) for regression."""
        if classification or candidate is None:
            return fit_shrunk_lda(x, labels, run.classes)
        regressor, alpha = candidate
        if regressor in LEVEL_REGRESSORS:
            estimate = LEVEL_ESTIMATES[regressor]
            return LevelRegressor.fit(x, labels, alpha, seed=seed, estimate=estimate)
        return ClipRegressor.fit(x, labels, alpha)

    def error_sum(model, x: np.ndarray, labels: np.ndarray) -> float:
        if classification:  # by name: a head knows only the classes it was fitted on
            predicted = np.array(model.classes)[model.predict(x.astype(np.float32))]
            return float((predicted != np.array(run.classes)[labels]).sum())
        return float(np.abs(np.log10(model.predict_cp(x)) - np.log10(labels)).sum())

    # The surface motion is offered where every train and validation video carries it
    # (not: a clip too short for it, masks it could not be measured on, a dataset built
    # before it was measured); otherwise the search holds the latents alone.
    motion_of = dataset_motion(store)
    offer_motion = task in MOTION_TASKS and all(
        motion_of(int(v)) is not None
        for v in np.unique(np.concatenate([train_rows[:, 0], val_rows[:, 0]]))
    )

    def with_weighted_motion(x: np.ndarray, videos: np.ndarray, weight: int) -> np.ndarray:
        return with_motion(x, motion_rows(motion_of, videos), weight) if weight else x

    # Which encoder a classification head would rather read is not measured: it reads the
    # best checkpoint's, and the search stays as long as it was.
    encoder_epochs: list[int | None] = [None] if classification else [None, *_snapshot_epochs(run)]
    search: list[dict[str, float | str]] = []
    Choice = tuple[int | None, int, int, tuple[str, float] | None]
    best: tuple[float, Choice, dict[str, float | str]] | None = None
    features: dict[Choice, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
    window_x: tuple[np.ndarray, np.ndarray] | None = None
    for encoder_epoch in encoder_epochs:
        encoder = (
            best_encoder
            if encoder_epoch is None
            else run.autoencoder(torch_device, epoch=encoder_epoch).encoder
        )
        train_latents = encode_rows(encoder, store, train_rows, torch_device, batch_size)
        val_latents = encode_rows(encoder, store, val_rows, torch_device, batch_size)
        for first_windows in FIRST_WINDOWS_GRID:
            train_videos, train_latent_x = clip_features(train_latents, train_rows, first_windows)
            val_videos, val_latent_x = clip_features(val_latents, val_rows, first_windows)
            if encoder_epoch is None and first_windows == 0:  # what the window range reads
                window_x = (train_latent_x, val_latent_x)
            labels = np.concatenate([labels_of(train_videos), labels_of(val_videos)])
            strata = labels if classification else np.round(np.log10(labels) * 1000).astype(int)
            for motion_weight in MOTION_GRID if offer_motion else (0,):
                train_x = with_weighted_motion(train_latent_x, train_videos, motion_weight)
                val_x = with_weighted_motion(val_latent_x, val_videos, motion_weight)
                x = np.concatenate([train_x, val_x])
                for candidate in [None] if classification else REGRESSION_CANDIDATES:

                    def fit_and_score(a, b, x=x, labels=labels, candidate=candidate) -> float:
                        return error_sum(fit(x[a], labels[a], candidate), x[b], labels[b])

                    error = cross_validated(x, strata, fit_and_score, seed=seed)
                    value = 1.0 - error if classification else error
                    entry: dict[str, float | str] = {
                        "encoder_epoch": encoder_epoch or run.record.autoencoder.best_epoch,
                        "first_windows": first_windows,
                        "motion_weight": motion_weight,
                        f"cv_{metric}": value,
                    }
                    if candidate is not None:
                        entry["regressor"], entry["alpha"] = candidate
                    search.append(entry)
                    choice = (encoder_epoch, first_windows, motion_weight, candidate)
                    features[choice] = (train_videos, train_x, val_videos, val_x)
                    if best is None or error < best[0]:
                        best = (error, choice, entry)
    assert best is not None
    _, choice, chosen = best
    encoder_epoch, first_windows, motion_weight, candidate = choice
    alpha = None if candidate is None else candidate[1]
    train_videos, train_x, val_videos, val_x = features[choice]
    train_labels, val_labels = labels_of(train_videos), labels_of(val_videos)
    held_out = ClipHead(task, first_windows, fit(train_x, train_labels, candidate), motion_weight)
    all_videos = np.concatenate([train_videos, val_videos])
    all_x = np.concatenate([train_x, val_x])
    head = ClipHead(
        task,
        first_windows,
        fit(all_x, np.concatenate([train_labels, val_labels]), candidate),
        motion_weight,
    )
    metrics = {
        "cross-validated": {"videos": len(all_videos), metric: chosen[f"cv_{metric}"]},
        "val (fitted on train)": figure_of(held_out, store, val_videos, val_x),
        "train + val (fitted)": figure_of(head, store, all_videos, all_x),
    }
    sha = head.save(run.file(CLIP_HEAD_FILE), run.arch.latent_dim)
    run.record_file(CLIP_HEAD_FILE, sha)
    # Both ranges on the train videos alone, their thresholds on the validation videos.
    clip_range = fit_feature_range(
        head.range_features(train_x),
        head.range_features(val_x),
        features="clip head",
        encoder_sha256=run.sha256(autoencoder_file(encoder_epoch)),
    )
    save_range(run, CLIP_HEAD_RANGE_FILE, clip_range)
    if window_x is None:
        _ensure_window_range(run, store, torch_device)
    else:
        window_range = fit_feature_range(
            *window_x, features="window latents", encoder_sha256=run.sha256(AUTOENCODER_FILE)
        )
        save_range(run, WINDOW_RANGE_FILE, window_range)
    run.record.clip_head = ClipHeadRecord(
        task=head.task,
        first_windows=head.first_windows,
        motion_weight=head.motion_weight,
        alpha=alpha,
        regressor=head.regressor,
        search=search,
        selected_on="cross-validation",
        fitted_on="train+val",
        classes=head.classes,
        encoder_epoch=encoder_epoch,
        autoencoder_sha256=run.sha256(autoencoder_file(encoder_epoch)),
        metrics=metrics,
    )
    run.save()
    return metrics


def _clip_class_figures(head: ClipHead, store, videos: np.ndarray, x: np.ndarray) -> dict[str, Any]:
    predicted = head.predict(x)
    true = class_labels(store, videos[:, None], head.classes)
    return {"videos": len(videos), "video_accuracy": float((predicted == true).mean())}


def _clip_regression_figures(
    head: ClipHead, store, videos: np.ndarray, x: np.ndarray
) -> dict[str, Any]:
    predicted = head.predict(x)
    true = viscosity_labels(store, videos[:, None])
    return {
        "videos": len(videos),
        "mean_abs_log10_error": float(np.mean(np.abs(np.log10(predicted) - np.log10(true)))),
        "video_mae_cp": float(np.mean(np.abs(predicted - true))),
    }
