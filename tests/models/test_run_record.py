"""A run's config.json as a validated record: edited configs give one ModelError naming
the file, the field and the value; unwritable --out and a full disk give one message."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from visclab.models import ModelError
from visclab.models.run import Run

VISCLAB = Path(sys.executable).with_name("visclab")


def _visclab(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(VISCLAB), *args], capture_output=True, text=True, check=False)


def _edited(run: Path, tmp_path: Path, change) -> Path:
    copy = tmp_path / "edited"
    shutil.copytree(run, copy)
    config = json.loads((copy / "config.json").read_text())
    change(config)
    (copy / "config.json").write_text(json.dumps(config))
    return copy


EDITS = [
    ("input_shape", lambda c: c.update(input_shape=[12, "40", 100])),
    ("classes", lambda c: c["dataset"].update(classes=[])),
    ("fold", lambda c: c["autoencoder"]["training"].update(fold=-1)),
    ("files", lambda c: c["files"].update({"autoencoder.safetensors": "not-a-digest"})),
    ("architecture", lambda c: c.update(architecture={"channels": "many"})),
    ("c", lambda c: c["classifier"].update(c=-1.0)),
]


@pytest.mark.parametrize(("field", "change"), EDITS, ids=[e[0] for e in EDITS])
def test_edited_run_config_is_one_model_error(class_run: Path, tmp_path: Path, field, change):
    edited = _edited(class_run, tmp_path, change)
    with pytest.raises(ModelError) as caught:
        Run.open(edited)
    assert str(edited / "config.json") in str(caught.value) and field in str(caught.value)


def test_predict_with_an_edited_config_no_traceback(class_run: Path, tmp_path: Path) -> None:
    edited = _edited(class_run, tmp_path, lambda c: c.update(input_shape=[12, 16]))
    proc = _visclab("predict", str(edited), str(tmp_path))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "input_shape" in proc.stderr


def test_train_out_read_only_fails_before_training(class_dataset: Path, read_only, small_disk):
    disk = read_only(small_disk(1 << 20))
    proc = _visclab(
        "train", "autoencoder", str(class_dataset), "--out", str(disk / "run"), "--epochs", "1"
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "read-only" in proc.stderr and "epoch" not in proc.stdout


def test_full_disk_while_saving_weights_is_one_message(class_dataset: Path, small_disk) -> None:
    disk = small_disk(64 * 1024)  # room for config.json, not for the weights
    proc = _visclab(
        "train",
        "autoencoder",
        str(class_dataset),
        "--out",
        str(disk / "run"),
        "--epochs",
        "1",
        "--window-stride",
        "6",
        "--threads",
        "1",
        "--device",
        "cpu",
        "--quiet",
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "disk full" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


_LEAF = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.lists(st.integers(-3, 30), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)
_PATHS = [
    ("input_shape",),
    ("architecture",),
    ("architecture", "latent_dim"),
    ("architecture", "channels"),
    ("dataset",),
    ("dataset", "classes"),
    ("dataset", "config"),
    ("dataset", "kind"),
    ("files",),
    ("autoencoder", "training"),
    ("autoencoder", "training", "fold"),
    ("autoencoder", "best_epoch"),
    ("classifier",),
    ("classifier", "c"),
    ("regressors",),
    ("evaluation",),
    ("format_version",),
]
_BASE: dict[str, str] = {}


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(edits=st.lists(st.tuples(st.sampled_from(_PATHS), _LEAF), min_size=1, max_size=3))
def test_arbitrary_config_edits_give_a_run_or_one_model_error(
    class_run: Path, tmp_path: Path, edits
) -> None:
    if "text" not in _BASE:
        _BASE["text"] = (class_run / "config.json").read_text()
    config = json.loads(_BASE["text"])
    for path, value in edits:
        target = config
        for key in path[:-1]:
            if not isinstance(target.get(key), dict):
                target[key] = {}
            target = target[key]
        target[path[-1]] = value
    folder = tmp_path / "run"
    folder.mkdir(exist_ok=True)
    (folder / "config.json").write_text(json.dumps(config))
    try:
        run = Run.open(folder)
    except ModelError as error:
        assert "config.json" in str(error)
    else:
        record = run.record
        assert record.input_shape and run.arch.latent_dim >= 1
        run.processing_config() if isinstance(record.dataset.config, dict) else None


def test_predict_says_what_is_wrong_with_the_source(class_run: Path, tmp_path: Path) -> None:
    from visclab.models import predict

    with pytest.raises(ModelError, match="is a folder"):
        predict(class_run, tmp_path, device="cpu")
    (tmp_path / "a.mcap").symlink_to(tmp_path / "b.mcap")
    (tmp_path / "b.mcap").symlink_to(tmp_path / "a.mcap")
    with pytest.raises(ModelError, match="symlink loop"):
        predict(class_run, tmp_path / "a.mcap", device="cpu")
    (tmp_path / "gone.mcap").symlink_to(tmp_path / "nowhere.mcap")
    with pytest.raises(ModelError, match="broken symlink"):
        predict(class_run, tmp_path / "gone.mcap", device="cpu")
    with pytest.raises(ModelError, match="does not exist"):
        predict(class_run, tmp_path / "missing.mcap", device="cpu")


EDITED_STATES = [
    ("epochs_done", lambda s: s.update(epochs_done="3")),
    ("best_epoch", lambda s: s.update(best_epoch=-5)),
    ("train_s", lambda s: s.update(train_s=-1.0)),
    ("history", lambda s: s.update(history=[{"val_loss": "low"}])),
    ("surprise", lambda s: s.update(surprise=1)),
]


@pytest.mark.parametrize(("field", "change"), EDITED_STATES, ids=[e[0] for e in EDITED_STATES])
def test_resume_from_an_edited_train_state_is_one_message(
    class_run: Path, tmp_path: Path, field, change
) -> None:
    copy = tmp_path / "run"
    shutil.copytree(class_run, copy)
    state_file = copy / "train-state-autoencoder.json"
    state = json.loads(state_file.read_text())
    change(state)
    state_file.write_text(json.dumps(state))
    proc = _visclab(
        "train",
        "autoencoder",
        str(Run.open(copy).dataset_path),
        "--out",
        str(copy),
        "--resume",
        "--epochs",
        "1",
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert str(state_file) in proc.stderr and field in proc.stderr and "--force" in proc.stderr


def test_a_training_that_assigns_an_invalid_value_cannot_save_it(class_run: Path, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(class_run, copy)
    before = (copy / "config.json").read_bytes()
    run = Run.open(copy)
    run.record.autoencoder.best_val_mse = float("nan")
    with pytest.raises(ModelError, match="best_val_mse"):
        run.save()
    assert (copy / "config.json").read_bytes() == before


# -- a new run folder: everything checked first; --force replaces only a run -------------


def _train(dataset: Path, out: Path, tiny_config, tiny_arch, **options) -> Path:
    from visclab.models import train_autoencoder

    force = options.pop("force", False)
    return train_autoencoder(
        dataset,
        out,
        tiny_config(epochs=1, window_stride=6, **options),
        arch=tiny_arch,
        force=force,
        show_progress=False,
    )


def test_a_run_that_fails_its_checks_leaves_no_folder_and_a_retry_works(
    class_dataset: Path, tmp_path: Path, tiny_config, tiny_arch
) -> None:
    out = tmp_path / "runs" / "a"
    with pytest.raises(ModelError, match="no folds"):
        _train(class_dataset, out, tiny_config, tiny_arch, fold=99)
    assert not out.exists()
    assert Run.open(_train(class_dataset, out, tiny_config, tiny_arch)).has(
        "autoencoder.safetensors"
    )


def test_a_cuda_run_without_a_gpu_leaves_no_folder(
    class_dataset: Path, tmp_path: Path, tiny_config, tiny_arch
) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA GPU")
    out = tmp_path / "gpu"
    with pytest.raises(ModelError, match="no CUDA GPU"):
        _train(class_dataset, out, tiny_config, tiny_arch, device="cuda")
    assert not out.exists()


def test_a_failed_run_never_removes_a_folder_that_was_there(
    class_dataset: Path, tmp_path: Path, tiny_config, tiny_arch
) -> None:
    from visclab.models.autoencoder_training import removed_on_failure

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ModelError):
        _train(class_dataset, empty, tiny_config, tiny_arch, fold=99)
    assert empty.is_dir()
    made = tmp_path / "made"
    with pytest.raises(KeyboardInterrupt), removed_on_failure(made):
        made.mkdir()
        raise KeyboardInterrupt
    assert not made.exists()
    with pytest.raises(OSError), removed_on_failure(empty):
        (empty / "config.json").write_text("{}")
        raise OSError("disk")
    assert empty.is_dir()


def test_force_never_writes_a_run_into_a_folder_that_is_not_a_run(
    class_dataset: Path, tmp_path: Path, tiny_config, tiny_arch
) -> None:
    session = tmp_path / "sessions" / "s1"
    session.mkdir(parents=True)
    (session / "session.json").write_text('{"format": "visclab.session"}')
    dataset = tmp_path / "dataset"
    shutil.copytree(class_dataset, dataset)
    before = {p: p.read_bytes() for p in [*session.rglob("*"), *dataset.rglob("*")]}
    for folder in (session, dataset):
        for force in (False, True):
            with pytest.raises(ModelError, match="is not a run folder"):
                _train(class_dataset, folder, tiny_config, tiny_arch, force=force)
    with pytest.raises(ModelError, match="is not a folder"):
        _train(class_dataset, session / "session.json", tiny_config, tiny_arch, force=True)
    assert {p: p.read_bytes() for p in [*session.rglob("*"), *dataset.rglob("*")]} == before


def test_force_on_a_run_removes_the_outputs_it_replaces(
    class_run: Path, class_dataset: Path, tmp_path: Path, tiny_config, tiny_arch
) -> None:
    from visclab.models import evaluate

    old = tmp_path / "run"
    shutil.copytree(class_run, old)
    evaluate(old, device="cpu", num_threads=1, window_stride=4)
    (old / "notes.txt").write_text("mine")
    assert (old / "classifier.safetensors").is_file() and (old / "plots").is_dir()
    with pytest.raises(ModelError, match=r"already exists.*--force"):
        _train(class_dataset, old, tiny_config, tiny_arch)
    _train(class_dataset, old, tiny_config, tiny_arch, force=True)
    names = sorted(p.name for p in old.iterdir())
    assert "classifier.safetensors" not in names and "report.md" not in names
    assert "plots" not in names and "metrics-classifier.csv" not in names
    assert "notes.txt" in names and (old / "notes.txt").read_text() == "mine"
    record = Run.open(old).record
    assert record.classifier is None and record.evaluation is None
    assert set(record.files) == {n for n in names if n.endswith(".safetensors")}
