"""CLI commands of export: ``visclab export lerobot SESSION… --out DIR``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape

export_app = typer.Typer(
    name="export",
    help="Export sessions to formats other tools read.",
    no_args_is_help=True,
)


@export_app.command("lerobot")
def lerobot(
    sessions: Annotated[list[Path], typer.Argument(help="Session folders (sessions/<id>).")],
    out: Annotated[Path, typer.Option("--out", help="Dataset folder to create (new or empty).")],
    include_failed: Annotated[
        bool,
        typer.Option(
            "--include-failed", help="Also export failed episodes and episodes that failed QA."
        ),
    ] = False,
) -> None:
    """Write the sessions' episodes as one LeRobotDataset v3.0."""

    # Lazy: `visclab --help` must not load av or cv2 etc.
    from visclab.export.lerobot import export_lerobot

    console = Console(stderr=True)
    result = export_lerobot(
        sessions,
        out,
        include_failed=include_failed,
        progress=lambda text: console.print(f"exporting {escape(text)}", highlight=False),
    )
    for left in result.left_out:
        console.print(f"left out {escape(left.episode)}: {escape(left.reason)}", highlight=False)
    typer.echo(
        f"wrote {result.out}: {len(result.episodes)} episodes, {result.frames} frames "
        f"(LeRobotDataset v3.0){f', {len(result.left_out)} left out' if result.left_out else ''}"
    )


def register(app: typer.Typer) -> None:
    app.add_typer(export_app, name="export")
