"""Recording: protocols, robot and camera backends, the episode orchestrator, sessions.

The one entry is :func:`record_session` (how it records: :class:`SessionOptions`);
:func:`load_protocol` validates a protocol before any motion. Backends are chosen by
name (``sim``, ``frankapy``, ``opencv:…``) and their drivers are imported only when chosen.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from visclab.collection.errors import CollectionError
from visclab.formats.protocol import Protocol, load_protocol, parse_protocol

if TYPE_CHECKING:
    from visclab.collection.camera import Camera, CapturedFrame
    from visclab.collection.robot import Robot
    from visclab.collection.session import SessionOptions, SessionResult, record_session

__all__ = [
    "Camera",
    "CapturedFrame",
    "CollectionError",
    "Protocol",
    "Robot",
    "SessionOptions",
    "SessionResult",
    "load_protocol",
    "parse_protocol",
    "record_session",
]

_LAZY = {
    "record_session": "visclab.collection.session",
    "SessionResult": "visclab.collection.session",
    "SessionOptions": "visclab.collection.session",
    "Robot": "visclab.collection.robot",
    "Camera": "visclab.collection.camera",
    "CapturedFrame": "visclab.collection.camera",
}


def __getattr__(name: str) -> Any:
    """Import the recording machinery on first use (keeps ``import visclab.collection``
    light for the CLI and for protocol checks)."""
    if name in _LAZY:
        # Lazy: the package loads this part only when it is asked for.
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
