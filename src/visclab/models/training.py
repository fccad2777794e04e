"""The epoch loop shared by autoencoder and regressor training.

Knobs for small machines (the paper trains 300 epochs of 16 k windows on a GPU; two CPU
cores manage a few dozen windows a second): ``window_stride`` keeps every n-th window
start, ``windows_per_video`` makes an epoch a fresh random draw of that many windows of
every train video (neighbouring windows share 11 of 12 frames, so a few per video and
more epochs see more variety per second than every window once),
``max_windows_per_epoch`` caps an epoch (a fresh random subset each epoch),
``patience_epochs`` stops when validation has not improved for that many epochs,
``val_max_windows`` caps validation (an even, fixed subset), and ``time_budget_s`` stops
training once the budget would be exceeded, after validating what was trained so the
best checkpoint is kept. Each epoch's shuffle and augmentation are seeded from
(seed, epoch), so ``--resume`` continues the same sequence without saving RNG state.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from pydantic import ValidationError
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from visclab.atomic_file import write_text_atomic
from visclab.cli_bounds import SEED_MAX, THREADS_MAX
from visclab.formats.base import record_problem
from visclab.formats.train_state import TrainStateRecord
from visclab.models.data import batches
from visclab.models.errors import ModelError


@dataclass
class TrainConfig:
    """One training's settings; stored in the run's ``config.json``."""

    epochs: int = 300
    batch_size: int = 512
    lr: float | None = None  # None: the paper's value for the task
    weight_decay: float = 1e-5
    window_stride: int = 1
    windows_per_video: int | None = None
    max_windows_per_epoch: int | None = None
    val_max_windows: int | None = None
    time_budget_s: float | None = None
    seed: int = 0
    device: str = "auto"
    amp: bool = False  # bf16 autocast (CUDA; on CPU only where bf16 is fast)
    channels_last: bool = False  # channels_last_3d weights (faster Conv3d on some CPUs)
    num_threads: int | None = None
    augment: bool = True
    fold: int | None = None
    patience_epochs: int | None = None

    def __post_init__(self) -> None:
        checks = [
            (self.epochs >= 1, f"epochs must be ≥ 1, got {self.epochs}"),
            (self.batch_size >= 1, f"batch size must be ≥ 1, got {self.batch_size}"),
            (
                self.lr is None or (math.isfinite(self.lr) and self.lr > 0),
                f"learning rate must be a finite number > 0, got {self.lr}",
            ),
            (
                math.isfinite(self.weight_decay) and self.weight_decay >= 0,
                f"weight decay must be a finite number ≥ 0, got {self.weight_decay}",
            ),
            (0 <= self.seed <= SEED_MAX, f"seed must be in 0–{SEED_MAX}, got {self.seed}"),
            (
                self.num_threads is None or 1 <= self.num_threads <= THREADS_MAX,
                f"threads must be in 1–{THREADS_MAX}, got {self.num_threads}",
            ),
            (self.fold is None or self.fold >= 0, f"fold must be ≥ 0, got {self.fold}"),
            (self.window_stride >= 1, f"window stride must be ≥ 1, got {self.window_stride}"),
            (
                self.windows_per_video is None or self.windows_per_video >= 1,
                f"windows per video must be ≥ 1, got {self.windows_per_video}",
            ),
            (
                self.patience_epochs is None or self.patience_epochs >= 1,
                f"patience must be ≥ 1 epoch, got {self.patience_epochs}",
            ),
            (
                self.max_windows_per_epoch is None or self.max_windows_per_epoch >= 1,
                "max windows per epoch must be ≥ 1",
            ),
            (
                self.val_max_windows is None or self.val_max_windows >= 1,
                "validation windows must be ≥ 1",
            ),
            (self.time_budget_s is None or self.time_budget_s > 0, "time budget must be > 0 s"),
        ]
        for ok, message in checks:
            if not ok:
                raise ModelError(f"training config: {message}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


def resumed_config(stored: TrainConfig, given: TrainConfig | None) -> TrainConfig:
    """The config a resumed training runs with: the stored one, where ``given`` may change
    only the length, the time budget and the threads."""
    if given is None:
        return stored
    return replace(
        stored,
        epochs=given.epochs,
        time_budget_s=given.time_budget_s,
        num_threads=given.num_threads,
    )


@dataclass
class LoopState:
    """Progress of a training, saved after every epoch for ``--resume``."""

    epochs_done: int = 0
    best_val_loss: float = math.inf
    best_epoch: int = -1
    windows_seen: int = 0
    train_s: float = 0.0
    stopped_by: str = ""
    history: list[dict[str, float]] = field(default_factory=list)
    fp32_from_epoch: int | None = None  # bf16 gave non-finite values: fp32 from this epoch

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["best_val_loss"] = None if math.isinf(self.best_val_loss) else self.best_val_loss
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LoopState:
        data = dict(data)
        if data.get("best_val_loss") is None:
            data["best_val_loss"] = math.inf
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def save(self, path: Path) -> None:
        """Write ``train-state-*.json`` atomically (validated as :class:`TrainStateRecord`)."""
        record = TrainStateRecord.model_validate(self.to_dict())
        write_text_atomic(path, record.model_dump_json(indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> LoopState:
        """Read a saved state, validated (wrong types, negative counts, non-finite numbers
        and unknown fields are refused with the file, field and value).

        Raises:
            ModelError: unreadable or invalid.
        """
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as error:
            raise ModelError(
                f"cannot resume: {path} is damaged ({error}); start the run again with --force"
            ) from None
        try:
            record = TrainStateRecord.model_validate_json(text, strict=True)
        except ValidationError as error:
            raise ModelError(
                f"cannot resume: {record_problem(path, error)}; start the run again with --force"
            ) from None
        return cls.from_dict(record.model_dump())


class Task(Protocol):
    """What the loop needs from a training task."""

    model: torch.nn.Module
    config: TrainConfig

    def train_batch(self, rows: np.ndarray, generator: torch.Generator) -> float:
        """One optimiser step on ``rows``; returns the mean loss of the batch."""

    def validate(self) -> dict[str, float]:
        """Metrics on the held-out windows; must contain ``val_loss``."""

    def save_best(self, state: LoopState) -> None: ...

    def save_last(self, state: LoopState) -> None: ...


def autocast(device: torch.device, enabled: bool):
    """bf16 autocast context (a no-op when disabled)."""
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=enabled)


def guarded_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> float:
    """Back-propagate ``loss`` and step ``optimizer`` only when the loss and every gradient
    are finite; returns the loss, or NaN for a step that was skipped.

    A skipped step leaves the weights as they were: one non-finite batch must not poison
    the model (bf16 kernels on some CPUs return NaN now and then from finite inputs)."""
    if not torch.isfinite(loss):
        optimizer.zero_grad(set_to_none=True)
        return math.nan
    loss.backward()
    params = [p for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
    if params and not torch.isfinite(torch.nn.utils.clip_grad_norm_(params, math.inf)):
        optimizer.zero_grad(set_to_none=True)
        return math.nan
    optimizer.step()
    return float(loss.item())


class MetricsCsv:
    """Appends one row per epoch. Resuming keeps the rows of the ``keep_epochs`` epochs
    already done (dropping any of an epoch that was interrupted); otherwise starts afresh."""

    def __init__(self, path: Path, columns: list[str], *, keep_epochs: int | None = None) -> None:
        self.path = path
        self.columns = columns
        kept: list[list[str]] = []
        if keep_epochs is not None and path.is_file():
            with path.open(newline="") as handle:
                kept = [r for r in list(csv.reader(handle))[1:] if r and int(r[0]) <= keep_epochs]
        with path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(columns)
            writer.writerows(kept)

    def write(self, row: dict[str, Any]) -> None:
        with self.path.open("a", newline="") as handle:
            csv.writer(handle).writerow([_fmt(row.get(c, "")) for c in self.columns])


def epoch_metrics(
    path: Path, val_columns: tuple[str, ...] = ("val_loss",), *, keep_epochs: int | None = None
) -> MetricsCsv:
    """The per-epoch CSV of a training: epoch, train loss, the task's validation metrics,
    then what :func:`fit` measures of the loop itself."""
    columns = ["epoch", "train_loss", *val_columns]
    columns += ["train_windows", "windows_per_s", "epoch_s", "elapsed_s", "best"]
    return MetricsCsv(path, columns, keep_epochs=keep_epochs)


def _fmt(value: Any) -> Any:
    return f"{value:.6g}" if isinstance(value, float) else value


def epoch_rows(
    train_rows: np.ndarray, windows_per_video: int | None, rng: np.random.Generator
) -> np.ndarray:
    """One epoch's training rows, shuffled: all of them, or ``windows_per_video`` drawn
    without replacement from each video (all of a video that has fewer)."""
    order = rng.permutation(len(train_rows))
    if windows_per_video is None:
        return train_rows[order]
    shuffled = train_rows[order]
    videos = shuffled[:, 0]
    # Rank of each row among its video's rows in the shuffled order: keep the first k.
    by_video = np.argsort(videos, kind="stable")
    sorted_videos = videos[by_video]
    starts = np.searchsorted(sorted_videos, sorted_videos, side="left")
    rank = np.empty(len(videos), dtype=np.int64)
    rank[by_video] = np.arange(len(videos)) - starts
    return shuffled[rank < windows_per_video]


def _fall_back_to_fp32(
    task: Task, state: LoopState, epoch: int, what: str, console: Console
) -> None:
    """A non-finite value under bf16 autocast: go on in fp32 (the step was skipped). The
    same in fp32 means the training diverged."""
    if not task.config.amp:
        raise ModelError(f"training diverged ({what}) in epoch {epoch + 1}: lower --lr")
    task.config.amp = False
    state.fp32_from_epoch = epoch + 1
    console.print(
        f"bf16 gave a non-finite value ({what}) in epoch {epoch + 1} on this device: the "
        "step was skipped and training goes on in fp32",
        highlight=False,
    )


def fit(
    task: Task,
    train_rows: np.ndarray,
    val_windows: int,
    config: TrainConfig,
    state: LoopState,
    metrics: MetricsCsv,
    *,
    label: str,
    console: Console | None = None,
    show_progress: bool = True,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
) -> LoopState:
    """Train ``task`` until ``config.epochs`` epochs are done or the time budget ends."""
    if len(train_rows) == 0:
        raise ModelError("no training windows: the dataset's train split is empty")
    per_epoch = _windows_per_epoch(train_rows, config)
    batches_per_epoch = math.ceil(per_epoch / config.batch_size)
    budget = _BudgetClock(config.time_budget_s, val_windows)
    remaining_epochs = config.epochs - state.epochs_done
    if remaining_epochs <= 0:
        return state
    progress = _progress(console, show_progress)
    with progress:
        bar = progress.add_task(label, total=remaining_epochs * batches_per_epoch, info="")

        def advanced(epoch: int, loss: float) -> None:
            progress.update(
                bar, advance=1, info=f"epoch {epoch + 1}/{config.epochs} loss {loss:.4g}"
            )

        for epoch in range(state.epochs_done, config.epochs):
            rng = np.random.default_rng([config.seed, epoch])
            rows = epoch_rows(train_rows, config.windows_per_video, rng)[:per_epoch]
            epoch_start = time.perf_counter()
            loss_sum, seen, stopped = _train_epoch(
                task, state, rows, epoch, config, budget, progress.console, advanced
            )
            if seen == 0:  # the budget ended before this epoch's first step
                state.stopped_by = "time budget"
                if state.epochs_done > 0:
                    task.save_last(state)
                break
            train_s = time.perf_counter() - epoch_start
            val = _validate(task, state, epoch, progress.console, budget)
            row = _record_epoch(state, epoch, loss_sum, seen, train_s, val, budget)
            if row["best"]:
                task.save_best(state)
            stopped = _stop_reason(state, config, stopped)
            task.save_last(state)
            metrics.write(row)
            if show_progress and not progress.console.is_terminal:
                # No live bar without a terminal (CI, `make demo > log`): one line an epoch.
                progress.console.print(
                    f"{label}: epoch {epoch + 1}/{config.epochs} train {row['train_loss']:.4g} "
                    f"val {row['val_loss']:.4g} ({row['windows_per_s']:.0f} windows/s, "
                    f"{row['elapsed_s']:.0f} s)",
                    highlight=False,
                    soft_wrap=True,  # one log line, however narrow the console
                )
            if on_epoch is not None:
                on_epoch(row)
            if stopped:
                break
    return state


def _windows_per_epoch(train_rows: np.ndarray, config: TrainConfig) -> int:
    """Windows one epoch draws: every train window, or ``windows_per_video`` of each
    video, capped by ``max_windows_per_epoch``."""
    epoch_size = len(train_rows)
    if config.windows_per_video is not None:
        counts = np.unique(train_rows[:, 0], return_counts=True)[1]
        epoch_size = int(np.minimum(counts, config.windows_per_video).sum())
    return min(epoch_size, config.max_windows_per_epoch or epoch_size)


def _progress(console: Console | None, show_progress: bool) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=not show_progress,
        transient=False,
    )


class _BudgetClock:
    """The time budget of one ``fit``: whether a step still leaves time for itself and a
    validation (estimated from the last validation, else at twice the train rate)."""

    def __init__(self, budget_s: float | None, val_windows: int) -> None:
        self.budget_s = budget_s
        self.val_windows = val_windows
        self.start_s = time.perf_counter()
        self.val_estimate_s: float | None = None
        self.rate_windows_s = 0.0  # measured training rate, carried across epochs

    def elapsed_s(self) -> float:
        return time.perf_counter() - self.start_s

    def allows(self, batch_windows: int, seen: int, epoch_start_s: float) -> bool:
        """False when the next step of ``batch_windows`` would run past the budget."""
        if self.budget_s is None or not (seen > 0 or self.rate_windows_s):
            return True
        elapsed = self.elapsed_s()
        if seen > 0:
            self.rate_windows_s = seen / max(time.perf_counter() - epoch_start_s, 1e-9)
        val_s = (
            self.val_estimate_s
            if self.val_estimate_s is not None
            else self.val_windows / (2 * self.rate_windows_s)
        )
        step_s = batch_windows / self.rate_windows_s
        return elapsed + step_s + val_s <= self.budget_s


def _train_epoch(
    task: Task,
    state: LoopState,
    rows: np.ndarray,
    epoch: int,
    config: TrainConfig,
    budget: _BudgetClock,
    console: Console,
    advanced: Callable[[int, float], None],
) -> tuple[float, int, bool]:
    """One epoch's steps: (summed loss, windows seen, stopped by the budget)."""
    generator = torch.Generator().manual_seed(config.seed * 1_000_003 + epoch)
    task.model.train()
    epoch_start = time.perf_counter()
    loss_sum, seen = 0.0, 0
    for batch_rows in batches(rows, config.batch_size):
        if not budget.allows(len(batch_rows), seen, epoch_start):
            return loss_sum, seen, True
        loss = task.train_batch(batch_rows, generator)
        if not math.isfinite(loss):
            _fall_back_to_fp32(task, state, epoch, f"loss {loss}", console)
            continue
        loss_sum += loss * len(batch_rows)
        seen += len(batch_rows)
        advanced(epoch, loss)
    return loss_sum, seen, False


def _validate(
    task: Task, state: LoopState, epoch: int, console: Console, budget: _BudgetClock
) -> dict[str, float]:
    """The validation figures after ``epoch`` (once more in fp32 if they are NaN)."""
    val_start = time.perf_counter()
    val = task.validate()
    if not math.isfinite(val["val_loss"]):
        _fall_back_to_fp32(task, state, epoch, "validation loss NaN", console)
        val = task.validate()
    if not math.isfinite(val["val_loss"]):
        raise ModelError(f"validation loss is {val['val_loss']} after epoch {epoch + 1}")
    budget.val_estimate_s = time.perf_counter() - val_start
    return val


def _record_epoch(
    state: LoopState,
    epoch: int,
    loss_sum: float,
    seen: int,
    train_s: float,
    val: dict[str, float],
    budget: _BudgetClock,
) -> dict[str, Any]:
    """Count the epoch into ``state`` (best epoch included) and return its metrics row."""
    state.epochs_done = epoch + 1
    state.windows_seen += seen
    state.train_s += train_s
    improved = val["val_loss"] < state.best_val_loss
    if improved:
        state.best_val_loss = val["val_loss"]
        state.best_epoch = epoch + 1
    row = {
        "epoch": epoch + 1,
        "train_loss": loss_sum / seen,
        **val,
        "train_windows": seen,
        "windows_per_s": seen / train_s,
        "epoch_s": train_s + (budget.val_estimate_s or 0.0),
        "elapsed_s": budget.elapsed_s(),
        "best": int(improved),
    }
    state.history.append({k: float(v) for k, v in row.items()})
    return row


def _stop_reason(state: LoopState, config: TrainConfig, stopped: bool) -> bool:
    """Set ``state.stopped_by`` and return whether training stops after this epoch."""
    patience_over = (
        config.patience_epochs is not None
        and state.epochs_done - state.best_epoch >= config.patience_epochs
    )
    if stopped:
        state.stopped_by = "time budget"
    elif state.epochs_done == config.epochs:
        state.stopped_by = "epochs"
    elif patience_over:
        state.stopped_by = "early stopping"
        stopped = True
    return stopped
