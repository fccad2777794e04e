"""The episode log: writer, reader, summary, recovery of one MCAP file per episode.

Public API (imported lazily, so ``import visclab.episode_log`` stays cheap)::

    EpisodeWriter(path, metadata, *, protocol_yaml=None)      # context manager
    EpisodeReader(path)                                        # finished logs
    inspect_log(path) -> EpisodeSummary                        # also truncated logs
    recover(src, dst) -> RecoveryReport
    LogError and subclasses (visclab.episode_log.errors)

Records live in :mod:`visclab.formats.log_schema`; the on-disk mapping in
:mod:`visclab.episode_log.codec`.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "EpisodeWriter": "visclab.episode_log.writer",
    "partial_path": "visclab.episode_log.writer",
    "EpisodeReader": "visclab.episode_log.reader",
    "DecodedFrame": "visclab.episode_log.reader",
    "FluidSurfaceSeries": "visclab.episode_log.reader",
    "CameraCalibration": "visclab.episode_log.reader",
    "EpisodeSummary": "visclab.episode_log.summary",
    "TopicStats": "visclab.episode_log.summary",
    "FrameGap": "visclab.episode_log.summary",
    "inspect_log": "visclab.episode_log.summary",
    "recover": "visclab.episode_log.recovery",
    "RecoveryReport": "visclab.episode_log.recovery",
    "LogError": "visclab.episode_log.errors",
    "NotMcapError": "visclab.episode_log.errors",
    "TruncatedLogError": "visclab.episode_log.errors",
    "NotEpisodeLogError": "visclab.episode_log.errors",
    "UnsupportedVersionError": "visclab.episode_log.errors",
    "MissingTopicError": "visclab.episode_log.errors",
    "LogExistsError": "visclab.episode_log.errors",
    "CorruptLogError": "visclab.episode_log.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'visclab.episode_log' has no attribute {name!r}")
    return getattr(import_module(module), name)
