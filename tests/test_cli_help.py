"""``--help`` as someone who installed the wheel reads it: the wheel ships no ``docs/``, so
no command's help may send them there."""

from __future__ import annotations

from typing import Any

import typer

from visclab.cli import app


def _help_texts(command: Any, name: str) -> list[tuple[str, str]]:
    """(command path, text) for a command's help and each of its parameters', recursively."""
    texts = [(name, command.help or ""), (name, command.short_help or "")]
    texts += [(f"{name} {p.name}", getattr(p, "help", None) or "") for p in command.params]
    for sub_name, sub in getattr(command, "commands", {}).items():  # a group's commands
        texts += _help_texts(sub, f"{name} {sub_name}")
    return texts


def test_no_help_text_points_into_docs() -> None:
    texts = _help_texts(typer.main.get_command(app), "visclab")
    assert len({where for where, _ in texts}) > 50  # every command and option was reached
    pointing = [where for where, text in texts if "docs/" in text]
    assert pointing == []
