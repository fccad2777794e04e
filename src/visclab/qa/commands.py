"""``visclab qa LOG|SESSION… [--json] [--limits FILE]``: recompute the QA of episode logs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from visclab.qa.errors import QaError


def qa(
    logs: Annotated[list[Path], typer.Argument(help="Episode logs (.mcap) or session folders.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON list of reports.")] = False,
    limits: Annotated[
        Path | None,
        typer.Option("--limits", help="YAML of QA limits overriding each log's protocol qa:."),
    ] = None,
) -> None:
    """Check episodes against their protocol: motion, grasp, camera, timing, outliers.

    Exit code 0 when no episode fails, 1 when one fails or cannot be checked.
    """

    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.episode_log.inputs import episode_logs

    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.qa.limits_file import load_limits
    from visclab.qa.run import check_logs

    paths = episode_logs(logs)
    if not paths:
        raise QaError("no episode logs (*.mcap) found in " + ", ".join(map(str, logs)))
    override = load_limits(limits) if limits is not None else None
    results = check_logs(paths, override)
    failed = any(not hasattr(r, "verdict") or r.verdict == "fail" for r in results)
    if as_json:
        typer.echo(
            json.dumps(
                [
                    {"source": str(p), "error": str(r)}
                    if isinstance(r, QaError)
                    else {**r.model_dump(mode="json"), "verdict": r.verdict}
                    for p, r in zip(paths, results, strict=True)
                ],
                indent=2,
            )
        )
        if failed:
            raise typer.Exit(1)
        return
    console = Console()
    for path, result in zip(paths, results, strict=True):
        if isinstance(result, QaError):
            console.print(f"[red]{escape(str(path))}: {escape(str(result))}[/red]")
            continue
        table = Table(title=f"{escape(str(path))}: {result.short()}", title_justify="left")
        for column in ("check", "value", "limit", "verdict", "detail"):
            table.add_column(column)
        for check in result.checks:
            style = {"pass": "green", "warn": "yellow", "fail": "red"}[check.verdict]
            table.add_row(
                check.name,
                f"{check.value:.4g}",
                escape(check.limit),
                f"[{style}]{check.verdict}[/{style}]",
                escape(check.detail),
            )
        console.print(table)
    counts: dict[str, int] = {}
    for result in results:
        key = "unreadable" if isinstance(result, QaError) else result.verdict
        counts[key] = counts.get(key, 0) + 1
    console.print(", ".join(f"{n} {k}" for k, n in sorted(counts.items())), highlight=False)
    if failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("qa")(qa)
