"""Inputs named by URLs (file://, globs) and the engines' messages, without a cluster."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from visclab.processing import ProcessingError
from visclab.processing.engines import LocalEngine, make_engine
from visclab.processing.runner import expand_inputs
from visclab.storage import StorageError, expand_url, is_url, staged, url_sha256

PATTERNS = ("*.mcap",)


@given(st.text(alphabet=st.characters(blacklist_characters=":"), max_size=40))
def test_paths_without_a_scheme_are_not_urls(text: str) -> None:
    assert not is_url(text)
    assert not is_url(Path(text or "."))  # a Path is never a URL, whatever it holds


@given(st.from_regex(r"[a-z][a-z0-9+.-]{0,8}", fullmatch=True), st.text(max_size=20))
def test_scheme_and_slashes_make_a_url(scheme: str, rest: str) -> None:
    assert is_url(f"{scheme}://{rest}")
    assert not is_url(f"{scheme}:/{rest.lstrip('/')}")


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    for name in ("a/one.mcap", "a/b/two.mcap", "a/notes.txt", "c/three.mcap"):
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(name.encode())
    return tmp_path


def test_file_urls_folders_and_globs(logs: Path) -> None:
    root = f"file://{logs}"
    assert expand_url(f"{root}/a", PATTERNS) == [f"{root}/a/b/two.mcap", f"{root}/a/one.mcap"]
    assert expand_url(f"{root}/*/one.mcap", PATTERNS) == [f"{root}/a/one.mcap"]
    assert expand_url(f"{root}/c/three.mcap", PATTERNS) == [f"{root}/c/three.mcap"]
    # Local paths and URLs mix; each is listed once, local ones first.
    mixed = expand_inputs([logs / "c", f"{root}/a/one.mcap"], PATTERNS)
    assert mixed == [(logs / "c" / "three.mcap").resolve(), f"{root}/a/one.mcap"]
    with staged(f"{root}/a/one.mcap") as local:
        assert local == logs / "a" / "one.mcap"  # used in place, no copy
    assert len(url_sha256(f"{root}/a/one.mcap")) == 64


def test_a_folder_is_searched_whatever_the_case_of_the_file_names(tmp_path: Path) -> None:
    """A camera or a Windows export writes ``CLIP.AVI``: a folder of them is not empty."""
    for name in ("CLIP.AVI", "run/Two.Mp4", "one.mcap", "NOTES.TXT", "three.mcap.partial"):
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"x")
    found = expand_inputs([tmp_path], ("*.mcap", "*.avi", "*.mp4"))
    assert found == sorted(
        (tmp_path / name).resolve() for name in ("CLIP.AVI", "one.mcap", "run/Two.Mp4")
    )


def test_missing_and_unknown_urls_are_one_message(logs: Path) -> None:
    with pytest.raises(StorageError, match="does not exist"):
        expand_url(f"file://{logs}/missing/", PATTERNS)
    with pytest.raises(StorageError, match="does not exist"), staged(f"file://{logs}/missing.mcap"):
        pass
    with pytest.raises(ProcessingError, match="unknown storage scheme 'nosuch'"):
        expand_inputs(["nosuch://bucket/x"], PATTERNS)


def test_engine_choice_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ProcessingError, match="unknown engine 'spark'"):
        make_engine("spark", 2)
    with pytest.raises(ProcessingError, match="--ray-address needs --engine ray"):
        make_engine("local", 2, "auto")
    with pytest.raises(ProcessingError, match="at least 1"):
        LocalEngine(0)
    monkeypatch.setitem(sys.modules, "ray", None)  # as where the extra is not installed
    with pytest.raises(ProcessingError, match=r"pip install 'visclab\[cluster\]'"):
        make_engine("ray", 2)


@pytest.mark.parametrize(
    "url", ["ftp://x/y.mcap", "http://127.0.0.1:9/y.mcap", "sftp://x/y/", "FTP://x/y.mcap"]
)
def test_schemes_other_than_file_and_s3_are_refused_before_any_connection(url: str) -> None:
    """fsspec serves ftp, http, sftp… too, and their filesystems connect as they are made
    (a DNS error or a refused connection was a traceback)."""
    wanted = f"unknown storage scheme {url.split('://')[0].lower()!r}"
    with pytest.raises(StorageError, match=wanted):
        expand_url(url, PATTERNS)
    with pytest.raises(StorageError, match=wanted), staged(url):
        pass
    with pytest.raises(StorageError, match=wanted):
        url_sha256(url)
    with pytest.raises(ProcessingError, match=wanted):
        expand_inputs([url], PATTERNS)


def test_an_upper_case_file_scheme_is_a_file_url(logs: Path) -> None:
    assert expand_url(f"FILE://{logs}/c", PATTERNS) == [f"file://{logs}/c/three.mcap"]


def test_an_unreachable_storage_server_is_one_message(monkeypatch: pytest.MonkeyPatch) -> None:
    """A closed port on this machine: connection refused, on listing and on reading.
    s3fs caches its filesystems by their arguments, not the environment: the cache is
    cleared on both sides, or a later test's S3 would reach this closed port."""
    s3fs = pytest.importorskip("s3fs")
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "test")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "test")
    monkeypatch.setenv("AWS_ENDPOINT_URL", "http://127.0.0.1:9")
    monkeypatch.setenv("AWS_MAX_ATTEMPTS", "1")
    url = "s3://bucket/sessions/a.mcap"
    s3fs.S3FileSystem.clear_instance_cache()
    try:
        with pytest.raises(StorageError, match="cannot reach the storage server"):
            expand_url(url, PATTERNS)
        with pytest.raises(StorageError, match="cannot reach the storage server"), staged(url):
            pass
    finally:
        s3fs.S3FileSystem.clear_instance_cache()


def test_info_and_build_of_an_ftp_url_are_one_message(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from visclab.cli import app
    from visclab.errors import VisclabError

    for command in (
        ["info", "ftp://x/y.mcap"],
        ["build-dataset", "ftp://x/y.mcap", "--out", str(tmp_path / "ds")],
    ):
        result = CliRunner().invoke(app, command)
        assert isinstance(result.exception, VisclabError), result.output
        assert "unknown storage scheme 'ftp'" in str(result.exception)
    assert not (tmp_path / "ds").exists()
