"""Inputs named by fsspec URLs (``s3://bucket/sessions/ID/``, ``file://…``, globs).

Listing happens on the driver (names only); the bytes are read by whoever processes an
input: :func:`staged` streams one object into a private temporary folder next to the
worker and removes it afterwards, so the driver never holds a copy of the logs.

Credentials are never handled here: s3fs asks botocore, which reads the standard AWS
environment (``AWS_ACCESS_KEY_ID``, ``AWS_PROFILE``, ``AWS_ENDPOINT_URL`` …), config
files and instance roles. Messages name the URL, never a key.
"""

from __future__ import annotations

import contextlib
import fnmatch
import hashlib
import re
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from visclab.errors import VisclabError

CLUSTER_EXTRA = "pip install 'visclab[cluster]'"
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_BLOCK_BYTES = 1 << 20
_CREDENTIAL_ERRORS = {"NoCredentialsError", "PartialCredentialsError", "ProfileNotFound"}
_NETWORK_ERRORS = {
    "EndpointConnectionError",
    "ConnectionError",
    "ClientConnectorError",
    "gaierror",
    "herror",
    "TimeoutError",
    "timeout",
}
OBJECT_STORE_SCHEMES = ("s3", "s3a")
SCHEMES = ("file", *OBJECT_STORE_SCHEMES)
"""The URL schemes inputs may use (fsspec's drivers for them are installed and tested)."""


class StorageError(VisclabError):
    """An input URL cannot be listed or read; the message says why and what to do."""


def is_url(item: object) -> bool:
    """True for ``scheme://…`` strings (local paths, even with a colon, are not URLs)."""
    return isinstance(item, str) and _URL.match(item) is not None


def scheme(url: str) -> str:
    return url.split("://", 1)[0].lower()


def _unknown_scheme(url: str) -> StorageError:
    return StorageError(
        f"{url}: unknown storage scheme {scheme(url)!r}; give a local path, "
        "file://… or s3://bucket/…"
    )


def _filesystem(url: str) -> tuple[Any, str]:
    """The fsspec filesystem serving ``url`` and the path inside it.

    Only :data:`SCHEMES` are served: fsspec knows many more (ftp, http, ssh…), whose
    filesystems connect as they are made and fail in ways of their own.
    """
    if scheme(url) not in SCHEMES:
        raise _unknown_scheme(url)
    try:
        import fsspec
    except ImportError:
        raise StorageError(f"{url}: reading URLs needs fsspec: {CLUSTER_EXTRA}") from None
    try:
        with warnings.catch_warnings():
            # constraints.txt pins s3fs 0.4.2 (newer ones need python-dateutil < 3); fsspec
            # warns about it once per process, on the user's terminal.
            warnings.filterwarnings("ignore", message=".*s3fs is very old")
            return fsspec.core.url_to_fs(scheme(url) + "://" + url.split("://", 1)[1])
    except ImportError as error:
        raise StorageError(
            f"{url}: reading {scheme(url)}:// needs {error.name or 'its fsspec driver'}: "
            f"{CLUSTER_EXTRA}"
        ) from None
    except ValueError as error:
        if "protocol" in str(error).lower():
            raise _unknown_scheme(url) from None
        raise StorageError(f"{url}: not a usable URL ({error})") from None
    except OSError as error:  # a filesystem that connects as it is made
        raise describe_failure(url, error) from None


def _error_names(error: BaseException) -> set[str]:
    names: set[str] = set()
    seen: set[int] = set()
    current: BaseException | None = error
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        names.update(cls.__name__ for cls in type(current).__mro__)
        names.update(re.findall(r"\(([A-Za-z]+)\)", str(current)))  # botocore's (ErrorCode)
        current = current.__cause__ or current.__context__
    return names


def describe_failure(url: str, error: BaseException) -> StorageError:
    """One message for a storage failure: credentials, bucket, access, network."""
    names = _error_names(error)
    missing = names & _CREDENTIAL_ERRORS
    if missing:
        return StorageError(
            f"{url}: no usable storage credentials ({min(missing)}); set "
            "AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY, AWS_PROFILE, or ~/.aws/credentials "
            "(and AWS_ENDPOINT_URL for an S3-compatible server)"
        )
    if names & {"InvalidAccessKeyId", "SignatureDoesNotMatch"}:
        return StorageError(f"{url}: the storage server refused these credentials")
    if "NoSuchBucket" in names:
        return StorageError(f"{url}: bucket {_bucket(url)!r} does not exist")
    if names & {"AccessDenied", "PermissionError", "Forbidden"}:
        return StorageError(f"{url}: access denied by the storage server")
    if names & _NETWORK_ERRORS:
        return StorageError(f"{url}: cannot reach the storage server ({error})")
    if "FileNotFoundError" in names:
        return StorageError(f"{url} does not exist")
    return StorageError(f"{url}: cannot be read ({type(error).__name__}: {error})")


def _bucket(url: str) -> str:
    return url.split("://", 1)[1].split("/", 1)[0]


@contextlib.contextmanager
def _storage_errors(url: str) -> Iterator[None]:
    try:
        yield
    except StorageError:
        raise
    except Exception as error:  # botocore/aiohttp/OSError: all mean this URL is unusable
        raise describe_failure(url, error) from None


def name_matches(path: str, patterns: Sequence[str]) -> bool:
    """Whether the last part of ``path`` (a file path or a URL) matches one of ``patterns``,
    whatever the case (a camera or a Windows export writes ``CLIP.AVI``)."""
    name = path.rstrip("/").rsplit("/", 1)[-1].lower()
    return any(fnmatch.fnmatchcase(name, pattern.lower()) for pattern in patterns)


def expand_url(url: str, patterns: Sequence[str]) -> list[str]:
    """``url`` (a file, a folder searched recursively for ``patterns``, or a glob) → the
    sorted URLs of its files.

    Raises:
        StorageError: unknown scheme, missing driver, no credentials, missing bucket or
            object, unreachable server.
    """
    fs, path = _filesystem(url)
    with _storage_errors(url):
        fs.invalidate_cache()  # fsspec keeps listings per process: list what is there now
        if fs.isfile(path):
            return [_full_url(fs, path)]
        if any(char in path for char in "*?["):
            roots = fs.glob(path)
        elif fs.isdir(path):
            roots = [path]
        else:
            _check_bucket(fs, url)
            raise StorageError(f"{url} does not exist")
        found: set[str] = set()
        for root in roots:
            if fs.isdir(root):
                found.update(p for p in fs.find(root) if name_matches(p, patterns))
            elif name_matches(root, patterns):
                found.add(root)
    return sorted(_full_url(fs, p) for p in found)


def _check_bucket(fs: Any, url: str) -> None:
    """Tell a missing bucket from a missing key (s3fs answers both with "not found")."""
    if scheme(url) not in OBJECT_STORE_SCHEMES:
        return
    bucket = _bucket(url)
    try:
        fs.ls(bucket, refresh=True)
    except FileNotFoundError:
        raise StorageError(f"{url}: bucket {bucket!r} does not exist") from None


def _full_url(fs: Any, path: str) -> str:
    return str(fs.unstrip_protocol(path))


def local_path(url: str) -> Path | None:
    """The local file a ``file://`` URL names (None for remote storage)."""
    fs, path = _filesystem(url)
    return Path(path) if "file" in _protocols(fs) else None


def _protocols(fs: Any) -> tuple[str, ...]:
    protocol = fs.protocol
    return (protocol,) if isinstance(protocol, str) else tuple(protocol)


@contextlib.contextmanager
def staged(url: str) -> Iterator[Path]:
    """A local file holding ``url``'s bytes, for readers that need a seekable file.

    A ``file://`` URL is used in place; a remote object is streamed into a private
    temporary folder (same file name) removed when the block ends.
    """
    local = local_path(url)
    if local is not None:
        if not local.is_file():
            raise StorageError(f"{url} does not exist")
        yield local
        return
    fs, path = _filesystem(url)
    with tempfile.TemporaryDirectory(prefix="visclab-stage-") as folder:
        copy = Path(folder) / path.rstrip("/").rsplit("/", 1)[-1]
        with _storage_errors(url), fs.open(path, "rb") as remote, open(copy, "wb") as out:
            for block in iter(lambda: remote.read(_BLOCK_BYTES), b""):
                out.write(block)
        yield copy


def url_sha256(url: str) -> str:
    """sha256 of the object's bytes, streamed (nothing kept)."""
    fs, path = _filesystem(url)
    digest = hashlib.sha256()
    with _storage_errors(url), fs.open(path, "rb") as handle:
        for block in iter(lambda: handle.read(_BLOCK_BYTES), b""):
            digest.update(block)
    return digest.hexdigest()


def expand_mixed(
    inputs: Sequence[Path | str], patterns: Sequence[str], expand_local: Any
) -> list[Path | str]:
    """Inputs that may mix URLs and local paths: URLs through :func:`expand_url`, the
    rest through ``expand_local(paths, patterns)``; local paths sort before URLs."""
    urls = [item for item in inputs if is_url(item)]
    paths = [item for item in inputs if not is_url(item)]
    found_urls: set[str] = set()
    for url in urls:
        found_urls.update(expand_url(str(url), patterns))
    local = list(expand_local(paths, patterns)) if paths else []
    return [*local, *sorted(found_urls)]


def exists(url: str) -> bool:
    fs, path = _filesystem(url)
    with _storage_errors(url):
        return bool(fs.isfile(path))


def read_bytes(url: str) -> bytes:
    """A small object's bytes (a manifest, not a log)."""
    fs, path = _filesystem(url)
    with _storage_errors(url), fs.open(path, "rb") as handle:
        return handle.read()
