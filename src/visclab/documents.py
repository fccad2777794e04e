"""The text of a record on disk (JSON or YAML), read strictly and within bounds.

Every document a user can hand visclab or edit — protocols, processing configs, label
and QA-limit files, ``session.json``, a dataset's ``manifest.json``, a run's
``config.json`` — is parsed here before its typed record validates it:

* its size is bounded before it is read or parsed (a 30 MB protocol of comments would be
  copied into every episode log);
* its nesting depth is bounded before it is parsed (a 200 000-deep ``[[[…]]]`` would
  overflow the parser's stack);
* a key given twice is an error (YAML and JSON would silently keep the last one: a
  protocol with two ``samples:`` blocks recorded only the second);
* a mapping key is text, and every number is finite (``NaN``, ``.inf``, ``1e400``).

A problem is one :class:`DocumentError` (a ``ValueError``) saying what is wrong; the
caller raises it as its subpackage's error, with the file's name.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

MAX_DEPTH = 64
"""Deepest nesting of lists and mappings a record may have (the deepest has 4 or so)."""
DOCUMENT_MAX_BYTES = 1 << 20
"""Largest protocol, config, label or limits file: 1 MiB (the stock protocols are < 8 KiB)."""
MANIFEST_MAX_BYTES = 256 << 20
"""Largest manifest visclab writes itself (``session.json``, a dataset's manifest)."""

_OPENING = np.frombuffer(b"[{", np.uint8)
_CLOSING = np.frombuffer(b"]}", np.uint8)


class DocumentError(ValueError):
    """What is wrong with a document's text (no file name: the caller adds it)."""


def read_text(path: Path, max_bytes: int = DOCUMENT_MAX_BYTES) -> str:
    """The UTF-8 text of ``path``, its size checked before it is read.

    Raises:
        DocumentError: larger than ``max_bytes``, or not UTF-8 text (a binary file).
        OSError: it cannot be read (the caller's message says why).
    """
    size = Path(path).stat().st_size
    if size > max_bytes:
        raise DocumentError(f"it is {size:,} bytes, more than the {max_bytes:,} allowed")
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise DocumentError(
            f"it is not UTF-8 text (byte {error.start} is 0x{error.object[error.start]:02x}): "
            "a binary file?"
        ) from None


def check_bounds(text: str, max_bytes: int = DOCUMENT_MAX_BYTES) -> None:
    """Refuse ``text`` larger than ``max_bytes`` or nested deeper than :data:`MAX_DEPTH`
    (brackets counted outside strings too: a conservative bound)."""
    data = text.encode("utf-8", errors="replace")
    if len(data) > max_bytes:
        raise DocumentError(f"it is {len(data):,} bytes, more than the {max_bytes:,} allowed")
    codes = np.frombuffer(data, np.uint8)
    steps = np.isin(codes, _OPENING).astype(np.int32) - np.isin(codes, _CLOSING)
    depth = int(np.cumsum(steps).max(initial=0))
    if depth > MAX_DEPTH:
        raise DocumentError(f"it is nested {depth} deep, more than the {MAX_DEPTH} allowed")


def load_json(text: str, max_bytes: int = DOCUMENT_MAX_BYTES) -> Any:
    """Parse JSON ``text``: bounded, no key twice, finite numbers only."""
    check_bounds(text, max_bytes)
    try:
        data = json.loads(text, object_pairs_hook=_json_object)
    except RecursionError:
        raise DocumentError(f"it is nested more than {MAX_DEPTH} deep") from None
    except DocumentError:
        raise
    except ValueError as error:
        raise DocumentError(f"it is not valid JSON ({error})") from None
    _check_finite(data, "")
    return data


def load_yaml(text: str, max_bytes: int = DOCUMENT_MAX_BYTES) -> Any:
    """Parse YAML (or JSON) ``text``: bounded, no key twice, text keys, finite numbers.

    Raises:
        DocumentError: any of these; yaml.YAMLError: a syntax error (its mark says where).
    """
    check_bounds(text, max_bytes)
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass
    except RecursionError:
        raise DocumentError(f"it is nested more than {MAX_DEPTH} deep") from None
    _check_finite(data, "")
    return data


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    mapping: dict[str, Any] = {}
    for key, value in pairs:
        if key in mapping:
            raise DocumentError(f"key {key!r} is given twice")
        mapping[key] = value
    return mapping


def _check_finite(data: Any, where: str, seen: set[int] | None = None) -> None:
    """Refuse a non-finite number anywhere in ``data``. A list or mapping is visited once
    however often it is referenced (a YAML alias bomb references one list 9⁹ times)."""
    if isinstance(data, float) and not math.isfinite(data):
        raise DocumentError(f"field {where or '(the document)'} = {data}: a non-finite number")
    if not isinstance(data, dict | list):
        return
    seen = set() if seen is None else seen
    if id(data) in seen:
        return
    seen.add(id(data))
    if isinstance(data, dict):
        for key, value in data.items():
            _check_finite(value, f"{where}.{key}" if where else str(key), seen)
    else:
        for index, value in enumerate(data):
            _check_finite(value, f"{where}[{index}]", seen)


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses a key given twice and a key that is not text."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        self.flatten_mapping(node)
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            if not isinstance(key, str):
                raise DocumentError(
                    f"key {key!r} at line {line} is not text: quote it or use a name"
                )
            if key in seen:
                raise DocumentError(f"key {key!r} at line {line} is given twice")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)
