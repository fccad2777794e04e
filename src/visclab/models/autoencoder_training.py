"""``train_autoencoder``: self-supervised pretraining on a dataset's train windows."""

from __future__ import annotations

import contextlib
import hashlib
import json
import shutil
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from rich.console import Console

from visclab.formats.run_config import (
    ArchitectureRecord,
    AutoencoderRecord,
    DatasetRef,
    Progress,
    TrainingRecord,
)
from visclab.models.architecture import ArchitectureConfig, Autoencoder
from visclab.models.augment import AugmentConfig, augment_batch
from visclab.models.checkpoint import save_tensors
from visclab.models.data import batches, cap_rows, open_store, split_rows, windows_tensor
from visclab.models.device import memory_format, resolve_device, set_threads
from visclab.models.errors import ModelError
from visclab.models.resume import ResumePoint
from visclab.models.run import (
    AUTOENCODER_FILE,
    Run,
    RunConfig,
    autoencoder_file,
    check_new_run_folder,
    is_run_folder,
    remove_run_outputs,
)
from visclab.models.training import (
    LoopState,
    TrainConfig,
    autocast,
    epoch_metrics,
    fit,
    guarded_step,
    resumed_config,
)

METRICS_FILE = "metrics-autoencoder.csv"
PAPER_LR_CLASSIFICATION = 5e-5
PAPER_LR_REGRESSION = 7e-5
SNAPSHOT_EPOCHS = (2, 5)
"""Epochs after which the autoencoder is kept beside its best checkpoint: the best
reconstruction is not the best encoder for a regression clip head, so its cross-validation
chooses among these and the best checkpoint; two, since each costs the search a pass over
the videos (docs/models.md, "Which encoder the regression clip head reads")."""


def split_digest(store) -> str:
    """sha256 of every video's (id, split, fold): changes when the dataset is re-split."""

    rows = sorted((v.id, v.split, v.fold) for v in store.videos)
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()[:16]


def record_progress(record: Progress, state: LoopState) -> None:
    """Write a training loop's progress (epochs, windows, time, stop reason) into ``record``."""
    record.epochs_done = state.epochs_done
    record.windows_seen = state.windows_seen
    record.train_s = round(state.train_s, 3)
    record.stopped_by = state.stopped_by
    if state.fp32_from_epoch is not None:
        record.training.amp = False


def dataset_record(store) -> DatasetRef:
    return DatasetRef(
        split_digest=split_digest(store),
        path=str(Path(store.path).resolve()),
        kind=store.manifest.kind,
        config_hash=store.config_hash,
        config=store.manifest.config,
        classes=list(store.classes),
        window=store.window,
        frame_shape=tuple(store.frame_shape),
        videos=len(store.videos),
        train_videos=len(store.indices("train")),
        val_videos=len(store.indices("val")),
        test_videos=len(store.indices("test")),
    )


def validation_rows(store, dataset: Path | str, fold: int | None) -> np.ndarray:
    """Every window of the validation videos: what selects epochs and hyper-parameters.

    Raises:
        ModelError: the dataset has no validation videos (built before splits had one).
    """
    rows = split_rows(store, "val", fold)
    if len(rows) == 0:
        raise ModelError(
            f"dataset {dataset} has no validation videos (model selection never uses the "
            "test videos): re-split it with `visclab dataset split "
            f"{dataset} --val-fraction 0.15` (same seed keeps its test videos)"
        )
    return rows


def paper_lr(store) -> float:
    """5e-5 for a classification dataset (several fluid classes), 7e-5 for regression."""
    return PAPER_LR_CLASSIFICATION if len(store.classes) > 1 else PAPER_LR_REGRESSION


def mse_over(
    model: torch.nn.Module,
    store,
    rows: np.ndarray,
    device: torch.device,
    batch_size: int,
    amp: bool,
) -> float:
    """Mean squared reconstruction error over ``rows`` (eval mode, no augmentation)."""
    model.eval()
    total, count = 0.0, 0
    with torch.no_grad(), autocast(device, amp):
        for batch_rows in batches(rows, batch_size):
            x = windows_tensor(store, batch_rows, device)
            total += F.mse_loss(model(x).float(), x, reduction="sum").item()
            count += x.numel()
    return total / max(count, 1)


def reconstruction_step(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    x: torch.Tensor,
    device: torch.device,
    bf16: bool,
) -> float:
    """One optimiser step of the reconstruction loss on the batch ``x``; returns the loss,
    NaN where the step was skipped (:func:`guarded_step`) (the step training, the demo's
    probe and ``bench_train.py`` all time)."""
    optimizer.zero_grad(set_to_none=True)
    with autocast(device, bf16):
        loss = F.mse_loss(model(x).float(), x)
    return guarded_step(optimizer, loss)


class AutoencoderTask:
    def __init__(
        self,
        run: Run,
        store,
        model: Autoencoder,
        config: TrainConfig,
        augment: AugmentConfig,
        val_rows: np.ndarray,
        device: torch.device,
    ) -> None:
        self.run, self.store, self.model = run, store, model
        self.config, self.augment, self.val_rows, self.device = config, augment, val_rows, device
        self.optimizer = torch.optim.Adam(
            model.parameters(), lr=config.lr, weight_decay=config.weight_decay
        )

    def train_batch(self, rows: np.ndarray, generator: torch.Generator) -> float:
        x = windows_tensor(self.store, rows, self.device)
        if self.config.augment:
            x = augment_batch(x, self.augment, generator)
        return reconstruction_step(self.model, self.optimizer, x, self.device, self.config.amp)

    def validate(self) -> dict[str, float]:
        return {
            "val_loss": mse_over(
                self.model,
                self.store,
                self.val_rows,
                self.device,
                self.config.batch_size,
                self.config.amp,
            )
        }

    def _save_weights(self, name: str) -> None:
        sha = save_tensors(
            self.run.file(name), self.model.state_dict(), kind="autoencoder", arch=self.model.arch
        )
        self.run.record_file(name, sha)

    def save_best(self, state: LoopState) -> None:
        self._save_weights(AUTOENCODER_FILE)
        self.run.record.autoencoder.best_epoch = state.best_epoch
        self.run.record.autoencoder.best_val_mse = state.best_val_loss
        self.run.save()

    def save_last(self, state: LoopState) -> None:
        snapshot = autoencoder_file(state.epochs_done)
        if state.epochs_done in SNAPSHOT_EPOCHS and not self.run.has(snapshot):
            self._save_weights(snapshot)
        ResumePoint(self.run, "autoencoder", "autoencoder").save(self.model, self.optimizer, state)
        record_progress(self.run.record.autoencoder, state)
        self.run.save()


@contextlib.contextmanager
def removed_on_failure(folder: Path) -> Iterator[None]:
    """Remove ``folder`` when the block fails, if the block created it (a retry then
    starts clean; a folder that was there before is never removed)."""
    existed = folder.exists()
    try:
        yield
    except BaseException:
        if not existed:
            shutil.rmtree(folder, ignore_errors=True)
        raise


def new_run(
    out: Path, store, config: TrainConfig, arch: ArchitectureConfig, augment: AugmentConfig
) -> Run:
    """The run folder of a fresh training: a run already at ``out`` (``--force``, checked
    by :func:`check_new_run_folder`) loses every output it had first."""
    if is_run_folder(out):
        remove_run_outputs(out)
    return Run.create(
        out,
        RunConfig(
            architecture=ArchitectureRecord(**arch.to_dict()),
            input_shape=arch.input_shape,
            dataset=dataset_record(store),
            autoencoder=AutoencoderRecord(
                training=TrainingRecord(**config.to_dict()), augment=augment.to_dict()
            ),
        ),
    )


def train_autoencoder(
    dataset: Path | str,
    out: Path | str,
    config: TrainConfig | None = None,
    *,
    arch: ArchitectureConfig | None = None,
    augment: AugmentConfig | None = None,
    resume: bool = False,
    force: bool = False,
    console: Console | None = None,
    show_progress: bool = True,
) -> Path:
    """Pretrain the autoencoder on ``dataset``'s train videos; return the run folder.

    Validation is the dataset's validation videos, every epoch (never the test videos,
    which only the final evaluation sees); the checkpoint with the lowest validation MSE
    is ``autoencoder.safetensors``. ``arch``'s
    ``input_shape`` is replaced by the dataset's (window, h, w).

    Raises:
        ModelError: run folder exists (without ``resume``/``force``), ``out`` is not a
            run folder, empty splits, bad knobs, or a resume that does not match the run.
            Everything is checked before the run folder is written.
    """
    out = Path(out)
    store = open_store(dataset)
    if resume:
        run = Run.open(out)
        record = run.record
        if record.dataset.config_hash != store.config_hash:
            raise ModelError(
                f"cannot resume {out}: it was trained on a dataset with processing config "
                f"{record.dataset.config_hash}, {dataset} has "
                f"{store.config_hash}; resume with the same dataset or start a new run"
            )
        trained = record.autoencoder
        config = resumed_config(TrainConfig.from_dict(trained.training.model_dump()), config)
        arch = run.arch
        augment = AugmentConfig.from_dict(trained.augment)
    else:
        check_new_run_folder(out, force)
        config = config or TrainConfig()
        if config.lr is None:
            config = replace(config, lr=paper_lr(store))
        arch = replace(arch or ArchitectureConfig(), input_shape=(store.window, *store.frame_shape))
        augment = augment or AugmentConfig()
    train_rows = split_rows(store, "train", config.fold, config.window_stride)
    val_rows = cap_rows(validation_rows(store, dataset, config.fold), config.val_max_windows)
    set_threads(config.num_threads)
    device = resolve_device(config.device)
    torch.manual_seed(config.seed)
    model = memory_format(Autoencoder(arch).to(device), config.channels_last)
    with removed_on_failure(out):
        if not resume:
            run = new_run(out, store, config, arch, augment)
        task = AutoencoderTask(run, store, model, config, augment, val_rows, device)
        state = LoopState()
        if resume:
            state = ResumePoint(run, "autoencoder", "autoencoder").restore(model, task.optimizer)
            run.record.autoencoder.training.epochs = config.epochs
        metrics = epoch_metrics(
            run.file(METRICS_FILE), keep_epochs=state.epochs_done if resume else None
        )
    fit(
        task,
        train_rows,
        len(val_rows),
        config,
        state,
        metrics,
        label="autoencoder",
        console=console,
        show_progress=show_progress,
    )
    if not run.has(AUTOENCODER_FILE):
        raise ModelError("training stopped before one epoch finished: raise --time-budget-s")
    return run.path


def load_autoencoder(run: Run, device: torch.device | str = "cpu") -> Autoencoder:
    """The run's best autoencoder (see :meth:`Run.autoencoder`, the one loader)."""
    return run.autoencoder(device)
