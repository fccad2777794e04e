"""The run folder ``runs/<name>/`` and its ``config.json``.

``config.json`` is the index of a run: architecture and input shape, the dataset it was
trained on (path, processing config and its hash, class list), the input normalisation,
every training's config and outcome, and the sha256 of every weights file, which
:mod:`visclab.models.checkpoint` checks before loading.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from visclab.models.architecture import ArchitectureConfig
from visclab.models.errors import ModelError

FORMAT_NAME = "visclab.run"
FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
AUTOENCODER_FILE = "autoencoder.safetensors"
CLASSIFIER_FILE = "classifier.safetensors"
SCHEMES = ("frozen", "unfrozen", "unpretrained")
INPUT_NORMALIZATION = {
    "input": "binary masks as float32 0.0/1.0, no further scaling",
    "augmentation": "training only",
}


def regressor_file(scheme: str) -> str:
    return f"regressor-{scheme}.safetensors"


class Run:
    """An opened (or new) run folder; ``config`` is the parsed ``config.json``."""

    def __init__(self, path: Path, config: dict[str, Any]) -> None:
        self.path = path
        self.config = config

    @classmethod
    def create(cls, path: Path, config: dict[str, Any]) -> Run:
        path.mkdir(parents=True, exist_ok=True)
        run = cls(
            path, {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "files": {}, **config}
        )
        run.save()
        return run

    @classmethod
    def open(cls, path: Path | str) -> Run:
        path = Path(path)
        config_path = path / CONFIG_FILE
        if not config_path.is_file():
            raise ModelError(
                f"{path} is not a run folder (no {CONFIG_FILE}): create one with "
                "`visclab train autoencoder DATASET --out runs/NAME`"
            )
        try:
            config = json.loads(config_path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ModelError(
                f"cannot read {config_path}: {error}; restore or retrain the run"
            ) from error
        if config.get("format") != FORMAT_NAME:
            raise ModelError(f"{config_path} is not a visclab run config")
        if config.get("format_version") != FORMAT_VERSION:
            raise ModelError(
                f"{config_path} has run format version {config.get('format_version')}; this "
                f"visclab reads version {FORMAT_VERSION}: retrain the run"
            )
        return cls(path, config)

    def save(self) -> None:
        tmp = self.path / (CONFIG_FILE + ".tmp")
        tmp.write_text(json.dumps(self.config, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, self.path / CONFIG_FILE)

    # -- facts --------------------------------------------------------------------------
    @property
    def arch(self) -> ArchitectureConfig:
        try:
            return ArchitectureConfig.from_dict(self.config["architecture"])
        except (KeyError, TypeError) as error:
            raise ModelError(
                f"{self.path / CONFIG_FILE} has no valid architecture ({error}): retrain the run"
            ) from error

    @property
    def classes(self) -> list[str]:
        return list(self.config["dataset"]["classes"])

    @property
    def dataset_path(self) -> Path:
        return Path(self.config["dataset"]["path"])

    def file(self, name: str) -> Path:
        return self.path / name

    def sha256(self, name: str) -> str | None:
        return self.config.get("files", {}).get(name)

    def record_file(self, name: str, sha256: str) -> None:
        self.config.setdefault("files", {})[name] = sha256

    def has(self, name: str) -> bool:
        return name in self.config.get("files", {}) and (self.path / name).is_file()

    def regressor_schemes(self) -> list[str]:
        return [s for s in SCHEMES if self.has(regressor_file(s))]

    def processing_config(self):  # -> ProcessingConfig (lazy import keeps this module light)
        from visclab.processing.config import parse_config

        return parse_config(self.config["dataset"]["config"], source=str(self.path / CONFIG_FILE))
