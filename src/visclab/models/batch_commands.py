"""The batch form of ``visclab predict``: many inputs → one table (or the console)."""

from __future__ import annotations

import json
from pathlib import Path, PurePosixPath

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


SOURCE_WIDTH = 20


def _rows_table(rows: list[PredictionRow]) -> Table:
    """One row per input; a column only where some input has a value in it (no cP for a
    classifier, no clip head where none answered), so that 80 columns hold the table (the
    windows per input are in ``--out``'s table)."""
    columns = ["source", "class (share)", "cP", "in range"]
    columns += ["clip head class", "clip head cP", "clip head in range"]
    labels, folder = _source_labels([row.source for row in rows])
    cells = [_row_cells(row, label) for row, label in zip(rows, labels, strict=True)]
    shown = [i for i in range(len(columns)) if i == 0 or any(line[i] for line in cells)]
    table = Table(
        *(columns[i] for i in shown), caption=None if folder is None else f"in {escape(folder)}"
    )
    for column in table.columns:
        column.overflow = "fold"  # wrapped whole, never cut to "…"
    # A name up to SOURCE_WIDTH characters on one line (a fixed width: Rich's min_width
    # pushes the table past the console instead of narrowing the other columns)
    table.columns[0].width = max(min(max(map(len, labels), default=0), SOURCE_WIDTH), 6)
    for line in cells:
        table.add_row(*(line[i] for i in shown))
    return table


def _row_cells(row: PredictionRow, label: str) -> list[str]:
    """The console cells of one input, in :func:`_rows_table`'s column order."""
    cp = "" if row.viscosity_cp is None else f"{row.viscosity_cp:.3f}"
    clip_cp = "" if row.clip_head_viscosity_cp is None else f"{row.clip_head_viscosity_cp:.3f}"
    clip_range = (row.clip_head_in_range, row.clip_head_ood_distance, row.clip_head_ood_threshold)
    share = "" if row.class_vote_share is None else f" {row.class_vote_share:.0%}"
    fluid_class = answer_cell(row.fluid_class or "", row.in_range)
    return [
        escape(label),
        escape(fluid_class + share if fluid_class else ("error" if row.error else "")),
        answer_cell(cp, row.in_range),
        escape(_range_cell(row.in_range, row.ood_distance, row.ood_threshold)),
        escape(answer_cell(row.clip_head_fluid_class or "", row.clip_head_in_range)),
        answer_cell(clip_cp, row.clip_head_in_range),
        escape(_range_cell(*clip_range)),
    ]


def _source_labels(sources: list[str]) -> tuple[list[str], str | None]:
    """What the table shows of each input: its file name where all share one folder (and
    the names differ), then that folder for the caption; else the sources as given (URLs
    such as ``s3://`` ones always: a path would fold their ``//``)."""
    if any("://" in source for source in sources):
        return list(sources), None
    paths = [PurePosixPath(source) for source in sources]
    folders = {str(path.parent) for path in paths}
    names = [path.name for path in paths]
    if len(folders) == 1 and len(set(names)) == len(names) and all(names):
        return names, folders.pop()
    return list(sources), None


def _range_cell(in_range: str | None, distance: float | None, threshold: float | None) -> str:
    """A verdict as the console table shows it: ``no (7.3 > 2.1)``."""
    if in_range is None:
        return ""
    if distance is None or threshold is None:
        return in_range
    sign = "≤" if in_range == "yes" else ">"
    return f"{in_range} ({distance:.3g} {sign} {threshold:.3g})"
