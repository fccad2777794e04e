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
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from visclab.documents import MANIFEST_MAX_BYTES, DocumentError, load_json, read_text
from visclab.formats.errors import FormatError
from visclab.models.architecture import ArchitectureConfig
from visclab.models.clip_head import Regressor
from visclab.models.errors import ModelError

if TYPE_CHECKING:
    import torch

    from visclab.models.architecture import Autoencoder, ViscosityRegressor
    from visclab.models.classifier import LatentClassifier
    from visclab.models.clip_head import ClipHead
    from visclab.models.targets import TargetNormalization

FORMAT_NAME = "visclab.run"
FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
AUTOENCODER_FILE = "autoencoder.safetensors"
CLASSIFIER_FILE = "classifier.safetensors"


def autoencoder_file(epoch: int | None = None) -> str:
    """The best autoencoder's file, or the snapshot kept after ``epoch``."""
    return AUTOENCODER_FILE if epoch is None else f"autoencoder-epoch-{epoch}.safetensors"


SCHEMES = ("frozen", "unfrozen", "unpretrained")
INPUT_NORMALIZATION = {
    "input": "binary masks as float32 0.0/1.0, no further scaling",
    "augmentation": "training only",
}

Digest = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
Scheme = Literal["frozen", "unfrozen", "unpretrained"]
Count = Annotated[int, Field(ge=0)]
Positive = Annotated[int, Field(ge=1)]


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
    from visclab.atomic_file import names_format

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


class _Part(BaseModel):
    """A part of ``config.json``: the fields readers rely on are typed and validated;
    training records more (kept as written)."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)


class ArchitectureRecord(BaseModel):
    """``architecture``: what :class:`ArchitectureConfig` is built from (all of it typed)."""

    model_config = ConfigDict(extra="forbid")

    input_shape: tuple[Positive, Positive, Positive]
    channels: Annotated[list[Positive], Field(min_length=1)]
    kernels: Annotated[list[Positive], Field(min_length=1)]
    paddings: Annotated[list[Count], Field(min_length=1)]
    pool: Positive
    fc_hidden: list[Positive]
    latent_dim: Positive
    head_hidden: list[Positive]


class DatasetRef(_Part):
    path: str
    config: dict[str, Any]
    config_hash: str
    classes: Annotated[list[str], Field(min_length=1)]
    kind: Literal["logs", "mask_videos"] | None = None
    split_digest: str | None = None
    window: Positive | None = None
    frame_shape: tuple[Positive, Positive] | None = None
    videos: Count | None = None
    train_videos: Count | None = None
    val_videos: Count | None = None
    test_videos: Count | None = None


class TrainingRecord(_Part):
    fold: Count | None = None
    epochs: Count | None = None


class Progress(_Part):
    """A training loop's progress, as ``record_progress`` writes it."""

    epochs_done: Count | None = None
    windows_seen: Count | None = None
    train_s: Annotated[float, Field(ge=0)] | None = None
    stopped_by: str | None = None
    best_epoch: Count | None = None
    training: TrainingRecord


class AutoencoderRecord(Progress):
    augment: dict[str, Any] = Field(default_factory=dict)
    best_val_mse: float | None = None


class ClassifierRecord(_Part):
    """``classifier``: the C chosen on the validation split, how, and its figures."""

    classes: list[str] = Field(default_factory=list)
    c: Annotated[float, Field(gt=0)] | None = None
    c_search: list[dict[str, Any]] = Field(default_factory=list)
    selected_on: Literal["val", "train"] | None = None
    window_stride: Positive | None = None
    seed: int | None = None
    autoencoder_sha256: Digest | None = None
    metrics: dict[str, Any] = Field(default_factory=dict)


class NormalizationRecord(_Part):
    space: Literal["cp", "log_cp"]
    mean: float
    std: Annotated[float, Field(gt=0)]


class RegressorRecord(Progress):
    normalization: NormalizationRecord
    target: Literal["cp", "log_cp"] | None = None
    pretrained: bool | None = None
    autoencoder_sha256: Digest | None = None
    best_val_loss: Annotated[float, Field(ge=0)] | None = None
    best_val_mae_cp: Annotated[float, Field(ge=0)] | None = None


Fraction = Annotated[float, Field(ge=0, le=1)]


class ClassificationFigures(_Part):
    """The classifier's test figures (windows and majority-voted videos)."""

    window_accuracy: Fraction
    video_accuracy: Fraction
    windows: Count | None = None
    videos: Count | None = None
    videos_per_class: dict[str, Count] = Field(default_factory=dict)


class LevelFigures(_Part):
    """One viscosity level's test videos under one regressor."""

    sample: str
    label_cp: Annotated[float, Field(gt=0)]
    videos: Count
    median_relative_error: Annotated[float, Field(ge=0)]


class RegressionFigures(_Part):
    """One regressor scheme's test figures."""

    window_mae_cp: Annotated[float, Field(ge=0)]
    video_mae_cp: Annotated[float, Field(ge=0)]
    spearman_rho: Annotated[float, Field(ge=-1, le=1)] | None = None
    windows: Count | None = None
    videos: Count | None = None
    levels: list[LevelFigures] = Field(default_factory=list)


class ClipHeadRecord(_Part):
    """``clip_head``: the clip head's task, what chose it and on which videos, what it was
    fitted on, its figures."""

    task: Literal["classification", "regression"]
    first_windows: Count
    motion_weight: Count = 0  # the surface motion's weight beside the latents; 0: none
    encoder_epoch: Positive | None = None  # a kept snapshot's epoch; None: the best encoder
    c: Annotated[float, Field(gt=0)] | None = None  # a logistic head (before shrunk LDA)
    alpha: Annotated[float, Field(gt=0)] | None = None
    regressor: Regressor | None = None  # None: classification (or older)
    search: list[dict[str, float | str]] = Field(default_factory=list)
    selected_on: Literal["val", "cross-validation"] = "val"
    fitted_on: Literal["train", "train+val"] = "train"
    classes: list[str] = Field(default_factory=list)
    autoencoder_sha256: Digest | None = None
    metrics: dict[str, Any] = Field(default_factory=dict)


class VideoOutcome(_Part):
    """One test video under the classification clip head: its label and the answer."""

    fluid_class: str
    viscosity_cp: Annotated[float, Field(gt=0)]
    predicted: str


class ClipHeadFigures(_Part):
    """The clip head's test figures, one prediction per test video."""

    task: Literal["classification", "regression"]
    videos: Count
    video_accuracy: Fraction | None = None
    videos_per_class: dict[str, Count] = Field(default_factory=dict)
    outcomes: list[VideoOutcome] = Field(default_factory=list)  # classification, per video
    video_mae_cp: Annotated[float, Field(ge=0)] | None = None
    spearman_rho: Annotated[float, Field(ge=-1, le=1)] | None = None
    levels: list[LevelFigures] = Field(default_factory=list)


class EvaluationStamp(_Part):
    """What ``evaluate`` stored: headline figures and the sha256 of the weights it measured."""

    test_videos: Count
    reconstruction_mse: Annotated[float, Field(ge=0)]
    weights: dict[str, Digest]
    classification: ClassificationFigures | None = None
    regression: dict[Scheme, RegressionFigures] | None = None
    clip_head: ClipHeadFigures | None = None


class RunConfig(_Part):
    """The whole ``config.json`` (format ``visclab.run``, version 1)."""

    format: Literal["visclab.run"] = FORMAT_NAME
    format_version: Literal[1] = FORMAT_VERSION
    architecture: ArchitectureRecord
    input_shape: tuple[Positive, Positive, Positive]
    dataset: DatasetRef
    normalization: dict[str, str] = Field(default_factory=lambda: dict(INPUT_NORMALIZATION))
    files: dict[str, Digest] = Field(default_factory=dict)
    autoencoder: AutoencoderRecord
    classifier: ClassifierRecord | None = None
    regressors: dict[Scheme, RegressorRecord] = Field(default_factory=dict)
    clip_head: ClipHeadRecord | None = None
    evaluation: EvaluationStamp | None = None


def _validated(config_path: Path, document: str | RunConfig) -> RunConfig:
    """The file's text as a :class:`RunConfig`, strictly (``"3"`` is not a count), or a
    record that training has assigned fields of, validated again (pydantic does not check
    assignments, and would write a NaN as ``null``)."""
    from visclab.formats.base import record_problem

    try:
        if isinstance(document, str):
            return RunConfig.model_validate_json(document, strict=True)
        return RunConfig.model_validate(document.model_dump())
    except ValidationError as error:
        raise ModelError(record_problem(config_path, error)) from None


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
        from visclab.atomic_file import FileWriteError, make_dirs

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
        run = cls(path, _validated(config_path, text))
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
        from visclab.atomic_file import write_text_atomic

        config_path = self.path / CONFIG_FILE
        self.record = _validated(config_path, self.record)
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
        from visclab.formats.build_config import parse_config

        return parse_config(self.record.dataset.config, source=str(self.path / CONFIG_FILE))

    # -- weights: the one place a run's models are loaded -------------------------------
    def autoencoder(
        self, device: torch.device | str = "cpu", *, epoch: int | None = None
    ) -> Autoencoder:
        """The run's best autoencoder (or the snapshot kept after ``epoch``), verified
        (:mod:`visclab.models.checkpoint`), eval mode."""
        from visclab.models.architecture import Autoencoder
        from visclab.models.checkpoint import load_module_state, load_tensors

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
        from visclab.models.classifier import LatentClassifier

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
        from visclab.models.clip_head import CLIP_HEAD_FILE

        return self.has(CLIP_HEAD_FILE) and self.record.clip_head is not None

    def clip_head(self) -> ClipHead:
        """The clip head (:mod:`visclab.models.clip_head`), verified."""
        from visclab.models.clip_head import CLIP_HEAD_FILE, ClipHead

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
        from visclab.models.architecture import ViscosityRegressor
        from visclab.models.checkpoint import load_module_state, load_tensors
        from visclab.models.targets import TargetNormalization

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
