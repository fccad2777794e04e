"""The dataset manifest as a validated record: edited or damaged manifests and frames give
one clear message naming the file, the field and the value (never a traceback), writes
follow the umask, and the frames carry a per-video digest."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from visclab.cli import app
from visclab.formats.dataset_manifest import parse_manifest
from visclab.formats.errors import FormatError
from visclab.processing import DatasetStore, ProcessingConfig, ProcessingError, VideoEntry
from visclab.processing.store import write_store

runner = CliRunner()
CLASSES = ("water", "oil")


def _write(out: Path, per_class: int = 3, encoding: str = "packbits") -> DatasetStore:
    config = ProcessingConfig(frames=20, window=12, height=8, width=16)
    rng = np.random.default_rng(0)
    entries, clips = [], []
    for c, name in enumerate(CLASSES):
        for r in range(per_class):
            entries.append(
                VideoEntry(
                    id=f"{name}_{r}",
                    sample=name,
                    fluid_class=name,
                    viscosity_cp=float(c + 1),
                    source=f"/data/{name}_{r}.mcap",
                    sha256="0" * 64,
                )
            )
            clips.append(rng.integers(0, 2, (20, 8, 16), np.uint8))
    return write_store(out, entries, clips, config, test_fraction=0.34, encoding=encoding)


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    _write(tmp_path / "ds")
    return tmp_path / "ds"


def _edit(path: Path, change) -> None:
    manifest = json.loads((path / "manifest.json").read_text())
    change(manifest)
    (path / "manifest.json").write_text(json.dumps(manifest))


def _set(field: str, value):
    def change(manifest: dict) -> None:
        manifest["videos"][1][field] = value

    return change


def _shrink_classes(manifest: dict) -> None:
    manifest["classes"] = manifest["classes"][:1]


EDITS = [
    ("frame_offset", _set("frame_offset", 10_000), "frame_offset"),
    ("frame_count", _set("frame_count", 3), "frame_count"),
    ("negative offset", _set("frame_offset", -1), "frame_offset"),
    ("viscosity 'thick'", _set("viscosity_cp", "thick"), "viscosity_cp"),
    ("viscosity -5", _set("viscosity_cp", -5.0), "viscosity_cp"),
    ("unknown class", _set("fluid_class", "lava"), "classes"),
    ("shrunk classes", _shrink_classes, "classes"),
    ("unknown split", _set("split", "holdout"), "split"),
    ("fold without folds", _set("fold", 3), "fold"),
    ("string count", _set("frame_count", "20"), "frame_count"),
    ("frames_file absolute", lambda m: m.update(frames_file="/etc/passwd"), "frames_file"),
    ("frames_file outside", lambda m: m.update(frames_file="../other/frames.npy"), "frames_file"),
    ("duplicate id", lambda m: m["videos"][1].update(id=m["videos"][0]["id"]), "id"),
    ("videos not a list", lambda m: m.update(videos={"a": 1}), "videos"),
    ("details not a record", _set("details", [1, 2]), "details"),
    ("unknown detail", lambda m: m["videos"][0]["details"].update(colour="red"), "colour"),
    ("push end method", lambda m: m["videos"][0]["details"].update(push_end_method="x"), "push"),
    ("concentration 140 %", _set("details", {"concentration_percent": 140}), "concentration"),
    ("motion of 4 spans", _set("surface_motion_percent", [1.0, 2.0, 3.0, 4.0]), "surface_motion"),
    ("negative motion", _set("surface_motion_percent", [1, 2, 3, 4, -0.5]), "surface_motion"),
    ("motion not a list", _set("surface_motion_percent", "lively"), "surface_motion"),
    ("unknown motion measure", _set("surface_motion_measure", "tilt"), "surface_motion_measure"),
]


@pytest.mark.parametrize(("what", "change", "field"), EDITS, ids=[e[0] for e in EDITS])
def test_edited_manifest_is_one_clear_error(dataset: Path, what, change, field) -> None:
    _edit(dataset, change)
    with pytest.raises(FormatError) as caught:
        DatasetStore.open(dataset)
    message = str(caught.value)
    assert str(dataset / "manifest.json") in message and field in message, message
    result = runner.invoke(app, ["dataset", "info", str(dataset)])
    assert result.exit_code != 0 and isinstance(result.exception, FormatError)


def test_nan_anywhere_is_refused(dataset: Path) -> None:
    text = (dataset / "manifest.json").read_text()
    (dataset / "manifest.json").write_text(
        text.replace('"viscosity_cp": 1.0', '"viscosity_cp": NaN')
    )
    with pytest.raises(FormatError, match="non-finite"):
        DatasetStore.open(dataset)


def test_frames_file_symlink_out_of_the_folder_is_refused(tmp_path: Path) -> None:
    other = _write(tmp_path / "other").path
    ds = _write(tmp_path / "ds").path
    (ds / "frames.npy").unlink()
    (ds / "frames.npy").symlink_to(other / "frames.npy")
    with pytest.raises(FormatError, match="outside the dataset folder"):
        DatasetStore.open(ds)


def test_info_and_train_on_an_edited_manifest_no_traceback(dataset: Path, tmp_path: Path) -> None:
    _edit(dataset, _set("viscosity_cp", "thick"))
    visclab = Path(sys.executable).with_name("visclab")
    for command in (
        ["dataset", "info", str(dataset)],
        ["train", "autoencoder", str(dataset), "--out", str(tmp_path / "run"), "--epochs", "1"],
    ):
        proc = subprocess.run([str(visclab), *command], capture_output=True, text=True, check=False)
        assert proc.returncode == 1, proc.stderr
        assert "Traceback" not in proc.stderr
        assert "viscosity_cp" in proc.stderr and "'thick'" in proc.stderr


@pytest.mark.parametrize("encoding", ["packbits", "uint8"])
def test_damaged_frames_are_found(tmp_path: Path, encoding: str) -> None:
    ds = _write(tmp_path / "ds", encoding=encoding).path
    manifest = json.loads((ds / "manifest.json").read_text())
    assert all(len(v["frames_sha256"]) == 64 for v in manifest["videos"])
    data = bytearray((ds / "frames.npy").read_bytes())
    data[-100:-60] = bytes(255 - b for b in data[-100:-60])  # flip bytes of the last video
    (ds / "frames.npy").write_bytes(bytes(data))
    result = runner.invoke(app, ["dataset", "info", str(ds)])
    assert result.exit_code == 0 and "not verified" in " ".join(result.output.split())
    result = runner.invoke(app, ["dataset", "info", str(ds), "--verify"])
    assert isinstance(result.exception, ProcessingError)
    assert "oil_2" in str(result.exception) and "damaged" in str(result.exception)
    with pytest.raises(ProcessingError, match="oil_2"):
        DatasetStore.open(ds)  # what training and --reuse do


def test_verify_passes_and_frames_without_digests_are_refused(dataset: Path) -> None:
    """Issue 38 item 6: with every ``frames_sha256`` removed and ``frames.npy`` damaged,
    ``--verify`` exited 0 ("predates per-video digests") and training ran on the damage.
    Frames that cannot be checked are now refused where they are used (training, --reuse,
    --verify); a plain ``dataset info`` still reads the manifest and says so."""
    result = runner.invoke(app, ["dataset", "info", str(dataset), "--verify"])
    assert result.exit_code == 0 and "6 match" in " ".join(result.output.split())

    def drop_digests(manifest: dict) -> None:
        for video in manifest["videos"]:
            del video["frames_sha256"]

    _edit(dataset, drop_digests)
    data = bytearray((dataset / "frames.npy").read_bytes())
    data[-100:-60] = bytes(255 - b for b in data[-100:-60])
    (dataset / "frames.npy").write_bytes(bytes(data))
    assert not DatasetStore.open(dataset, verify=False).frames_verified
    with pytest.raises(ProcessingError, match=r"no frames_sha256.*cannot be checked"):
        DatasetStore.open(dataset)  # what training and --reuse do
    result = runner.invoke(app, ["dataset", "info", str(dataset), "--verify"])
    assert isinstance(result.exception, ProcessingError), result.output
    result = runner.invoke(app, ["dataset", "info", str(dataset)])
    assert result.exit_code == 0 and "not verified" in " ".join(result.output.split())


def test_a_video_copied_under_a_new_id_into_the_test_split_is_refused(dataset: Path) -> None:
    """Issue 38 item 6: a train video copied under a new id into the test split passed
    ``--verify``; overlapping frame ranges were not checked (train data leaking to test)."""

    def leak(manifest: dict) -> None:
        train = next(v for v in manifest["videos"] if v["split"] == "train")
        manifest["videos"].append({**train, "id": "leak", "split": "test"})

    _edit(dataset, leak)
    result = runner.invoke(app, ["dataset", "info", str(dataset), "--verify"])
    assert isinstance(result.exception, FormatError), result.output
    assert "overlap" in str(result.exception) and "leak" in str(result.exception)


def test_a_config_hash_that_is_not_its_configs_is_refused(dataset: Path) -> None:
    """Issue 38 item 6: ``config_hash`` was never compared with ``config``."""
    _edit(dataset, lambda manifest: manifest["config"].update(offset_frames=7))
    with pytest.raises(ProcessingError, match="config_hash"):
        DatasetStore.open(dataset)


def test_modes_follow_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        ds = _write(tmp_path / "ds").path
        from visclab.processing import resplit

        resplit(ds, test_fraction=0.5, seed=3)
    finally:
        os.umask(old)
    assert ds.stat().st_mode & 0o777 == 0o755
    for name in ("manifest.json", "frames.npy", "build.json"):
        assert (ds / name).stat().st_mode & 0o777 == 0o644, name


def test_build_out_on_read_only_disk_fails_before_the_work(read_only, small_disk, tmp_path) -> None:
    disk = read_only(small_disk(1 << 20))
    log = tmp_path / "a.mcap"
    log.write_bytes(b"not processed")  # the check comes first: nothing is read
    result = runner.invoke(app, ["build-dataset", str(log), "--out", str(disk / "ds")])
    assert isinstance(result.exception, ProcessingError), result.output
    assert "read-only" in str(result.exception)
    assert "processing logs" not in result.output


def test_force_hint_agrees_with_the_target(tmp_path: Path) -> None:
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("keep")
    with pytest.raises(ProcessingError) as caught:
        _write(tmp_path / "notes")
    assert "pass --force" not in str(caught.value)
    assert "not a visclab dataset" in str(caught.value)


@st.composite
def _edits(draw):
    leaf = st.one_of(
        st.sampled_from(["train", "val", "test", "water", "oil", "frames.npy", "logs"]),
        st.integers(0, 130),
        st.floats(0, 1),
        st.none(),
        st.booleans(),
        st.integers(-(10**6), 10**6),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
        st.lists(st.integers(-5, 50), max_size=3),
        st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4, max_size=6),
    )
    fields = [
        "frame_offset",
        "frame_count",
        "viscosity_cp",
        "split",
        "fold",
        "fluid_class",
        "id",
        "source_size",
        "crop_box",
        "fluid_kept_fraction",
        "details",
        "frames_sha256",
        "surface_motion_percent",
        "surface_motion_measure",
    ]
    top = ["classes", "frames_total", "window", "frame_shape", "frames_file", "split", "kind"]
    picks = draw(
        st.lists(
            st.tuples(st.sampled_from(fields + top), st.integers(0, 5), leaf),
            min_size=1,
            max_size=4,
        )
    )
    return picks


_BASE: dict[str, Path] = {}


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(edits=_edits())
def test_arbitrary_edits_give_a_dataset_or_one_processing_error(tmp_path: Path, edits) -> None:
    """Edited manifests beside real frames: opening (and describing) the dataset gives a
    working store, or one FormatError (the record) or ProcessingError (the store) naming
    the manifest, never another exception."""
    from visclab.processing.info import dataset_info

    if "folder" not in _BASE:
        _BASE["folder"] = _write(tmp_path / "base").path
    folder = _BASE["folder"]
    original = (folder / "manifest.json").read_text()
    manifest = json.loads(original)
    for name, index, value in edits:
        if name in manifest and name != "videos":
            manifest[name] = value
        else:
            manifest["videos"][index % len(manifest["videos"])][name] = value
    text = json.dumps(manifest)  # NaN / Infinity become JSON tokens, as an editor could write
    try:
        record = parse_manifest(folder / "manifest.json", text)
    except FormatError as error:
        assert "manifest.json" in str(error)
        return
    assert record.dumps()  # a valid record always saves
    (folder / "manifest.json").write_text(text)
    try:
        store = DatasetStore.open(folder)
        info = dataset_info(store)
        assert info["videos"] == len(store.videos)
        for i in range(len(store)):
            assert store.windows(i).shape[0] == store.window_count(i) > 0
    except (FormatError, ProcessingError) as error:
        assert str(folder) in str(error)
    finally:
        (folder / "manifest.json").write_text(original)


def test_inputs_that_are_symlink_loops_are_named_so(tmp_path: Path) -> None:
    (tmp_path / "a.mcap").symlink_to(tmp_path / "b.mcap")
    (tmp_path / "b.mcap").symlink_to(tmp_path / "a.mcap")
    result = runner.invoke(
        app, ["build-dataset", str(tmp_path / "a.mcap"), "--out", str(tmp_path / "d")]
    )
    assert isinstance(result.exception, ProcessingError)
    assert "symlink loop" in str(result.exception)


def test_train_refuses_damaged_frames_with_one_message(dataset: Path, tmp_path: Path) -> None:
    data = bytearray((dataset / "frames.npy").read_bytes())
    data[-50:] = bytes(255 - b for b in data[-50:])
    (dataset / "frames.npy").write_bytes(bytes(data))
    visclab = Path(sys.executable).with_name("visclab")
    proc = subprocess.run(
        [str(visclab), "train", "autoencoder", str(dataset), "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "do not match their sha256" in proc.stderr and not (tmp_path / "run").exists()


def test_an_empty_frames_file_is_one_message_for_every_reader(
    dataset: Path, tmp_path: Path
) -> None:
    """np.load raises a bare EOFError there, which click would take for Ctrl-D ("Aborted.")."""
    (dataset / "frames.npy").write_bytes(b"")
    log = tmp_path / "a.mcap"
    log.write_bytes(b"not read: --reuse is opened first")
    wanted = f"cannot read the frames of {dataset}: frames.npy is an empty file; rebuild it"
    for command in (
        ["dataset", "info", str(dataset)],
        ["dataset", "split", str(dataset)],
        ["build-dataset", str(log), "--out", str(tmp_path / "d"), "--reuse", str(dataset)],
    ):
        result = runner.invoke(app, command)
        assert isinstance(result.exception, ProcessingError), (command, result.output)
        assert str(result.exception) == wanted
    visclab = Path(sys.executable).with_name("visclab")
    train = ["train", "autoencoder", str(dataset), "--out", str(tmp_path / "run")]
    proc = subprocess.run([str(visclab), *train], capture_output=True, text=True, check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert wanted in " ".join(proc.stderr.split()) and "Aborted" not in proc.stderr
    assert not (tmp_path / "d").exists() and not (tmp_path / "run").exists()
