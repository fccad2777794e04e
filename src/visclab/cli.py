"""The ``visclab`` command: a thin layer over the subpackages.

Each subpackage owns its commands in its ``commands.py`` with a ``register(app)`` function;
heavy imports happen inside the commands so ``visclab --help`` stays fast.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING


def _exit_quietly(signum: int, frame: object) -> None:
    """Ctrl-C while the commands are imported: exit 130 without a traceback."""
    raise SystemExit(128 + signum)


signal.signal(signal.SIGINT, _exit_quietly)  # until the commands are registered (below)

import typer  # noqa: E402
from rich.console import Console  # noqa: E402

from visclab import __version__, demo  # noqa: E402
from visclab.collection import commands as collection_commands  # noqa: E402
from visclab.episode_log import commands as episode_log_commands  # noqa: E402
from visclab.errors import VisclabError  # noqa: E402
from visclab.export import commands as export_commands  # noqa: E402
from visclab.models import commands as models_commands  # noqa: E402
from visclab.processing import commands as processing_commands  # noqa: E402
from visclab.qa import commands as qa_commands  # noqa: E402
from visclab.sim import commands as sim_commands  # noqa: E402
from visclab.view import commands as view_commands  # noqa: E402

if TYPE_CHECKING:
    from visclab.collection.live import LiveEstimateSource

app = typer.Typer(
    name="visclab",
    help="Record, inspect and learn from robot viscosity experiments.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_err = Console(stderr=True)


def _live_estimate_for(run: Path) -> LiveEstimateSource:
    """``record --model RUN``: the models layer's live estimate, handed down to collection."""
    # Lazy: `visclab --help` must not load torch.
    from visclab.models.live_estimate import source

    return source(run)


def _register_all() -> None:
    for module in (
        episode_log_commands,
        view_commands,
        sim_commands,
        collection_commands,
        processing_commands,
        export_commands,
        qa_commands,
        models_commands,
    ):
        if module is collection_commands:
            module.register(app, live_estimate_for=_live_estimate_for)
        else:
            module.register(app)
    demo.register(app)


@app.callback()
def _root() -> None:
    """Record, inspect and learn from robot viscosity experiments."""


@app.command()
def version() -> None:
    """Print visclab's version."""
    typer.echo(__version__)


_register_all()
signal.signal(signal.SIGINT, signal.default_int_handler)  # main() catches KeyboardInterrupt


def main() -> None:
    """Entry point: user errors become one line on stderr and a non-zero exit; Ctrl-C
    exits 130 without a traceback."""
    try:
        app()
    except VisclabError as error:
        _err.print(
            f"error: {error}",
            style="bold red",
            markup=False,
            emoji=False,
            highlight=False,
            soft_wrap=True,
        )
        sys.exit(error.exit_code)
    except KeyboardInterrupt as interrupt:  # Ctrl-C before a command took over its signals
        sys.exit(getattr(interrupt, "exit_code", 130))
    finally:  # the command is over: a signal now ends the process as the signal's own
        for signum in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
            if signum is not None and signal.getsignal(signum) is not signal.SIG_IGN:
                signal.signal(signum, signal.SIG_DFL)


if __name__ == "__main__":
    main()
