"""CLI commands of this subpackage (registered by ``visclab.cli``)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this subpackage's commands to ``app``."""
