"""CLI commands of this subpackage (registered by ``visclab.cli``): ``visclab record``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from visclab.collection.errors import CollectionError
from visclab.formats.errors import FormatError
from visclab.formats.protocol import load_protocol
from visclab.formats.session_record import MANIFEST_NAME, SessionManifest
from visclab.stock_protocols import copy_stock_protocol, resolve_protocol, stock_protocols

if TYPE_CHECKING:
    from rich.console import Console

    from visclab.collection.live import LiveEstimateSource
    from visclab.collection.session import SessionOptions
    from visclab.formats.protocol import Protocol
    from visclab.formats.session_record import SessionManifest


def parse_resolution(text: str) -> tuple[int, int]:
    """``"320x240"`` → (320, 240)."""
    parts = text.lower().split("x")
    try:
        width, height = (int(p) for p in parts)
    except ValueError:
        raise CollectionError(
            f"--resolution {text!r} must look like WIDTHxHEIGHT, e.g. 320x240"
        ) from None
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise CollectionError(f"--resolution {text}: each side must be 16-8192 px")
    return width, height


def parse_only(text: str | None) -> list[str] | None:
    """``"water, dish_soap"`` → the names; None when --only was not given. An --only that
    names nothing (``""``, ``","``) is an empty list, which the plan refuses."""
    if text is None:
        return None
    return [name.strip() for name in text.split(",") if name.strip()]


def warn_realtime(console: Console, robot: str, realtime: str) -> None:
    """``--realtime`` is franky's; ``ignore`` gets a warning that it is for simulators."""
    if realtime not in ("enforce", "ignore"):
        raise CollectionError(f"--realtime {realtime!r}: use enforce (default) or ignore")
    if realtime == "ignore" and robot.startswith("franky"):
        console.print(
            "warning: --realtime ignore runs franky's 1 kHz control loop without real-time "
            "priority: for a simulator (franky-sim) only, never a real robot",
            style="yellow",
            markup=False,
            highlight=False,
        )


def record(
    protocol: Annotated[
        Path,
        typer.Argument(
            help="A protocol YAML file, or a stock protocol by name (e.g. smoke; "
            "`visclab protocols` lists them). A file that exists wins over a name."
        ),
    ],
    robot: Annotated[
        str, typer.Option("--robot", help="sim | frankapy | franky:<host> (FCI address)")
    ] = "sim",
    camera: Annotated[
        str | None,
        typer.Option(
            "--camera",
            help="sim | opencv:<index> | opencv:<video file> | opencv:<url> | "
            "realsense[:<serial> | :<recording.bag>]: the backend of the protocol's first "
            "(primary) camera, overriding its backend: (default: that, else sim). A "
            "protocol's further cameras (cameras: list) name their own backends.",
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Folder holding sessions.")] = Path("sessions"),
    only: Annotated[
        str | None, typer.Option("--only", help="Record only these samples (comma-separated).")
    ] = None,
    repetitions: Annotated[
        int | None,
        typer.Option("--repetitions", help="Repetitions per sample (overrides the protocol)."),
    ] = None,
    resume: Annotated[
        str | None,
        typer.Option("--resume", help="Continue this session id (skips recorded episodes)."),
    ] = None,
    session_id: Annotated[
        str | None,
        typer.Option(
            "--session-id", help="Id of a new session (default: UTC time + protocol name)."
        ),
    ] = None,
    fast: Annotated[
        bool, typer.Option("--fast", help="Simulated lab as fast as possible.")
    ] = False,
    yes: Annotated[bool, typer.Option("--yes", "-y", help="No operator prompts.")] = False,
    live: Annotated[
        bool,
        typer.Option(
            "--live",
            help="Stream to a Rerun viewer on 127.0.0.1 (a web viewer when there is no "
            "display: the URL is printed).",
        ),
    ] = False,
    model: Annotated[
        Path | None,
        typer.Option(
            "--model",
            help="With --live: a run folder (runs/NAME) whose model estimates each episode "
            "while it is recorded (plots beside the camera; the final estimate goes into "
            "the session table and session.json).",
        ),
    ] = None,
    stop_on_error: Annotated[
        bool, typer.Option("--stop-on-error", help="Stop at the first failed episode.")
    ] = False,
    resolution: Annotated[
        str | None,
        typer.Option("--resolution", help="WIDTHxHEIGHT overriding the protocol (tests, demos)."),
    ] = None,
    inject: Annotated[
        list[str] | None,
        typer.Option(
            "--inject",
            help="Simulated lab: inject a fault, KIND[@SAMPLE[:REP]] (repeatable; kinds: "
            "weak_grasp, short_push, dropped_frames, late_frames, dark_frames, occluder, "
            "clock_offset).",
        ),
    ] = None,
    realtime: Annotated[
        str,
        typer.Option(
            "--realtime",
            help="franky: enforce (default; a PREEMPT_RT kernel) or ignore (simulators only).",
        ),
    ] = "enforce",
    state_rate: Annotated[
        str,
        typer.Option(
            "--state-rate",
            help="tick (default): one robot state per 100 Hz tick; full: franky logs every "
            "1 kHz state of each motion (100 Hz between motions).",
        ),
    ] = "tick",
) -> None:
    """Record a session: one MCAP episode log per sample repetition.

    Exit code 0 when every planned episode is recorded, 1 on an error or when episodes
    are still failed or pending (continue with --resume ID), 130 after Ctrl-C, 143 after
    SIGTERM, 129 after SIGHUP.
    """
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.collection.interrupts import InterruptGuard
    from visclab.collection.session import SessionOptions

    try:
        with InterruptGuard() as guard:  # from here on a signal exits 128 + its number
            options = SessionOptions(
                robot=robot,
                camera=camera,
                out=out,
                only=parse_only(only),
                repetitions=repetitions,
                resume=resume,
                fast=fast,
                yes=yes,
                live=live,
                stop_on_error=stop_on_error,
                resolution=parse_resolution(resolution) if resolution else None,
                session_id=session_id,
                realtime=realtime,
                state_rate=state_rate,
            )
            _record(protocol, options, model, inject)
            guard.check()
    except KeyboardInterrupt as interrupt:  # record_session has printed how to resume
        raise typer.Exit(getattr(interrupt, "exit_code", 130)) from None


def _record(
    protocol: Path, options: SessionOptions, model: Path | None, inject: list[str] | None
) -> None:
    """The ``record`` command's work, under its signal guard."""
    # Lazy: `visclab --help` must not load cv2 or mcap etc.
    from visclab.collection.session import record_session

    console = Console()
    if model is not None and not options.live:
        raise CollectionError("--model needs --live (the estimate runs on the live view's frames)")
    protocol = resolve_protocol(protocol)
    loaded: Path | Protocol = protocol
    if inject:
        # Lazy: `visclab --help` loads only what lists the commands.
        from visclab.collection.inject import with_injected_faults

        if options.robot != "sim" or options.camera not in (None, "sim"):
            raise CollectionError("--inject needs the simulated lab (--robot sim --camera sim)")
        loaded = with_injected_faults(
            load_protocol(protocol), inject, str(protocol), options.repetitions
        )
    warn_realtime(console, str(options.robot), options.realtime)
    live_estimate = _live_estimate_for(model) if model is not None else None
    result = record_session(loaded, replace(options, console=console, live_estimate=live_estimate))
    console.print(f"session {result.session_id}: {result.session_dir}")
    if not result.complete:
        todo = [s for s, status in result.statuses.items() if status != "recorded"]
        raise CollectionError(
            f"{len(todo)} of {len(result.statuses)} planned episodes are not recorded "
            f"({', '.join(todo[:5])}{'…' if len(todo) > 5 else ''}); continue with "
            f"--resume {result.session_id}"
        )


def qa_failures(manifest: object) -> int:
    """Recorded episodes whose QA at close failed (``summary.qa``)."""
    return sum(
        1
        for entry in manifest.entries  # type: ignore[attr-defined]
        if entry.status == "recorded"
        and entry.summary is not None
        and (entry.summary.qa or "").startswith("fail")
    )


def session_row(folder: str, manifest: SessionManifest) -> tuple[str, ...]:
    """One listing row, named by its folder (what --resume takes). A recorded episode
    whose log is missing counts as to do, one whose log changed (size or end) as not recorded."""
    # Lazy: `visclab --help` must not load cv2 or mcap etc.
    from visclab.collection.resume import check_recorded_logs

    counts, record = manifest.counts(), manifest.record
    logs = check_recorded_logs(manifest)
    notes = [logs.note()] if logs.missing or logs.changed else []
    if manifest.session_id != folder:
        notes.append(f"session.json says id {manifest.session_id} (resume refuses)")
    recorded = counts["recorded"] - len(logs.missing) - len(logs.changed)
    return (
        folder,
        record.protocol.name,
        f"{recorded}/{len(manifest.entries)}",
        str(counts["failed"]),
        str(counts["aborted"]),
        str(qa_failures(manifest)),
        str(counts["pending"] + counts["discarded"] + len(logs.missing)),
        f"{record.robot}/{record.camera}",
        record.updated.replace("T", " ").removesuffix("+00:00"),
        "; ".join(notes),
    )


def sessions(
    out: Annotated[Path, typer.Option("--out", help="Folder holding sessions.")] = Path("sessions"),
) -> None:
    """List recorded sessions: protocol, progress, backends, last update, problems.

    A session whose session.json cannot be read is a row marked unreadable, its error
    printed in full below. Nothing is ever shortened (the id is the folder name, what
    --resume takes): a terminal too narrow for the table gets one block per session
    instead. Notes flag recorded episodes whose log is missing (a resume records them
    again) or changed (its size or its last 64 KiB), and a session.json naming another
    session than its folder.
    """

    if not out.is_dir():
        raise CollectionError(f"no folder {out}; pass --out with the folder given to record")
    paths = sorted(out.glob(f"*/{MANIFEST_NAME}"))
    console = Console()
    if not paths:
        console.print(f"no sessions in {out}", markup=False, highlight=False)
        return
    rows: list[tuple[str, ...]] = []
    unreadable: list[tuple[str, str]] = []
    for manifest_path in paths:
        folder = manifest_path.parent.name
        try:
            rows.append(session_row(folder, SessionManifest.load(manifest_path.parent)))
        except FormatError as error:
            unreadable.append((folder, str(error)))
            rows.append((folder, "unreadable (see below)"))
    headers = (
        "session",
        "protocol",
        "recorded",
        "failed",
        "aborted",
        "qa fail",
        "to do",
        "robot/camera",
        "updated (UTC)",
        "notes",
    )
    widths = [
        max([len(h), *(len(r[i]) for r in rows if i < len(r))]) for i, h in enumerate(headers)
    ]
    if sum(widths) + 3 * len(widths) + 1 <= console.width:
        table = Table(title=escape(f"sessions in {out}"))
        for header in headers:
            table.add_column(header, no_wrap=True)
        for row in rows:
            table.add_row(*map(escape, row))
        console.print(table)
    else:  # too narrow for every column uncut: one block per session, the id on its own line
        console.print(f"sessions in {out}", markup=False, highlight=False)
        for row in rows:
            console.print(row[0], style="bold", markup=False, highlight=False, soft_wrap=True)
            details = " · ".join(
                f"{h} {v}" if i > 1 else v
                for i, (h, v) in enumerate(zip(headers, row, strict=False))
                if i and v
            )
            console.print(f"  {details}", markup=False, highlight=False, soft_wrap=True)
    for session_id, error in unreadable:  # in full: too long for a table cell
        console.print(
            f"{session_id}: {error}", style="red", markup=False, highlight=False, soft_wrap=True
        )


def robot_check(
    robot: Annotated[
        str, typer.Option("--robot", help="frankapy | franky:<host> (FCI address)")
    ] = "frankapy",
    timeout_s: Annotated[
        float, typer.Option("--timeout-s", help="How long to wait for the Control PC.")
    ] = 30.0,
    move_test: Annotated[
        bool,
        typer.Option(
            "--move-test", help="Also move the hand 1 cm up and back (clear the space above it)."
        ),
    ] = False,
    realtime: Annotated[
        str,
        typer.Option("--realtime", help="franky: enforce (default) or ignore (simulators only)."),
    ] = "enforce",
) -> None:
    """Check a real robot: connect, read state, open and close the gripper, print what was
    found. The arm moves only with --move-test."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.collection.robot_check import check_robot

    console = Console()
    warn_realtime(console, robot, realtime)
    report = check_robot(robot, connect_timeout_s=timeout_s, move_test=move_test, realtime=realtime)
    for line in report.lines:
        console.print(f"{report.robot}: {line}", highlight=False)


def protocols(
    name: Annotated[
        str | None, typer.Argument(help="A stock protocol to copy out, e.g. smoke.")
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Where to copy it (a file or a folder).")
    ] = Path("."),
) -> None:
    """List the stock protocols shipped with visclab, or copy one out to edit it."""

    if name is None:
        for stem, path in stock_protocols().items():
            protocol = load_protocol(path)
            typer.echo(
                f"{stem:26s} {len(protocol.samples)} samples x {protocol.repetitions} "
                f"repetitions  ({path})"
            )
        typer.echo("copy one out with: visclab protocols NAME --out FILE_OR_FOLDER")
        return
    typer.echo(f"wrote {copy_stock_protocol(name, out)}")


def _no_live_estimate(run: Path) -> LiveEstimateSource:
    raise CollectionError(f"--model {run}: this visclab was built without its models")


_live_estimate_for: Callable[[Path], LiveEstimateSource] = _no_live_estimate


def register(
    app: typer.Typer, live_estimate_for: Callable[[Path], LiveEstimateSource] | None = None
) -> None:
    """Add this subpackage's commands to ``app``; ``live_estimate_for`` turns ``record
    --model RUN`` into the live view's estimate (the models layer gives it: collection
    does not import models)."""
    global _live_estimate_for
    if live_estimate_for is not None:
        _live_estimate_for = live_estimate_for
    robot_app = typer.Typer(help="Check a real robot (never moves the arm).", no_args_is_help=True)
    robot_app.command("check")(robot_check)
    app.add_typer(robot_app, name="robot")
    app.command("record")(record)
    app.command("sessions")(sessions)
    app.command("protocols")(protocols)
