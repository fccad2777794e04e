"""CLI commands of models: ``train autoencoder|classifier|regressor``, ``evaluate``, ``predict``."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markdown import Markdown
from rich.table import Table

from visclab.cli_bounds import LATENT_DIM_MAX, SEED_MAX, THREADS_MAX
from visclab.formats.range_verdict import answer_markup
from visclab.processing.info import resolve_dataset

if TYPE_CHECKING:
    from visclab.models.prediction import Prediction
    from visclab.models.training import TrainConfig

train_app = typer.Typer(
    help="Train the autoencoder, then the classifier and/or regressor heads.",
    no_args_is_help=True,
)

_Run = Annotated[Path, typer.Argument(help="run folder made by `visclab train autoencoder`")]
_Epochs = Annotated[
    int | None, typer.Option("--epochs", min=1, help="epochs (paper: AE 300, regressor 200)")
]
_Batch = Annotated[
    int | None, typer.Option("--batch-size", min=1, help="windows per step (paper: 512)")
]


def _finite(value: float | None) -> float | None:
    """A range check lets infinity through (and NaN: every comparison with it is false)."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"{value} is not a finite number")
    return value


def _finite_positive(value: float | None) -> float | None:
    if value is not None and not value > 0:
        raise typer.BadParameter(f"{value} is not > 0")
    return _finite(value)


_Lr = Annotated[
    float | None,
    typer.Option("--lr", callback=_finite_positive, help="learning rate (default: the paper's)"),
]
_Wd = Annotated[
    float, typer.Option("--weight-decay", min=0.0, callback=_finite, help="Adam weight decay")
]
_Stride = Annotated[
    int, typer.Option("--window-stride", min=1, help="keep every n-th window start")
]
_MaxWin = Annotated[
    int | None,
    typer.Option("--max-windows", min=1, help="cap on windows per epoch (random each epoch)"),
]
_ValWin = Annotated[
    int | None,
    typer.Option("--val-windows", min=1, help="cap on validation windows (fixed, even subset)"),
]
_Budget = Annotated[
    float | None,
    typer.Option("--time-budget-s", min=1.0, help="stop at this many seconds, keeping the best"),
]
_Seed = Annotated[
    int,
    typer.Option("--seed", min=0, max=SEED_MAX, help="seed of init, shuffling and augmentation"),
]
_Device = Annotated[str, typer.Option("--device", help="auto (CUDA when present), cpu or cuda")]
_Amp = Annotated[
    bool,
    typer.Option(
        "--amp", help="bf16 mixed precision (CUDA; on CPUs with AVX512-BF16 ~1.5× faster)"
    ),
]
_Threads = Annotated[
    int | None,
    typer.Option("--threads", min=1, max=THREADS_MAX, help="CPU threads (default: all cores)"),
]
_EvaluateThreads = Annotated[
    int | None,
    typer.Option(
        "--threads",
        min=1,
        max=THREADS_MAX,
        help="CPU threads (default: the faster of 1 and all cores, timed first; "
        "OMP_NUM_THREADS when set)",
    ),
]
_Quiet = Annotated[bool, typer.Option("--quiet", help="no progress bar")]
_PerVideo = Annotated[
    int | None,
    typer.Option(
        "--windows-per-video",
        min=1,
        help="an epoch draws this many random windows of every train video",
    ),
]
_Patience = Annotated[
    int | None,
    typer.Option("--patience", min=1, help="stop after this many epochs without a better val"),
]


@dataclass(frozen=True)
class TrainOptions:
    """The training-loop flags ``train autoencoder`` and ``train regressor`` share; None
    keeps the trainer's default (``epochs``, ``batch_size``, ``lr``) or means no limit."""

    epochs: int | None
    batch_size: int | None
    lr: float | None
    weight_decay: float
    window_stride: int
    windows_per_video: int | None
    max_windows: int | None
    val_windows: int | None
    time_budget_s: float | None
    patience: int | None
    augment: bool
    seed: int
    device: str
    amp: bool
    threads: int | None

    def applied_to(self, defaults: TrainConfig) -> TrainConfig:
        """``defaults`` (the trainer's) with these flags applied."""
        return replace(
            defaults,
            epochs=self.epochs or defaults.epochs,
            batch_size=self.batch_size or defaults.batch_size,
            lr=self.lr if self.lr is not None else defaults.lr,
            weight_decay=self.weight_decay,
            window_stride=self.window_stride,
            max_windows_per_epoch=self.max_windows,
            val_max_windows=self.val_windows,
            time_budget_s=self.time_budget_s,
            seed=self.seed,
            device=self.device,
            amp=self.amp,
            num_threads=self.threads,
            augment=self.augment,
            windows_per_video=self.windows_per_video,
            patience_epochs=self.patience,
        )


def _train_options(flags: dict[str, Any]) -> TrainOptions:
    """The shared training flags of a command, taken from its parameters (``locals()``)."""
    return TrainOptions(**{f.name: flags[f.name] for f in fields(TrainOptions)})


def _resume_config(
    stored: dict | None, epochs: int | None, time_budget_s: float | None, threads: int | None
):  # type: ignore[no-untyped-def]
    """On --resume: the stored training config, with --epochs / --time-budget-s / --threads
    applied when given; None when nothing was stored (the trainer explains)."""
    # Lazy: `visclab --help` must not load torch.
    from visclab.models.training import TrainConfig

    if stored is None:
        return None
    config = TrainConfig.from_dict(stored)
    return replace(
        config,
        epochs=epochs or config.epochs,
        time_budget_s=time_budget_s,
        num_threads=threads or config.num_threads,
    )


@train_app.command("autoencoder")
def train_autoencoder_command(
    dataset: Annotated[str, typer.Argument(help="dataset folder, or a name under datasets/")],
    out: Annotated[Path, typer.Option("--out", help="run folder to create, e.g. runs/NAME")],
    epochs: _Epochs = None,
    batch_size: _Batch = None,
    lr: _Lr = None,
    weight_decay: _Wd = 1e-5,
    arch: Annotated[
        str, typer.Option("--arch", help="paper (default) or compact (1/3 of the MACs)")
    ] = "paper",
    latent_dim: Annotated[
        int | None,
        typer.Option("--latent-dim", min=1, max=LATENT_DIM_MAX, help="latent size L (paper: 512)"),
    ] = None,
    window_stride: _Stride = 1,
    windows_per_video: _PerVideo = None,
    max_windows: _MaxWin = None,
    val_windows: _ValWin = None,
    time_budget_s: _Budget = None,
    patience: _Patience = None,
    no_augment: Annotated[
        bool, typer.Option("--no-augment", help="no translation/rotation")
    ] = False,
    fold: Annotated[
        int | None,
        typer.Option("--fold", min=0, help="validate on fold K (dataset with folds)"),
    ] = None,
    seed: _Seed = 0,
    device: _Device = "auto",
    amp: _Amp = False,
    threads: _Threads = None,
    resume: Annotated[bool, typer.Option("--resume", help="continue an interrupted run")] = False,
    force: Annotated[bool, typer.Option("--force", help="replace an existing run folder")] = False,
    quiet: _Quiet = False,
) -> None:
    """Pretrain the 3D convolutional autoencoder (MSE, Adam, augmentation; the epoch best on
    the validation videos is kept)."""
    # Lazy: `visclab --help` must not load torch.
    from visclab.models.architecture import named_architecture
    from visclab.models.autoencoder_training import train_autoencoder
    from visclab.models.run import Run
    from visclab.models.training import TrainConfig

    config = _train_options({**locals(), "augment": not no_augment}).applied_to(TrainConfig())
    config = replace(config, fold=fold)
    console = Console()
    run_path = train_autoencoder(
        resolve_dataset(dataset),
        out,
        config
        if not resume
        else _resume_config(
            Run.open(out).record.autoencoder.training.model_dump(), epochs, time_budget_s, threads
        ),
        arch=replace(
            named_architecture(arch), latent_dim=latent_dim or named_architecture(arch).latent_dim
        ),
        resume=resume,
        force=force,
        console=console,
        show_progress=not quiet,
    )
    record = Run.open(run_path).record.autoencoder
    best = "none" if record.best_val_mse is None else f"{record.best_val_mse:.5f}"
    console.print(
        f"[bold green]autoencoder[/] {run_path}: best validation MSE {best} at "
        f"epoch {record.best_epoch}/{record.epochs_done} "
        f"({record.windows_seen} windows in {record.train_s or 0:.0f} s, stopped by "
        f"{record.stopped_by})",
        highlight=False,
    )


@train_app.command("classifier")
def train_classifier_command(
    run: _Run,
    window_stride: _Stride = 1,
    c: Annotated[
        float | None,
        typer.Option(
            "--c", min=1e-9, help="inverse L2 strength (default: chosen on the validation videos)"
        ),
    ] = None,
    device: _Device = "auto",
    threads: _Threads = None,
) -> None:
    """Fit multinomial logistic regression on the latents; window and video accuracy."""

    # Lazy: `visclab --help` must not load safetensors or scipy etc.
    from visclab.models.window_heads import train_classifier

    metrics = train_classifier(
        run, window_stride=window_stride, c=c, device=device, num_threads=threads
    )
    table = Table(
        "split", "windows", "window acc.", "videos", "video acc. (vote)", title=f"classifier {run}"
    )
    for split, values in metrics.items():
        table.add_row(
            split,
            str(values["windows"]),
            f"{values['window_accuracy']:.1%}",
            str(values["videos"]),
            f"{values['video_accuracy']:.1%}",
        )
    Console().print(table)


@train_app.command("clip-head")
def train_clip_head_command(run: _Run, device: _Device = "auto", threads: _Threads = None) -> None:
    """Fit the clip head: one prediction per video from its window latents' mean and std
    (classification or log10-cP regression, chosen by the run's classes)."""

    # Lazy: `visclab --help` must not load safetensors or scipy etc.
    from visclab.models.clip_head import choice_text
    from visclab.models.clip_head_training import train_clip_head
    from visclab.models.run import Run

    metrics = train_clip_head(run, device=device, num_threads=threads)
    classification = all("video_accuracy" in values for values in metrics.values())
    table = Table(
        "videos",
        "count",
        "video acc." if classification else "mean |log10 error|",
        title=f"clip head {run}",
    )
    for split, values in metrics.items():
        figure = (
            f"{values['video_accuracy']:.1%}"
            if classification
            else f"{values['mean_abs_log10_error']:.3f}"
        )
        table.add_row(split, str(values["videos"]), figure)
    console = Console()
    console.print(table)
    console.print(f"chosen: {choice_text(Run.open(run).record.clip_head)}", highlight=False)


@train_app.command("regressor")
def train_regressor_command(
    run: _Run,
    scheme: Annotated[
        str, typer.Option("--scheme", help="frozen | unfrozen | unpretrained")
    ] = "unfrozen",
    log_target: Annotated[
        bool, typer.Option("--log-target", help="regress log10 cP instead of cP")
    ] = False,
    epochs: _Epochs = None,
    batch_size: _Batch = None,
    lr: _Lr = None,
    weight_decay: _Wd = 1e-5,
    window_stride: _Stride = 1,
    windows_per_video: _PerVideo = None,
    max_windows: _MaxWin = None,
    val_windows: _ValWin = None,
    time_budget_s: _Budget = None,
    patience: _Patience = None,
    augment: Annotated[
        bool, typer.Option("--augment", help="translation/rotation augmentation")
    ] = False,
    seed: _Seed = 0,
    device: _Device = "auto",
    amp: _Amp = False,
    threads: _Threads = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="continue this scheme's interrupted training")
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="train this scheme again from scratch")
    ] = False,
    quiet: _Quiet = False,
) -> None:
    """Train the fully connected viscosity head (the paper's three schemes)."""
    # Lazy: `visclab --help` must not load safetensors or scipy etc.
    from visclab.models.run import Run
    from visclab.models.window_heads import PAPER_REGRESSOR, train_regressor

    config = _train_options(locals()).applied_to(PAPER_REGRESSOR)
    if resume:
        previous = Run.open(run).record.regressors.get(scheme)  # type: ignore[call-overload]
        stored = None if previous is None else previous.training.model_dump()
        config = _resume_config(stored, epochs, time_budget_s, threads)
    console = Console()
    record = train_regressor(
        run,
        scheme,
        config,
        target="log_cp" if log_target else "cp",
        resume=resume,
        force=force,
        console=console,
        show_progress=not quiet,
    )
    console.print(
        f"[bold green]regressor ({scheme})[/] {run}: best validation MAE "
        f"{record.best_val_mae_cp:.3f} cP at epoch {record.best_epoch}/"
        f"{record.epochs_done} (stopped by {record.stopped_by})",
        highlight=False,
    )


def evaluate_command(
    run: _Run,
    window_stride: _Stride = 1,
    device: _Device = "auto",
    threads: _EvaluateThreads = None,
) -> None:
    """Write report.md and plots/*.png for a run (test split)."""
    # Lazy: `visclab --help` must not load PIL or matplotlib etc.
    from visclab.models.evaluation import evaluate

    report = evaluate(run, window_stride=window_stride, device=device, num_threads=threads)
    Console().print(
        f"[bold green]wrote[/] {report} and {report.parent / 'plots'}/", highlight=False
    )


def compare_command(
    runs: Annotated[list[Path], typer.Argument(help="evaluated run folders, e.g. runs/cls-fold*")],
    out: Annotated[
        Path | None, typer.Option("--out", help="also write the table to this .md file")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead")] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace an existing --out file")
    ] = False,
) -> None:
    """Evaluated runs side by side with mean ± std (e.g. one run per fold)."""

    # Lazy: `visclab --help` must not load safetensors or scipy etc.
    from visclab.models.comparison import (
        check_markdown_path,
        compare_runs,
        comparison_markdown,
        write_markdown,
    )

    if out is not None:
        check_markdown_path(out, overwrite=overwrite)  # before any work
    comparison = compare_runs(runs)
    text = comparison_markdown(comparison)
    if out is not None:
        write_markdown(out, text)
    if as_json:
        print(json.dumps(comparison.to_dict(), indent=2))
    else:
        Console().print(Markdown(text))


def predict_command(
    run: _Run,
    sources: Annotated[
        list[str],
        typer.Argument(help="episode logs (.mcap), mask videos (.avi), folders or URLs (s3://…)"),
    ],
    scheme: Annotated[
        str | None, typer.Option("--scheme", help="regressor to use (default: best)")
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="print JSON (with per-window series)")
    ] = False,
    device: _Device = "auto",
    out: Annotated[
        Path | None,
        typer.Option("--out", help="write one row per input to this .csv or .parquet table"),
    ] = None,
    engine: Annotated[str, typer.Option("--engine", help="'local' pool or 'ray'")] = "local",
    ray_address: Annotated[
        str | None, typer.Option("--ray-address", help="Ray cluster: 'auto', 'ray://host:port'")
    ] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="parallel processes")] = 1,
    force: Annotated[bool, typer.Option("--force", help="replace an existing --out table")] = False,
) -> None:
    """Fluid class and/or viscosity: for one video with the per-window series, or one row
    per input for many (folders, URLs, ``--out``)."""

    # Lazy: `visclab --help` must not load cv2 or safetensors etc.
    from visclab.models.prediction import predict
    from visclab.models.run import check_scheme

    if scheme is not None:
        check_scheme(scheme)  # before any work
    [source] = sources if len(sources) == 1 else [None]
    if out is not None or source is None or Path(source).is_dir() or "://" in source:
        # Lazy: `visclab --help` must not load cv2 or safetensors etc.
        from visclab.models.batch_commands import predict_batch

        predict_batch(
            run,
            sources,
            out=out,
            engine=engine,
            ray_address=ray_address,
            workers=workers,
            scheme=scheme,
            device=device,
            as_json=as_json,
            force=force,
        )
        return
    prediction = predict(run, source, scheme=scheme, device=device)
    if as_json:
        typer.echo(json.dumps(prediction.to_dict(), indent=2))
        return

    console = Console()
    _print_answers(console, prediction)
    console.print(_window_table(prediction))


def _print_answers(console: Console, prediction: Prediction) -> None:
    """One video's answers, each with its training-range verdict."""
    window_range, clip_range = prediction.window_range, prediction.clip_head_range
    if prediction.fluid_class is not None:
        console.print(
            f"fluid class: {answer_markup(prediction.fluid_class, window_range)} "
            f"({prediction.class_vote_share:.0%} of {len(prediction.window_starts)} "
            "windows)",
            highlight=False,
        )
    if prediction.viscosity_cp is not None:
        console.print(
            "viscosity: "
            + answer_markup(
                f"{prediction.viscosity_cp:.3f} ± {prediction.viscosity_std_cp:.3f} cP",
                window_range,
            )
            + f" (mean ± std of windows, {prediction.scheme} regressor)",
            highlight=False,
        )
    if window_range is not None:
        console.print(f"windows: {window_range.text()}", highlight=False)
    if prediction.clip_head_fluid_class is not None:
        console.print(
            f"clip head: {answer_markup(prediction.clip_head_fluid_class, clip_range)} (one "
            "call for the video)",
            highlight=False,
        )
    if prediction.clip_head_viscosity_cp is not None:
        value = f"{prediction.clip_head_viscosity_cp:.3f} cP"
        console.print(
            f"clip head: {answer_markup(value, clip_range)} (one value for the video)",
            highlight=False,
        )
    if clip_range is not None:
        console.print(f"clip head: {clip_range.text()}", highlight=False)
    if prediction.clip_head_skipped is not None:
        console.print(f"clip head: no call ({prediction.clip_head_skipped})", highlight=False)


def _window_table(prediction: Prediction) -> Table:
    """The per-window series: frames, class and its probability, cP."""
    table = Table(
        "window",
        "frames",
        *(["class", "p"] if prediction.classes else []),
        *(["cP"] if prediction.window_viscosity_cp is not None else []),
    )
    classes = prediction.window_classes
    for i, start in enumerate(prediction.window_starts):
        cells = [str(i), f"{start}–{start + prediction.window - 1}"]
        if classes is not None and prediction.window_class_probs is not None:
            cells += [classes[i], f"{prediction.window_class_probs[i].max():.2f}"]
        if prediction.window_viscosity_cp is not None:
            cells.append(f"{prediction.window_viscosity_cp[i]:.3f}")
        table.add_row(*cells)
    return table


def register(app: typer.Typer) -> None:
    """Add this subpackage's commands to ``app``."""
    app.add_typer(train_app, name="train")
    app.command("evaluate")(evaluate_command)
    app.command("compare")(compare_command)
    app.command("predict")(predict_command)
