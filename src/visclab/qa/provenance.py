"""What a QA record written at close covers, so that a later reader may trust it.

The record written at close (``visclab.episode.qa``) states how many of the log's first
bytes it judged (the flushed ``.partial`` file, which the finished log begins with
unchanged), a SHA-256 over those bytes and the record's own other fields, and a digest
of the code that judged them. A reader that finds all of it still true (the same code,
the same hash) knows that recomputing QA would give the same checks, and may use the
record instead: ``build-dataset`` does, and saves decoding and segmenting every frame a
second time. Any change to those bytes (a damaged or edited frame, robot state, protocol
or limits), to the record (an edited verdict) or to visclab's code makes the record stale,
and QA is recomputed. The hash is not a signature: it catches damage and edits, not a
forger who recomputes it.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from functools import cache
from pathlib import Path

import cv2
import numpy as np

_CHUNK_BYTES = 1 << 20
COVERS_PREFIX = "covers."


@cache
def qa_code_digest() -> str:
    """SHA-256 (hex, first 16 bytes) of visclab's code and the libraries QA decodes with.

    All of visclab's modules, not a list of the QA's own: a verdict also depends on the
    segmenter's blob rule, the protocol parser, the safety planner's peaks and the log
    reader, and a hand-kept list would miss the next one. Any code change costs only one
    recomputation per log."""
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    digest.update(f"opencv {cv2.__version__} numpy {np.__version__}".encode())
    return digest.hexdigest()[:32]


def covered_sha256(
    path: str | os.PathLike[str], n_bytes: int, record: Mapping[str, str]
) -> str | None:
    """SHA-256 (hex) of the first ``n_bytes`` of ``path`` followed by ``record`` (the QA
    record's fields but the ``covers.*`` ones, in key order); None when the file is
    shorter or cannot be read."""
    digest = hashlib.sha256()
    left = n_bytes
    try:
        with open(path, "rb") as stream:
            while left > 0:
                block = stream.read(min(_CHUNK_BYTES, left))
                if not block:
                    return None
                digest.update(block)
                left -= len(block)
    except OSError:
        return None
    fields = {k: v for k, v in record.items() if not k.startswith(COVERS_PREFIX)}
    digest.update(json.dumps(fields, sort_keys=True, ensure_ascii=False).encode())
    return digest.hexdigest()
