"""Every record read from disk goes through one strict, bounded reader (issue 38 items 7,
8, 10 and 13): deep nesting, binary files, duplicate keys, non-text keys, non-finite and
out-of-range numbers and oversized files are one message of the record's own error."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from visclab.collection import load_protocol, record_session
from visclab.collection.session import SessionOptions
from visclab.documents import MAX_DEPTH, DocumentError, load_json, load_yaml
from visclab.formats.build_config import load_config
from visclab.formats.dataset_manifest import load_manifest
from visclab.formats.errors import FormatError
from visclab.formats.session_record import SessionManifest, SessionManifestError
from visclab.processing.errors import ProcessingError
from visclab.processing.labels import _read_mapping
from visclab.qa.errors import QaError
from visclab.qa.limits_file import load_limits

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "protocols" / "smoke.yaml"
DEEP = "[" * 200_000 + "]" * 200_000
BINARY = bytes(range(256)) * 4


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("docs")
    record_session(
        SMOKE,
        SessionOptions(
            out=out,
            fast=True,
            yes=True,
            resolution=(160, 120),
            session_id="s",
            only=["water"],
            repetitions=1,
            console=Console(file=io.StringIO()),
        ),
    )
    return out / "s"


def _written(tmp_path: Path, name: str, content: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


def test_a_deep_session_json_is_one_message(session: Path, tmp_path: Path) -> None:
    copy = tmp_path / "s"
    shutil.copytree(session, copy)
    (copy / "session.json").write_text(DEEP)
    with pytest.raises(SessionManifestError, match=r"nested .* deep"):
        SessionManifest.load(copy)


def test_a_deep_dataset_manifest_is_one_message(tmp_path: Path) -> None:
    _written(tmp_path, "manifest.json", DEEP)
    with pytest.raises(FormatError, match=r"nested .* deep"):
        load_manifest(tmp_path)


def test_a_deep_run_config_is_one_message(tmp_path: Path) -> None:
    from visclab.models.errors import ModelError
    from visclab.models.run import Run

    _written(tmp_path, "config.json", DEEP)
    with pytest.raises(ModelError, match=r"nested .* deep"):
        Run.open(tmp_path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (DEEP, "nested .* deep"),
        (SMOKE.read_text() + "\nsamples:\n  - name: oil\n    fluid: water\n", "'samples'.*twice"),
        ("#" * (2 << 20) + "\n" + SMOKE.read_text(), "more than the 1,048,576 allowed"),
    ],
    ids=["deep", "two samples blocks", "30 MB of comments"],
)
def test_a_hostile_protocol_is_one_message(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(FormatError, match=message):
        load_protocol(_written(tmp_path, "p.yaml", text))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (BINARY, "not UTF-8 text"),
        ("1: 2\n", "key 1 .* not text"),
        ("pixels_per_cm: 1.0e+308\nscale_reference_width_px: 640\n", "pixels_per_cm"),
        ("bottle_length_cm: .inf\n", "field bottle_length_cm = inf: a non-finite number"),
        ("frames: 150\nframes: 151\n", "'frames'.*twice"),
        (DEEP, "nested .* deep"),
    ],
    ids=["binary", "int key", "1e308 scale", "inf bottle", "duplicate", "deep"],
)
def test_a_hostile_processing_config_is_one_message(
    tmp_path: Path, content: str | bytes, message: str
) -> None:
    with pytest.raises(FormatError, match=message):
        load_config(_written(tmp_path, "c.yaml", content))


def test_a_binary_label_file_is_one_message(tmp_path: Path) -> None:
    with pytest.raises(ProcessingError, match="not UTF-8 text"):
        _read_mapping(_written(tmp_path, "labels.yaml", BINARY))


def test_qa_limits_given_twice_are_one_message(tmp_path: Path) -> None:
    text = "push_displacement_tolerance_m: 0.05\npush_displacement_tolerance_m: 0.5\n"
    with pytest.raises(QaError, match="twice"):
        load_limits(_written(tmp_path, "limits.yaml", text))


def test_an_infinite_bottle_length_never_writes_a_dataset_it_cannot_open(tmp_path: Path) -> None:
    """Issue 38 item 8: ``bottle_length_cm: .inf`` wrote a manifest holding ``null``."""
    from visclab.processing import ProcessingConfig

    with pytest.raises(ValueError, match="finite"):
        ProcessingConfig(bottle_length_cm=float("inf"))


# -- the reader itself ---------------------------------------------------------------------

_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3)
    | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=12,
)  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(_json_values)
def test_strict_json_reads_what_json_writes(value: object) -> None:
    assert load_json(json.dumps(value)) == value


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="[]{}:,\"'- \n.ainfNa01#&*!|>", max_size=80))
def test_the_readers_never_raise_anything_but_their_errors(text: str) -> None:
    import yaml

    for load in (load_json, load_yaml):
        with contextlib.suppress(DocumentError, yaml.YAMLError):
            load(text)


def test_depth_is_bounded_at_max_depth() -> None:
    assert load_json("[" * MAX_DEPTH + "]" * MAX_DEPTH) is not None
    with pytest.raises(DocumentError):
        load_json("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1))
