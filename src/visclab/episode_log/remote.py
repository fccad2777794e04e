"""``visclab info`` over logs in object storage (``s3://…`` URLs, globs, ``file://``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from visclab.episode_log.errors import LogError
from visclab.episode_log.inputs import episode_logs
from visclab.episode_log.summary import EpisodeSummary, inspect_log
from visclab.storage import StorageError, expand_url, is_url, staged

PATTERNS = ("*.mcap", "*.mcap.partial")


def expand_sources(inputs: list[str]) -> list[Path | str]:
    """Local inputs as :func:`episode_logs` expands them, then the URLs' logs, sorted."""
    local = episode_logs([Path(i) for i in inputs if not is_url(i)], include_partial=True)
    urls: set[str] = set()
    for url in (i for i in inputs if is_url(i)):
        try:
            found = expand_url(url, PATTERNS)
        except StorageError as error:
            raise LogError(str(error)) from None
        if not found:
            raise LogError(f"{url} holds no episode logs (*.mcap)")
        urls.update(found)
    return [*local, *sorted(urls)]


def inspect_source(source: Path | str) -> EpisodeSummary:
    """:func:`inspect_log` of a local log or of a URL's object (read into a temporary
    copy, the summary naming the URL).

    Raises:
        LogError: as :func:`inspect_log`, or the object cannot be read.
    """
    if not is_url(source):
        return inspect_log(source)
    url = str(source)
    local = None
    try:
        with staged(url) as local:
            summary = inspect_log(local)
    except StorageError as error:
        raise LogError(str(error)) from None
    except LogError as error:
        raise LogError(str(error).replace(str(local), url)) from None
    return dataclasses.replace(summary, path=url)
