"""The batch form of ``visclab predict``: many inputs → one table (or the console)."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def predict_batch(
    run: Path,
    inputs: list[str],
    *,
    out: Path | None,
    engine: str,
    ray_address: str | None,
    workers: int,
    scheme: str | None,
    device: str,
    as_json: bool,
    force: bool = False,
) -> None:
    """Predict every input (files, folders, URLs) on ``engine``; one row per input."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from visclab.models.batch import (
        INPUT_PATTERNS,
        check_table_path,
        predict_many,
        write_table,
    )
    from visclab.models.errors import ModelError
    from visclab.models.run import CLASSIFIER_FILE, Run
    from visclab.processing.commands import run_with_progress
    from visclab.processing.engines import make_engine
    from visclab.processing.errors import ProcessingError
    from visclab.processing.runner import find_inputs

    if out is not None:
        check_table_path(out, force)  # before any work
    opened = Run.open(run)
    classes = opened.classes if opened.has(CLASSIFIER_FILE) else []
    try:
        sources = find_inputs(inputs, INPUT_PATTERNS, "episode logs or mask videos")
        with make_engine(engine, workers, ray_address) as runner:
            rows = run_with_progress(
                len(sources),
                "predicting",
                lambda advance: predict_many(
                    run, sources, runner, scheme=scheme, device=device, on_progress=advance
                ),
            )
    except ProcessingError as error:
        raise ModelError(str(error)) from None
    if out is not None:
        write_table(rows, classes, out)
    failed = sum(row.error is not None for row in rows)
    if as_json:
        typer.echo(json.dumps([row.model_dump() for row in rows], indent=2))
    else:
        clip_classes = any(row.clip_head_fluid_class is not None for row in rows)
        clip_cp = any(row.clip_head_viscosity_cp is not None for row in rows)
        columns = ["source", "class", "share", "cP", "windows"]
        columns += ["clip head class"] * clip_classes + ["clip head cP"] * clip_cp
        table = Table(*columns)
        for row in rows:
            cells = [
                escape(row.source),
                escape(row.fluid_class or ("error" if row.error else "")),
                "" if row.class_vote_share is None else f"{row.class_vote_share:.0%}",
                "" if row.viscosity_cp is None else f"{row.viscosity_cp:.3f}",
                "" if row.windows is None else str(row.windows),
            ]
            if clip_classes:
                cells.append(escape(row.clip_head_fluid_class or ""))
            if clip_cp:
                cp = row.clip_head_viscosity_cp
                cells.append("" if cp is None else f"{cp:.3f}")
            table.add_row(*cells)
        console = Console()
        console.print(table)
        for row in rows:
            if row.error is not None:
                console.print(f"failed {row.source}: {row.error}", style="yellow", markup=False)
        if out is not None:
            console.print(f"wrote {len(rows)} rows to {out}", markup=False, highlight=False)
    if failed == len(rows):
        raise ModelError(f"none of the {len(rows)} inputs could be predicted: {rows[0].error}")
