"""The run folder ``runs/<name>/`` and its ``config.json``.

``config.json`` is the index of a run: architecture and input shape, the dataset it was
trained on (path, processing config and its hash, class list), the input normalisation,
every training's config and outcome, and the sha256 of every weights file, which
:mod:`visclab.models.checkpoint` checks before loading.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import ValidationError

from visclab.documents import MANIFEST_MAX_BYTES, DocumentError, load_json, read_text
from visclab.formats.base import record_problem
from visclab.formats.errors import FormatError
from visclab.models.architecture import ArchitectureConfig
from visclab.models.errors import ModelError

if TYPE_CHECKING:
    import torch

    from visclab.models.architecture import Autoencoder, ViscosityRegressor
    from visclab.models.classifier import LatentClassifier
    from visclab.models.clip_head import ClipHead
    from visclab.models.targets import TargetNormalization
from visclab.atomic_file import FileWriteError, make_dirs, names_format, write_text_atomic
from visclab.formats.build_config import parse_config
from visclab.formats.run_config import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SCHEMES,
    RunConfig,
)
from visclab.models.architecture import Autoencoder, ViscosityRegressor
from visclab.models.checkpoint import load_module_state, load_tensors
from visclab.models.classifier import LatentClassifier
from visclab.models.clip_head import CLIP_HEAD_FILE, ClipHead
from visclab.models.targets import TargetNormalization

CONFIG_FILE = "config.json"

AUTOENCODER_FILE = "autoencoder.safetensors"

CLASSIFIER_FILE = "classifier.safetensors"


def autoencoder_file(epoch: int | None = None) -> str:
    """The best autoencoder's file, or the snapshot kept after ``epoch``."""
    return AUTOENCODER_FILE if epoch is None else f"autoencoder-epoch-{epoch}.safetensors"


RUN_OUTPUT_PATTERNS = (
    CONFIG_FILE,
    "*.safetensors",
    "metrics-*.csv",
    "train-state-*.json",
    "report.md",
    "plots/*.png",
    ".*.tmp",
    "plots/.*.tmp",
)

"""What a run folder's trainings and ``evaluate`` write (``.*.tmp``: the atomic writer's
leftovers): what ``--force`` removes, and nothing else."""


def regressor_file(scheme: str) -> str:
    return f"regressor-{scheme}.safetensors"


def check_scheme(scheme: str) -> str:
    """``scheme`` when it is one of :data:`SCHEMES`.

    Raises:
        ModelError: an unknown scheme, with the known ones.
    """
    if scheme not in SCHEMES:
        raise ModelError(f"unknown regression scheme {scheme!r}: use one of {', '.join(SCHEMES)}")
    return scheme


def is_run_folder(path: Path) -> bool:
    """``path/config.json`` is a visclab run config (valid or not: an edited one is ours)."""
    return names_format(path / CONFIG_FILE, FORMAT_NAME)


def check_new_run_folder(out: Path, force: bool) -> None:
    """Fail before any work when a new run may not be written at ``out``.

    A new run goes into a folder that does not exist or is empty; ``force`` also lets it
    replace a run folder, never anything else (a typo such as ``--out sessions/s1 --force``
    must not mix weights into recordings).

    Raises:
        ModelError: ``out`` is a file, a folder that is not a run, or a run without ``force``.
    """
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir():
        raise ModelError(f"--out {out} is not a folder: choose a run folder such as runs/NAME")
    if is_run_folder(out):
        if not force:
            raise ModelError(
                f"run folder {out} already exists: pass --resume to continue it, --force to "
                "replace it, or choose another --out"
            )
        return
    if any(out.iterdir()):
        raise ModelError(
            f"{out} exists and is not a run folder: not writing a run into it, even with "
            "--force; choose another --out"
        )


def remove_run_outputs(path: Path) -> None:
    """Remove what trainings and ``evaluate`` wrote in the run folder ``path``
    (:data:`RUN_OUTPUT_PATTERNS`); other files stay.

    Raises:
        ModelError: a file cannot be removed.
    """
    try:
        for pattern in RUN_OUTPUT_PATTERNS:
            for file in path.glob(pattern):
                if file.is_file() or file.is_symlink():
                    file.unlink()
        with contextlib.suppress(OSError):
            (path / "plots").rmdir()  # only when nothing else is in it
    except OSError as error:
        raise ModelError(
            f"cannot replace run {path}: {error.strerror or error} removing its old files"
        ) from None


class Run:
    """An opened (or new) run folder.

    ``record`` is the typed ``config.json`` (:class:`RunConfig`): readers use it, training
    updates its fields, and :meth:`save` validates it again and writes it atomically.
    """

    def __init__(self, path: Path, record: RunConfig) -> None:
        self.path = path
        self.record = record

    @classmethod
    def create(cls, path: Path, record: RunConfig) -> Run:
        try:
            make_dirs(path)
        except FileWriteError as error:
            raise ModelError(f"cannot create run {path}: {error}") from None
        run = cls(path, record)
        run.save()
        return run

    @classmethod
    def open(cls, path: Path | str) -> Run:
        """Open and validate ``path/config.json``.

        Raises:
            ModelError: not a run, unreadable, another format or version, or invalid (one
                message naming the file, the field and the value).
        """
        path = Path(path)
        config_path = path / CONFIG_FILE
        if not config_path.is_file():
            raise ModelError(
                f"{path} is not a run folder (no {CONFIG_FILE}): create one with "
                "`visclab train autoencoder DATASET --out runs/NAME`"
            )
        try:
            text = read_text(config_path, MANIFEST_MAX_BYTES)
            header = load_json(text, MANIFEST_MAX_BYTES)
        except (OSError, DocumentError) as error:
            raise ModelError(
                f"cannot read {config_path}: {error}; restore or retrain the run"
            ) from None
        if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
            raise ModelError(f"{config_path} is not a visclab run config")
        if header.get("format_version") != FORMAT_VERSION:
            raise ModelError(
                f"{config_path} has run format version {header.get('format_version')!r}; this "
                f"visclab reads version {FORMAT_VERSION}: retrain the run"
            )
        run = cls(path, validated_config(config_path, text))
        run.arch  # noqa: B018 - validates the architecture now, with its own message
        try:
            run.processing_config()
        except FormatError as error:
            raise ModelError(f"{config_path}: field dataset.config: {error}") from None
        return run

    def save(self) -> None:
        """Validate the record again (training assigns its fields) and write ``config.json``
        atomically (umask mode).

        Raises:
            ModelError: the record is invalid; FileWriteError: the folder is full or
                read-only (the old file is kept).
        """
        config_path = self.path / CONFIG_FILE
        self.record = validated_config(config_path, self.record)
        text = json.dumps(self.record.model_dump(mode="json"), indent=2, sort_keys=True) + "\n"
        write_text_atomic(config_path, text)

    # -- facts --------------------------------------------------------------------------
    @property
    def arch(self) -> ArchitectureConfig:
        try:
            return ArchitectureConfig.from_dict(self.record.architecture.model_dump())
        except ModelError as error:
            raise ModelError(f"{self.path / CONFIG_FILE}: {error}") from None
        except (KeyError, TypeError, ValueError, OverflowError) as error:
            raise ModelError(
                f"{self.path / CONFIG_FILE} has no valid architecture ({error}): retrain the run"
            ) from error

    @property
    def classes(self) -> list[str]:
        return list(self.record.dataset.classes)

    @property
    def dataset_path(self) -> Path:
        return Path(self.record.dataset.path)

    @property
    def fold(self) -> int | None:
        return self.record.autoencoder.training.fold

    def file(self, name: str) -> Path:
        return self.path / name

    def sha256(self, name: str) -> str | None:
        return self.record.files.get(name)

    def record_file(self, name: str, sha256: str) -> None:
        self.record.files[name] = sha256

    def forget_file(self, name: str) -> None:
        self.record.files.pop(name, None)

    def has(self, name: str) -> bool:
        return name in self.record.files and (self.path / name).is_file()

    def regressor_schemes(self) -> list[str]:
        return [s for s in SCHEMES if self.has(regressor_file(s))]

    def processing_config(self):  # -> ProcessingConfig (lazy import keeps this module light)

        return parse_config(self.record.dataset.config, source=str(self.path / CONFIG_FILE))

    # -- weights: the one place a run's models are loaded -------------------------------
    def autoencoder(
        self, device: torch.device | str = "cpu", *, epoch: int | None = None
    ) -> Autoencoder:
        """The run's best autoencoder (or the snapshot kept after ``epoch``), verified
        (:mod:`visclab.models.checkpoint`), eval mode."""

        name = self._kept_autoencoder_file(epoch)
        arch = self.arch
        path = self.file(name)
        tensors, _ = load_tensors(path, kind="autoencoder", arch=arch, sha256=self.sha256(name))
        model = Autoencoder(arch)
        load_module_state(model, tensors, path)
        return model.to(device).eval()

    def _kept_autoencoder_file(self, epoch: int | None) -> str:
        name = autoencoder_file(epoch)
        if epoch is not None and not self.has(name):
            raise ModelError(
                f"run {self.path} kept no autoencoder of epoch {epoch} ({name}): retrain "
                f"its autoencoder, then `visclab train clip-head {self.path}`"
            )
        return name

    def clip_head_epoch(self) -> int | None:
        """The epoch of the autoencoder snapshot the clip head was fitted on (None: the best
        checkpoint), checked to be the very file it read; load it with
        ``autoencoder(device, epoch=...)``.

        Raises:
            ModelError: no clip head, the snapshot is missing, or the file is not the one
                the head was fitted on (retrained since, or config.json edited).
        """
        record = self.record.clip_head
        if record is None:
            raise ModelError(
                f"run {self.path} has no clip head: run `visclab train clip-head {self.path}`"
            )
        name = self._kept_autoencoder_file(record.encoder_epoch)
        if record.autoencoder_sha256 is not None and record.autoencoder_sha256 != self.sha256(name):
            raise ModelError(
                f"run {self.path}'s clip head was fitted on another {name} than the run now "
                "holds (retrained since, or config.json edited): run "
                f"`visclab train clip-head {self.path}` again"
            )
        return record.encoder_epoch

    def classifier(self) -> LatentClassifier:
        """The latent classifier, verified."""
        if not self.has(CLASSIFIER_FILE):
            raise ModelError(
                f"run {self.path} has no classifier: run `visclab train classifier {self.path}`"
            )
        return LatentClassifier.load(
            self.file(CLASSIFIER_FILE),
            latent_dim=self.arch.latent_dim,
            sha256=self.sha256(CLASSIFIER_FILE),
        )

    @property
    def has_clip_head(self) -> bool:
        return self.has(CLIP_HEAD_FILE) and self.record.clip_head is not None

    def clip_head(self) -> ClipHead:
        """The clip head (:mod:`visclab.models.clip_head`), verified."""
        if not self.has_clip_head:
            raise ModelError(
                f"run {self.path} has no clip head: run `visclab train clip-head {self.path}`"
            )
        head = ClipHead.load(
            self.file(CLIP_HEAD_FILE),
            latent_dim=self.arch.latent_dim,
            sha256=self.sha256(CLIP_HEAD_FILE),
        )
        record = self.record.clip_head
        assert record is not None  # has_clip_head
        stored = (head.task, head.first_windows, head.motion_weight)
        claimed = (record.task, record.first_windows, record.motion_weight)
        if stored != claimed:
            raise ModelError(
                f"{self.path / CONFIG_FILE}'s clip_head (task, span, motion weight) {claimed} "
                f"disagrees with {CLIP_HEAD_FILE} {stored}: restore config.json from a copy, or "
                f"retrain it with `visclab train clip-head {self.path}`"
            )
        return head

    def regressor(
        self, scheme: str, device: torch.device | str = "cpu"
    ) -> tuple[ViscosityRegressor, TargetNormalization]:
        """One scheme's regressor (encoder + head), verified, with its target normalisation."""

        name = regressor_file(check_scheme(scheme))
        record = self.record.regressors.get(scheme)  # type: ignore[call-overload]
        if not self.has(name) or record is None:
            raise ModelError(
                f"run {self.path} has no {scheme} regressor: run "
                f"`visclab train regressor {self.path} --scheme {scheme}`"
            )
        arch = self.arch
        path = self.file(name)
        tensors, _ = load_tensors(path, kind="regressor", arch=arch, sha256=self.sha256(name))
        model = ViscosityRegressor(arch)
        load_module_state(model, tensors, path)
        return model.to(device).eval(), TargetNormalization.from_dict(
            record.normalization.model_dump()
        )


def validated_config(config_path: Path, document: str | RunConfig) -> RunConfig:
    """The file's text as a :class:`RunConfig`, strictly (``"3"`` is not a count), or a
    record that training has assigned fields of, validated again (pydantic does not check
    assignments, and would write a NaN as ``null``)."""
    try:
        if isinstance(document, str):
            return RunConfig.model_validate_json(document, strict=True)
        return RunConfig.model_validate(document.model_dump())
    except ValidationError as error:
        raise ModelError(record_problem(config_path, error)) from None
