"""CLI command of the view subpackage: ``view``.

Its body imports the Rerun SDK lazily so ``visclab --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from visclab.cli_bounds import PORT_MAX, PORT_MIN


def view(
    inputs: Annotated[list[Path], typer.Argument(help="Episode logs (.mcap) or session folders.")],
    save: Annotated[
        Path | None,
        typer.Option(
            "--save",
            help="Write .rrd instead of opening a viewer. X.rrd: one file (for several "
            "episodes: every episode's recording and the session overview); a folder: one "
            "<episode_id>.rrd each, and the overview's.",
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace existing .rrd files.")
    ] = False,
    web: Annotated[
        bool,
        typer.Option(
            "--web",
            help="Serve Rerun's web viewer on 127.0.0.1 (headless machines; prints the URL "
            "and the ssh port forwarding) until Ctrl-C.",
        ),
    ] = False,
    port: Annotated[
        int | None,
        typer.Option(
            "--port",
            min=PORT_MIN,
            max=PORT_MAX,
            help="The viewer's gRPC port (default: a free one).",
        ),
    ] = None,
    web_port: Annotated[
        int | None,
        typer.Option(
            "--web-port",
            min=PORT_MIN,
            max=PORT_MAX,
            help="With --web: the web page's port (default: a free one).",
        ),
    ] = None,
) -> None:
    """Open episodes in Rerun (one recording per episode), or save them as .rrd.

    Several episodes (a session folder, say) share one layout and get a session overview
    recording too: each episode's surface motion coloured by sample, QA outliers marked,
    and a table of the episodes (status, QA, duration, dropped frames).

    The viewer visclab starts (a window, or with --web a web server) ends with this
    command: close the window or press Ctrl-C."""
    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.episode_log.inputs import episode_logs, partial_logs
    from visclab.view.recordings import save_recordings, show_recordings

    logs = episode_logs(inputs)
    console = Console()
    for partial in partial_logs(inputs):
        console.print(
            f"[yellow]skipping {partial}: a crashed recording; repair it with "
            f"`visclab recover {partial} -o FIXED.mcap`[/yellow]",
            soft_wrap=True,
        )
    if save is None:
        show_recordings(
            logs,
            web=web,
            port=port,
            web_port=web_port,
            announce=lambda line: console.print(
                line, markup=False, highlight=False, soft_wrap=True
            ),
        )
        return
    for saved in save_recordings(logs, save, overwrite=overwrite):
        if saved.recordings > 1:
            what = f"{saved.recordings - 1} episode recordings and the overview {saved.episode_id}"
        elif saved.frames == 0:
            what = f"the session overview {saved.episode_id}"
        else:
            what = f"recording {saved.episode_id}"
        rows = (
            f", {saved.frames} frames, {saved.joint_rows} joint-state and "
            f"{saved.wrench_rows} wrench rows"
            if saved.frames
            else ""
        )
        console.print(f"saved {saved.path}: {what}{rows} (verified)", soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add this subpackage's commands to ``app``."""
    app.command("view")(view)
