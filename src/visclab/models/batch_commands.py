"""The batch form of ``visclab predict``: many inputs → one table (or the console)."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from visclab.formats.range_verdict import OUT_OF_RANGE_NOTE, answer_cell
from visclab.masks.errors import MaskError
from visclab.models.batch import (
    INPUT_PATTERNS,
    PredictionRow,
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
    except (ProcessingError, MaskError) as error:
        raise ModelError(str(error)) from None
    if out is not None:
        write_table(rows, classes, out)
    failed = sum(row.error is not None for row in rows)
    if as_json:
        typer.echo(json.dumps([row.model_dump() for row in rows], indent=2))
    else:
        console = Console()
        console.print(_rows_table(rows))
        verdicts = {row.in_range for row in rows} | {row.clip_head_in_range for row in rows}
        if verdicts - {None, "yes"}:
            console.print(OUT_OF_RANGE_NOTE, markup=False, highlight=False)
        for row in rows:
            if row.error is not None:
                console.print(f"failed {row.source}: {row.error}", style="yellow", markup=False)
        if out is not None:
            console.print(f"wrote {len(rows)} rows to {out}", markup=False, highlight=False)
    if failed == len(rows):
        raise ModelError(f"none of the {len(rows)} inputs could be predicted: {rows[0].error}")


def _rows_table(rows: list[PredictionRow]) -> Table:
    """One row per input; the clip head's columns only where it answered."""
    clip_classes = any(row.clip_head_fluid_class is not None for row in rows)
    clip_cp = any(row.clip_head_viscosity_cp is not None for row in rows)
    clip_range = any(row.clip_head_in_range is not None for row in rows)
    columns = ["source", "class", "share", "cP", "windows", "in range"]
    columns += ["clip head class"] * clip_classes + ["clip head cP"] * clip_cp
    columns += ["clip head in range"] * clip_range
    table = Table(*columns)
    for row in rows:
        cp = "" if row.viscosity_cp is None else f"{row.viscosity_cp:.3f}"
        cells = [
            escape(row.source),
            escape(
                answer_cell(row.fluid_class or "", row.in_range) or ("error" if row.error else "")
            ),
            "" if row.class_vote_share is None else f"{row.class_vote_share:.0%}",
            answer_cell(cp, row.in_range),
            "" if row.windows is None else str(row.windows),
            escape(_range_cell(row.in_range, row.ood_distance, row.ood_threshold)),
        ]
        if clip_classes:
            name = row.clip_head_fluid_class or ""
            cells.append(escape(answer_cell(name, row.clip_head_in_range)))
        if clip_cp:
            value = row.clip_head_viscosity_cp
            text = "" if value is None else f"{value:.3f}"
            cells.append(answer_cell(text, row.clip_head_in_range))
        if clip_range:
            cells.append(
                escape(
                    _range_cell(
                        row.clip_head_in_range,
                        row.clip_head_ood_distance,
                        row.clip_head_ood_threshold,
                    )
                )
            )
        table.add_row(*cells)
    return table


def _range_cell(in_range: str | None, distance: float | None, threshold: float | None) -> str:
    """A verdict as the console table shows it: ``no (7.3 > 2.1)``."""
    if in_range is None:
        return ""
    if distance is None or threshold is None:
        return in_range
    sign = "≤" if in_range == "yes" else ">"
    return f"{in_range} ({distance:.3g} {sign} {threshold:.3g})"
