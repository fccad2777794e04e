"""What every on-disk record shares: one strict base model and one way to say what is wrong.

A record refuses unknown fields and non-finite numbers (:class:`StrictRecord`; the
frozen kind for values that never change once read). When one fails validation,
:func:`validation_problems` turns pydantic's error into the one line a user reads: the
field, its value (shortened: a YAML alias bomb expands to megabytes), and what is wrong.
The text is read strictly by :mod:`visclab.documents` and written by
:mod:`visclab.atomic_file`.
"""

from __future__ import annotations

import reprlib

from pydantic import BaseModel, ConfigDict, ValidationError

MAX_VALUE_CHARS = 80
"""Longest value (and field name) quoted in a message."""
MAX_MESSAGE_CHARS = 2000
"""Longest list of problems in one message; the rest are counted."""


class StrictRecord(BaseModel):
    """A record on disk: unknown fields are refused, numbers must be finite."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class FrozenRecord(StrictRecord):
    """A strict record that is never changed once read (a protocol and its parts)."""

    model_config = ConfigDict(frozen=True)


def short_repr(value: object) -> str:
    """``repr(value)`` cut to :data:`MAX_VALUE_CHARS`."""
    shortener = reprlib.Repr()
    shortener.maxlevel, shortener.maxstring, shortener.maxother = 3, MAX_VALUE_CHARS, 40
    text = shortener.repr(value)
    if len(text) > MAX_VALUE_CHARS:
        text = text[: MAX_VALUE_CHARS - 1] + "…"
    return text


def field_path(loc: tuple[int | str, ...]) -> str:
    """``samples[2].viscosity_cp`` from pydantic's location (validator names dropped)."""
    text = ""
    for part in loc:
        if isinstance(part, str) and part.startswith("function"):
            continue
        name = part if isinstance(part, int) else str(part)[:MAX_VALUE_CHARS]
        text += f"[{name}]" if isinstance(part, int) else (f".{name}" if text else name)
    return text


def validation_problems(error: ValidationError, *, first_only: bool = False) -> str:
    """Each problem as ``field PATH = VALUE: what is wrong``, joined by ``; ``.

    A check across fields (no location) is its message alone, and names its fields
    itself. ``first_only`` gives the first problem and counts the others.
    """
    items = error.errors()
    parts = []
    for item in items[:1] if first_only else items:
        path = field_path(tuple(item["loc"]))
        message = str(item["msg"]).removeprefix("Value error, ")
        if item["type"] == "extra_forbidden":
            message = "unknown field (check the spelling)"
        value = item.get("input")
        if not path:
            parts.append(message)
        elif item["type"] == "missing" or isinstance(value, dict):
            parts.append(f"field {path}: {message}")
        else:
            parts.append(f"field {path} = {short_repr(value)}: {message}")
    text = "; ".join(parts)
    if len(text) > MAX_MESSAGE_CHARS:
        return text[:MAX_MESSAGE_CHARS] + f"… ({len(items)} problems in all)"
    more = len(items) - len(parts)
    return text + (f" (and {more} more problem{'s' * (more > 1)})" if more else "")


def record_problem(path: object, error: ValidationError) -> str:
    """The message for a record file visclab wrote that no longer validates."""
    problem = validation_problems(error, first_only=True)
    return f"{path}: {problem}; restore the file from a copy or fix that field"
