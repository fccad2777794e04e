"""A fuzz of every CLI command's file inputs (issue 38; the one issue 12 left undone).

Each target is a command and the file it reads: a protocol, a processing config, QA
limits, a label file, ``session.json``, a dataset's ``manifest.json``, a run's
``config.json`` and an episode log. Each gets the failure modes the hostile runs found as
seeds (deep nesting, a binary file, a key twice, a non-text key, non-finite and huge
numbers, an oversized file, an empty file, NUL bytes), then hypothesis mutations of a
valid file (cut, a byte flipped, a hostile snippet inserted). The property: the command
ends with its own one-line error (a ``VisclabError``) or a usage error, or succeeds —
never any other exception (a traceback), and never writing over the input.
"""

from __future__ import annotations

import io
import json
import shutil
import tempfile
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rich.console import Console
from typer.testing import CliRunner

from visclab.cli import app
from visclab.collection import record_session
from visclab.collection.session import SessionOptions
from visclab.errors import VisclabError

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "protocols" / "smoke.yaml"

SEEDS: dict[str, bytes] = {
    "deep": b"[" * 200_000 + b"]" * 200_000,
    "deep mapping": b"a: " + b"{b: " * 5_000 + b"1" + b"}" * 5_000 + b"\n",
    "binary": bytes(range(256)) * 8,
    "int key": b"1: 2\n",
    "inf": b"x: .inf\nbottle_length_cm: .inf\n",
    "huge number": b"pixels_per_cm: 1.0e+308\nscale_reference_width_px: 640\n",
    "oversized": b"#" * (1 << 21) + b"\n",
    "empty": b"",
    "nul": b"\x00" * 64,
    "json nan": b'{"format": NaN}',
}
SNIPPETS = [b"[[[[[[[[", b"{", b"\x00", b": .inf", b"\n  - ", b"\xff\xfe", b"'", b"&a *a", b"1e999"]


@dataclass(frozen=True)
class Target:
    """A command reading ``file`` (relative to a fresh copy of ``base``)."""

    name: str
    file: str
    args: Callable[[Path], list[str]]  # the command line, given the copy's folder
    updates_it: bool = False  # the file is the command's own record (a resume's session.json)


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One folder per target holding valid inputs, copied before each run."""
    from visclab.processing import ProcessingConfig, VideoEntry
    from visclab.processing.store import write_store

    root = tmp_path_factory.mktemp("fuzz")
    record_session(
        SMOKE,
        SessionOptions(
            out=root / "sessions",
            fast=True,
            yes=True,
            resolution=(160, 120),
            session_id="s",
            only=["water"],
            repetitions=1,
            console=Console(file=io.StringIO()),
        ),
    )
    log = root / "sessions" / "s" / "episodes" / "water_000.mcap"
    folders = {}
    for name in ("protocol", "config", "limits", "labels", "log"):
        folders[name] = root / name
        folders[name].mkdir()
        shutil.copy(log, folders[name] / "log.mcap")
    shutil.copy(SMOKE, folders["protocol"] / "p.yaml")
    (folders["config"] / "c.yaml").write_text("frames: 150\nwindow: 12\nqa: off\n")
    (folders["limits"] / "l.yaml").write_text("push_displacement_tolerance_m: 0.05\n")
    (folders["labels"] / "labels.yaml").write_text(
        "water_00: {fluid_class: water, viscosity_cp: 1.0}\n"
    )
    _mask_video(folders["labels"] / "water_00_Masks.avi")
    folders["session"] = root / "sessions"
    entries = [
        VideoEntry(id=f"v{i}", sample="w", fluid_class=c, viscosity_cp=1.0 + i,
                   source=f"/d/v{i}.mcap", sha256="0" * 64)
        for i, c in enumerate(["oil", "water"] * 2)
    ]  # fmt: skip
    rng = np.random.default_rng(0)
    clips = [rng.integers(0, 2, (20, 8, 16), np.uint8) for _ in entries]
    config = ProcessingConfig(frames=20, window=12, height=8, width=16)
    folders["dataset"] = root / "ds"
    write_store(folders["dataset"], entries, clips, config, test_fraction=0.25)
    folders["run"] = root / "run"
    folders["run"].mkdir()
    (folders["run"] / "config.json").write_text(
        json.dumps({"format": "visclab.run", "format_version": 1, "dataset": "ds"})
    )
    return folders


def _mask_video(path: Path, frames: int = 40) -> None:
    """A small binary mask video: a white band (the fluid) that sways."""
    import cv2

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (160, 120))
    for index in range(frames):
        image = np.zeros((120, 160, 3), np.uint8)
        image[60 + index % 5 : 90, 20:140] = 255
        writer.write(image)
    writer.release()


TARGETS = [
    Target("protocol", "p.yaml", lambda d: [
        "record", str(d / "p.yaml"), "--out", str(d / "out"), "--fast", "--yes",
        "--resolution", "160x120", "--only", "water", "--repetitions", "1"]),
    Target("config", "c.yaml", lambda d: [
        "build-dataset", str(d / "log.mcap"), "--out", str(d / "ds"), "--config",
        str(d / "c.yaml"), "--test-fraction", "0", "--val-fraction", "0"]),
    Target("limits", "l.yaml", lambda d: [
        "qa", str(d / "log.mcap"), "--limits", str(d / "l.yaml")]),
    Target("labels", "labels.yaml", lambda d: [
        "import-masks", str(d / "water_00_Masks.avi"), "--labels", str(d / "labels.yaml"),
        "--out", str(d / "ds")]),
    Target("session", "s/session.json", lambda d: ["sessions", "--out", str(d)]),
    Target("resume", "s/session.json", lambda d: [
        "record", str(SMOKE), "--out", str(d), "--resume", "s", "--fast", "--yes",
        "--only", "water", "--repetitions", "1"], updates_it=True),
    Target("dataset", "manifest.json", lambda d: ["dataset", "info", str(d), "--verify"]),
    Target("run", "config.json", lambda d: ["evaluate", str(d)]),
    Target("log", "log.mcap", lambda d: ["info", str(d / "log.mcap")]),
    Target("recover", "log.mcap", lambda d: [
        "recover", str(d / "log.mcap"), "-o", str(d / "r.mcap")]),
]  # fmt: skip
BASE_OF = {"resume": "session", "recover": "log"}


def _run(target: Target, bases: dict[str, Path], content: bytes | Callable[[bytes], bytes]) -> None:
    """Write ``content`` (or a change of the valid file) as the target's file, run the
    command, and check it ended with one message or succeeded."""
    with tempfile.TemporaryDirectory() as folder:
        copy = Path(folder) / "in"
        shutil.copytree(bases[BASE_OF.get(target.name, target.name)], copy)
        path = copy / target.file
        data = content(path.read_bytes()) if callable(content) else content
        path.write_bytes(data)
        result = CliRunner().invoke(app, target.args(copy))
        error = result.exception
        if error is not None and not isinstance(error, SystemExit | VisclabError):
            trace = "".join(traceback.format_exception(error))
            pytest.fail(f"{target.name}: {type(error).__name__} (a traceback):\n{trace}")
        assert target.updates_it or path.read_bytes() == data, "the input was written over"


@pytest.mark.parametrize("seed", list(SEEDS), ids=list(SEEDS))
@pytest.mark.parametrize("target", TARGETS, ids=[t.name for t in TARGETS])
def test_every_seed_is_one_message(bases: dict[str, Path], target: Target, seed: str) -> None:
    _run(target, bases, SEEDS[seed])


def test_a_key_given_twice_is_one_message(bases: dict[str, Path]) -> None:
    """The seed that needs the valid file: its first line given twice."""
    for target in TARGETS[:4]:
        _run(target, bases, lambda data: data.split(b"\n")[0] + b"\n" + data)


@st.composite
def _mutations(draw: st.DrawFn) -> Callable[[bytes], bytes]:
    kind = draw(st.sampled_from(["cut", "flip", "insert"]))
    where = draw(st.floats(0, 1))
    if kind == "flip":
        bit = draw(st.integers(0, 7))
        return lambda d: d if not d else _flip(d, min(int(where * len(d)), len(d) - 1), bit)
    snippet = draw(st.sampled_from(SNIPPETS))
    if kind == "cut":
        return lambda d: d[: int(where * len(d))]
    return lambda d: d[: int(where * len(d))] + snippet + d[int(where * len(d)) :]


def _flip(data: bytes, index: int, bit: int) -> bytes:
    return data[:index] + bytes([data[index] ^ (1 << bit)]) + data[index + 1 :]


@settings(
    max_examples=12,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(change=_mutations())
@pytest.mark.parametrize("target", TARGETS, ids=[t.name for t in TARGETS])
def test_a_damaged_input_is_one_message(
    bases: dict[str, Path], target: Target, change: Callable[[bytes], bytes]
) -> None:
    _run(target, bases, change)
