"""CLI commands of processing: build-dataset, import-masks, dataset info / split."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from visclab.cli_bounds import SEED_MAX
from visclab.formats.build_config import load_config, parse_config
from visclab.formats.dataset_manifest import load_build_record
from visclab.processing.engines import make_engine
from visclab.processing.info import dataset_info, resolve_dataset
from visclab.processing.options import BuildOptions
from visclab.processing.runner import expand_inputs
from visclab.processing.splits import DEFAULT_VAL_FRACTION, check_fractions
from visclab.processing.store import SPLITS, DatasetStore, check_can_write, resplit

if TYPE_CHECKING:
    from collections.abc import Callable

    from rich.console import Console

    from visclab.formats.build_config import ProcessingConfig
    from visclab.processing.engines import Engine
    from visclab.processing.runner import ProgressCallback
    from visclab.processing.store import DatasetStore

T = TypeVar("T")
_Out = Annotated[Path, typer.Option("--out", help="dataset folder to create, e.g. datasets/NAME")]
_Config = Annotated[
    Path | None, typer.Option("--config", help="processing config (YAML/JSON), see docs")
]
_Workers = Annotated[int, typer.Option("--workers", min=1, help="parallel processes")]
_Strict = Annotated[bool, typer.Option("--strict", help="stop at the first bad input")]
_TestFraction = Annotated[
    float, typer.Option("--test-fraction", min=0.0, max=0.95, help="share of videos held out")
]
_ValFraction = Annotated[
    float,
    typer.Option(
        "--val-fraction",
        min=0.0,
        max=0.95,
        help="share of videos for validation (best epoch, early stopping), drawn after the test",
    ),
]
_Seed = Annotated[
    int, typer.Option("--seed", min=0, max=SEED_MAX, help="seed of the video-level split")
]
_Folds = Annotated[int | None, typer.Option("--folds", min=2, help="also assign K folds")]
_Force = Annotated[bool, typer.Option("--force", help="replace an existing dataset")]
_Engine = Annotated[
    str, typer.Option("--engine", help="where inputs are processed: 'local' pool or 'ray'")
]
_RayAddress = Annotated[
    str | None,
    typer.Option(
        "--ray-address", help="Ray cluster: 'auto', 'ray://host:port' (default: start one here)"
    ),
]


def _build_with_progress(
    inputs: list[str],
    patterns: tuple[str, ...],
    config: Path | None,
    label: str,
    console: Console,
    engine: Engine,
    options: BuildOptions,
    build: Callable[[ProcessingConfig, BuildOptions], DatasetStore],
) -> DatasetStore:
    """Load ``config``, run ``build`` (given it and ``options`` with a progress callback
    and ``engine``, closed at the end) under a rich progress bar over the ``inputs``
    matching ``patterns``, then print the summary."""

    with engine:
        cfg = load_config(config)
        total = len(expand_inputs(inputs, patterns))
        store = run_with_progress(
            total,
            label,
            lambda advance: build(cfg, replace(options, on_progress=advance, engine=engine)),
        )
    _summary(store, console)
    return store


def run_with_progress(total: int, label: str, build: Callable[[ProgressCallback], T]) -> T:
    """Run ``build`` (given a progress callback) under a rich progress bar; a skip reason
    given to the callback is printed above the bar."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        transient=False,
    ) as progress:
        task = progress.add_task(label, total=total)

        def advance(source: str, reason: str | None) -> None:
            if reason is not None:
                progress.console.print(
                    f"[yellow]skipped[/] {escape(source)}: {escape(reason)}", highlight=False
                )
            progress.advance(task)

        return build(advance)


def _summary(store: DatasetStore, console: Console) -> None:
    info = dataset_info(store)
    console.print(
        f"[bold green]wrote[/] {escape(str(store.path))}: {info['videos']} videos "
        f"({info['train_videos']} train / {info['val_videos']} val / {info['test_videos']} test), "
        f"{info['windows']} windows "
        f"of {tuple(info['window_shape'])}, {info['bytes'] / 1e6:.2f} MB, "
        f"{len(info['skipped'])} skipped, scale {store.config.pixels_per_cm} px/cm at "
        f"{store.config.scale_reference_width_px} px width",
        highlight=False,
    )
    for video in info["per_video"]:
        for warning in video["warnings"]:
            console.print(
                f"warning {video['id']}: {warning}", style="yellow", markup=False, highlight=False
            )


def with_qa_mode(config: ProcessingConfig, qa: str | None) -> ProcessingConfig:
    """The config with ``--qa`` applied (validated as the config field is)."""
    if qa is None:
        return config

    return parse_config({**config.model_dump(), "qa": qa}, source="--qa")


def build_dataset_command(
    inputs: Annotated[
        list[str],
        typer.Argument(help="episode logs (.mcap), session folders, or URLs (s3://…, globs)"),
    ],
    out: _Out,
    config: _Config = None,
    workers: _Workers = 1,
    strict: _Strict = False,
    test_fraction: _TestFraction = 0.2,
    val_fraction: _ValFraction = DEFAULT_VAL_FRACTION,
    seed: _Seed = 0,
    folds: _Folds = None,
    force: _Force = False,
    reuse: Annotated[
        Path | None,
        typer.Option("--reuse", help="take unchanged logs from this earlier dataset (same config)"),
    ] = None,
    qa: Annotated[
        str | None,
        typer.Option("--qa", help="strict (default): leave out QA failures; warn: keep; off"),
    ] = None,
    engine: _Engine = "local",
    ray_address: _RayAddress = None,
    camera: Annotated[
        str | None,
        typer.Option(
            "--camera",
            help="the camera whose frames the model reads, by its name in the protocol's "
            "cameras: (default: each log's primary, its first camera; `visclab info` lists "
            "a log's cameras)",
        ),
    ] = None,
) -> None:
    """Turn episode logs into a segmented, windowed dataset."""
    # Lazy: `visclab --help` must not load cv2 or mcap etc.
    from visclab.processing.build import LOG_PATTERNS, build_dataset

    check_can_write(out, force)  # before any log is read: a read-only --out fails now
    check_fractions(test_fraction, val_fraction)
    console = Console()
    store = _build_with_progress(
        inputs,
        LOG_PATTERNS,
        config,
        "processing logs",
        console,
        make_engine(engine, workers, ray_address),
        BuildOptions(
            workers=workers,
            strict=strict,
            test_fraction=test_fraction,
            val_fraction=val_fraction,
            seed=seed,
            folds=folds,
            force=force,
        ),
        lambda cfg, options: build_dataset(
            inputs, out, with_qa_mode(cfg, qa), reuse=reuse, options=options, camera=camera
        ),
    )
    if reuse is not None:
        count = len(load_build_record(store.path).reused_videos)
        console.print(f"{count} videos taken unchanged from {reuse}", highlight=False, markup=False)


def import_masks_command(
    inputs: Annotated[
        list[str], typer.Argument(help="mask videos, folders of *_Masks.avi, or URLs")
    ],
    out: _Out,
    labels: Annotated[
        str, typer.Option("--labels", help="'paper' or a YAML/JSON sample → label file")
    ] = "paper",
    config: _Config = None,
    workers: _Workers = 1,
    strict: _Strict = False,
    test_fraction: _TestFraction = 0.2,
    val_fraction: _ValFraction = DEFAULT_VAL_FRACTION,
    seed: _Seed = 0,
    folds: _Folds = None,
    force: _Force = False,
    engine: _Engine = "local",
    ray_address: _RayAddress = None,
) -> None:
    """Build a dataset from the paper authors' mask videos."""
    # Lazy: `visclab --help` must not load cv2.
    from visclab.processing.mask_videos import MASK_PATTERNS, import_masks

    check_can_write(out, force)
    check_fractions(test_fraction, val_fraction)
    _build_with_progress(
        inputs,
        MASK_PATTERNS,
        config,
        "importing mask videos",
        Console(),
        make_engine(engine, workers, ray_address),
        BuildOptions(
            workers=workers,
            strict=strict,
            test_fraction=test_fraction,
            val_fraction=val_fraction,
            seed=seed,
            folds=folds,
            force=force,
        ),
        lambda cfg, options: import_masks(inputs, out, labels, cfg, options=options),
    )


def _config_line(config: dict) -> str:
    segmenter = config["segmenter"]
    if config.get("model_path"):
        segmenter += f" ({config['model_path']})"
    return (
        f"config: D={config['frames']} (+{config['offset_frames']} offset), d={config['window']}, "
        f"{config['height']}x{config['width']}, segmenter {segmenter}, crop "
        f"{config['crop_width_cm']} cm wide at {config['pixels_per_cm']} px/cm "
        f"({config['scale_reference_width_px']} px images)"
    )


def _frames_line(info: dict) -> str:
    if info["frames_verified"]:
        return f"frames: every video's sha256 checked ({info['videos']} match)"
    return "frames: not verified (--verify re-hashes them)"


dataset_app = typer.Typer(help="Inspect and re-split datasets.", no_args_is_help=True)


@dataset_app.command("info")
def info_command(
    name: Annotated[str, typer.Argument(help="dataset folder, or a name under datasets/")],
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
    verify: Annotated[
        bool,
        typer.Option("--verify", help="re-hash every video's stored frames against the manifest"),
    ] = False,
) -> None:
    """Videos, windows, shapes, bytes, config, per label and per video."""

    info = dataset_info(DatasetStore.open(resolve_dataset(name), verify=verify))
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    console = Console()
    console.print(
        f"[bold]{escape(info['name'])}[/] ({info['kind']}) {escape(info['path'])}\n"
        f"{info['videos']} videos ({info['train_videos']} train / {info['val_videos']} val / "
        f"{info['test_videos']} test), "
        f"{info['windows']} windows of {tuple(info['window_shape'])}, "
        f"{info['bytes']:,} bytes, config {info['config_hash']}, visclab "
        f"{info['software_version']}\nsplit: {escape(str(info['split']))}\n"
        f"{escape(_config_line(info['config']))}\n{_frames_line(info)}",
        highlight=False,
    )
    table = Table("label", "videos", "train", "val", "test", "windows", "cP")
    for row in info["per_label"]:
        low, high = row["viscosity_cp"]
        table.add_row(
            Text(row["label"]),
            str(row["videos"]),
            str(row["train_videos"]),
            str(row["val_videos"]),
            str(row["test_videos"]),
            str(row["windows"]),
            f"{low:g}" if low == high else f"{low:g}–{high:g}",
        )
    console.print(table)
    videos = Table("id", "label", "windows", "split", "fold", "fluid kept")
    for video in info["per_video"]:
        kept = video["fluid_kept_fraction"]
        videos.add_row(
            Text(video["id"]),
            Text(video["label"]),
            str(video["windows"]),
            video["split"],
            "" if video["fold"] is None else str(video["fold"]),
            "" if kept is None else f"{kept:.1%}",
        )
    console.print(videos)
    if info["qa_removed"]:
        console.print(
            "left out by QA: "
            + ", ".join(f"{check} {n}" for check, n in info["qa_removed"].items()),
            highlight=False,
            markup=False,
        )
    for skipped in info["skipped"]:
        console.print(
            f"skipped {skipped['source']}: {skipped['reason']}",
            style="yellow",
            markup=False,
            highlight=False,
        )


@dataset_app.command("split")
def split_command(
    name: Annotated[str, typer.Argument(help="dataset folder, or a name under datasets/")],
    test_fraction: _TestFraction = 0.2,
    val_fraction: _ValFraction = DEFAULT_VAL_FRACTION,
    seed: _Seed = 0,
    folds: _Folds = None,
) -> None:
    """Re-split a dataset by video (no rebuild: only the manifest changes)."""

    store = resplit(
        resolve_dataset(name),
        test_fraction=test_fraction,
        val_fraction=val_fraction,
        seed=seed,
        folds=folds,
    )
    counts = " / ".join(f"{len(store.indices(split))} {split}" for split in SPLITS)
    Console().print(
        f"{store.path}: {counts} videos"
        + (f", {folds} folds (fold k tests; validation drawn from the others)" if folds else ""),
        highlight=False,
        markup=False,
    )


def register(app: typer.Typer) -> None:
    """Add this subpackage's commands to ``app``."""
    app.command("build-dataset")(build_dataset_command)
    app.command("import-masks")(import_masks_command)
    app.add_typer(dataset_app, name="dataset")
