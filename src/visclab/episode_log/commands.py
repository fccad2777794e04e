"""CLI commands of the episode log: ``info`` and ``recover``.

Bodies import their heavy modules lazily so ``visclab --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

if TYPE_CHECKING:
    from rich.table import Table

    from visclab.episode_log.summary import EpisodeSummary


def info(
    logs: Annotated[
        list[str], typer.Argument(help="Episode logs (.mcap), session folders or URLs (s3://…).")
    ],
    as_json: Annotated[
        bool, typer.Option("--json", help="Print a JSON list, one object per log.")
    ] = False,
) -> None:
    """Summarise episode logs: sample, labels, duration, frames, drops, events, truncation."""

    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.episode_log.errors import LogError
    from visclab.episode_log.remote import expand_sources
    from visclab.episode_log.remote import inspect_source as inspect_log

    # Folders are expanded including crashed ``.mcap.partial`` recordings: info is where a
    # user finds out about them.
    paths = expand_sources(logs)
    if as_json:  # every log is an entry; one that cannot be read carries its error
        entries: list[dict[str, object]] = []
        for path in paths:
            try:
                summary = inspect_log(path)
                entries.append({**summary.to_dict(), "qa": _qa_line(summary)})
            except LogError as error:
                entries.append({"path": str(path), "error": str(error)})
        typer.echo(json.dumps(entries, indent=2))
        if any("error" in entry for entry in entries):
            raise typer.Exit(1)
        return
    console = Console()
    failures: list[LogError] = []
    for path in paths:
        try:
            summary = inspect_log(path)
        except LogError as error:
            failures.append(error)
            console.print(f"[red]{escape(str(path))}: cannot be read[/red]")
            continue
        console.print(_summary_table(summary))
    if failures:
        if len(failures) == 1:
            raise failures[0]
        raise LogError(
            f"{len(failures)} of {len(paths)} logs cannot be read: "
            + "; ".join(str(f) for f in failures)
        )


def _summary_table(s: EpisodeSummary) -> Table:
    """One log's summary as a two-column rich table (values are not parsed as markup)."""

    m = s.metadata
    table = Table(title=escape(s.path), show_header=False, title_justify="left")
    table.add_column("field", style="bold")
    table.add_column("value")
    labels = f"{m.fluid_class}, {m.viscosity_cp:g} cP ({m.viscosity_provenance})"
    if m.concentration_percent is not None:
        labels += f", {m.concentration_percent:g} % {m.concentration_basis or ''}"
    state = "TRUNCATED — run `visclab recover`" if s.truncated else (s.status or "unknown")
    if s.damaged_chunks:
        state = f"DAMAGED ({s.damaged_chunks} chunk(s) fail their CRC) — run `visclab recover`"
    crcs = (
        f"checked: {s.damaged_chunks} chunk(s) damaged"
        if s.damaged_chunks
        else "checked: every chunk matches"
    )
    drop_events = (
        f" ({s.dropped_frame_events} frame_dropped events)" if s.dropped_frame_events else ""
    )
    rows = [
        ("episode", f"{m.episode_id} (session {m.session_id}, repetition {m.repetition})"),
        ("sample", m.sample),
        ("labels", labels),
        ("temperature", f"{m.temperature_c:g} °C"),
        ("duration", f"{s.duration_s:.3f} s"),
        ("frames", f"{s.frames} at {s.fps:.2f} fps (largest gap {s.largest_frame_gap_s:.3f} s)"),
        ("dropped frames", f"{s.dropped_frames}{drop_events}"),
        (
            "robot state",
            f"{s.state_samples} samples at {s.state_rate_hz:.1f} Hz "
            f"(largest gap {s.largest_state_gap_s:.3f} s)",
        ),
        ("events", ", ".join(f"{e.name}@{s.event_time_s(e):.2f}s" for e in s.events) or "none"),
        ("file", f"{s.file_bytes / 1e6:.1f} MB, {state}" + (", recovered" if s.recovered else "")),
        ("chunk CRCs", crcs),
        ("qa", _qa_line(s)),
    ]
    if len(s.cameras) > 1:  # the frames rows above are the primary camera's
        cameras = "; ".join(
            f"{name}{' (primary)' if i == 0 else ''}: {c.frames} frames at {c.fps:.2f} fps, "
            f"{c.dropped_frames} dropped, on {c.topic}"
            for i, (name, c) in enumerate(s.cameras.items())
        )
        rows.insert(6, ("cameras", cameras))
    depth = [(name, c) for name, c in s.cameras.items() if c.depth_images]
    if depth:
        text = "; ".join(f"{name}: {c.depth_images} images" for name, c in depth)
        rows.insert(6, ("depth", text))
    for name, value in rows:
        table.add_row(name, escape(value))
    for warning in s.warnings:
        table.add_row("[yellow]warning[/yellow]", escape(warning))
    return table


def _qa_line(s: EpisodeSummary) -> str:
    """The stored QA verdict (recompute it with ``visclab qa``)."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.formats.qa_record import qa_short

    return qa_short(s.qa_record, Path(s.path)) or "not checked (run `visclab qa`)"


def recover(
    log: Annotated[Path, typer.Argument(help="The truncated log (e.g. episode.mcap.partial).")],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Where to write the repaired log.")
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
) -> None:
    """Repair a truncated log (a crash), keeping every whole chunk."""
    # Lazy: `visclab --help` must not load cv2 or mcap etc.
    from visclab.episode_log.recovery import recover as recover_log

    report = recover_log(log, output)
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2))
        return
    span = ""
    if report.first_time_ns is not None and report.last_time_ns is not None:
        span = f" spanning {(report.last_time_ns - report.first_time_ns) * 1e-9:.3f} s"
    typer.echo(f"wrote {report.destination}: {report.messages_recovered} messages{span}")
    for topic, count in report.messages_per_topic.items():
        typer.echo(f"  {topic}: {count}")
    origin = report.first_time_ns if report.first_time_ns is not None else 0
    for start_ns, end_ns in report.damaged_chunk_spans_ns:
        typer.echo(
            f"dropped a damaged chunk (CRC mismatch): {(start_ns - origin) * 1e-9:.3f} s to "
            f"{(end_ns - origin) * 1e-9:.3f} s after the first kept message"
        )
    if not report.was_truncated:
        if not report.damaged_chunk_spans_ns:
            typer.echo("the source was complete; nothing was lost")
        return
    typer.echo(f"discarded {report.discarded_bytes} bytes after the last whole record")
    if report.lost_span_ns is not None:
        start_s, end_s = ((t - origin) * 1e-9 for t in report.lost_span_ns)
        typer.echo(
            f"lost: the chunk the file was cut through, {report.lost_duration_s:.3f} s of data "
            f"({start_s:.3f} s to {end_s:.3f} s after the first kept message)"
        )
    else:
        typer.echo(
            "lost: whatever the writer still held in memory after the last kept message "
            "(at most one chunk, ≤ 0.5 s with default settings)"
        )


def register(app: typer.Typer) -> None:
    """Add this subpackage's commands to ``app``."""
    app.command("info")(info)
    app.command("recover")(recover)
