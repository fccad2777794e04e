"""The episode log: MCAP schema, writer, reader, recovery, Rerun view.

Public API (imported lazily, so ``import visclab.logging`` stays cheap)::

    EpisodeWriter(path, metadata, *, protocol_yaml=None)      # context manager
    EpisodeReader(path)                                        # finished logs
    inspect_log(path) -> EpisodeSummary                        # also truncated logs
    recover(src, dst) -> RecoveryReport
    LogError and subclasses (visclab.logging.errors)

Records live in :mod:`visclab.logging.schema`; the on-disk mapping in
:mod:`visclab.logging.codec`.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "EpisodeWriter": "visclab.logging.writer",
    "partial_path": "visclab.logging.writer",
    "EpisodeReader": "visclab.logging.reader",
    "DecodedFrame": "visclab.logging.reader",
    "FluidSurfaceSeries": "visclab.logging.reader",
    "CameraCalibration": "visclab.logging.reader",
    "EpisodeSummary": "visclab.logging.summary",
    "TopicStats": "visclab.logging.summary",
    "FrameGap": "visclab.logging.summary",
    "inspect_log": "visclab.logging.summary",
    "recover": "visclab.logging.recovery",
    "RecoveryReport": "visclab.logging.recovery",
    "LogError": "visclab.logging.errors",
    "NotMcapError": "visclab.logging.errors",
    "TruncatedLogError": "visclab.logging.errors",
    "NotEpisodeLogError": "visclab.logging.errors",
    "UnsupportedVersionError": "visclab.logging.errors",
    "MissingTopicError": "visclab.logging.errors",
    "LogExistsError": "visclab.logging.errors",
    "CorruptLogError": "visclab.logging.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'visclab.logging' has no attribute {name!r}")
    return getattr(import_module(module), name)
