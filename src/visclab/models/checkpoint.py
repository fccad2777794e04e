"""Weights on disk: safetensors files with a small metadata header, never pickles.

Every file records what it holds (``visclab.kind``) and the architecture it was trained
with (``visclab.architecture``, canonical JSON). Loading checks, in order: the file can be
parsed (a truncated or edited header fails here), its sha256 matches the one recorded in
the run's ``config.json`` (any byte changed fails here), kind and architecture match, and
every tensor has the shape the module expects. Each failure is a :class:`ModelError` that
says which file and what to do.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file
from torch import nn

from visclab.atomic_file import write_via_path_atomic  # umask mode, fsync, rename
from visclab.models.architecture import ArchitectureConfig
from visclab.models.errors import ModelError

KIND_KEY = "visclab.kind"
ARCH_KEY = "visclab.architecture"


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def arch_json(arch: ArchitectureConfig) -> str:
    return json.dumps(arch.to_dict(), sort_keys=True, separators=(",", ":"))


def save_tensors(
    path: Path,
    tensors: dict[str, torch.Tensor],
    *,
    kind: str,
    arch: ArchitectureConfig | None,
    extra: dict[str, str] | None = None,
) -> str:
    """Write ``tensors`` atomically (:mod:`visclab.atomic_file`); return the file's sha256."""
    metadata = {KIND_KEY: kind, **(extra or {})}
    if arch is not None:
        metadata[ARCH_KEY] = arch_json(arch)
    cpu = {name: t.detach().to("cpu").contiguous() for name, t in tensors.items()}

    def fill(tmp: Path) -> None:
        try:
            save_file(cpu, str(tmp), metadata=metadata)
        except SafetensorError as error:  # its I/O errors are not OSErrors: make them so
            raise _as_os_error(error) from error

    write_via_path_atomic(path, fill)
    return file_sha256(path)


def _as_os_error(error: SafetensorError) -> OSError | SafetensorError:
    """safetensors reports ``I/O error: ... (os error 28)`` (older releases:
    ``IoError(Os { code: 28, ... })``): the OSError it stands for, so
    the atomic writer names a full or read-only disk in one message."""
    found = re.search(r"\(os error (\d+)\)|Os \{ code: (\d+)", str(error))
    if found is None:
        return error
    code = int(found.group(1) or found.group(2))
    return OSError(code, os.strerror(code))


def read_metadata(path: Path) -> dict[str, str]:
    try:
        with safe_open(str(path), framework="pt") as handle:
            return dict(handle.metadata() or {})
    except (SafetensorError, OSError, ValueError) as error:
        raise _unreadable(path, error) from error


def _unreadable(path: Path, error: Exception) -> ModelError:
    return ModelError(
        f"checkpoint {path} cannot be read as safetensors ({error}): the file is damaged or "
        "not a visclab checkpoint; retrain it or restore the run folder from a copy"
    )


def load_tensors(
    path: Path,
    *,
    kind: str,
    arch: ArchitectureConfig | None,
    sha256: str | None,
) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Read and verify a checkpoint written by :func:`save_tensors` (see module docstring)."""
    if not path.is_file():
        raise ModelError(
            f"checkpoint {path} is missing: train it first (see `visclab train --help`)"
        )
    metadata = read_metadata(path)
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise _unreadable(path, error) from error
    if sha256 is not None and file_sha256(path) != sha256:
        raise ModelError(
            f"checkpoint {path} does not match the sha256 recorded in the run's config.json: "
            "it was modified or corrupted after training; retrain it or restore the run folder"
        )
    if metadata.get(KIND_KEY) != kind:
        raise ModelError(
            f"checkpoint {path} holds {metadata.get(KIND_KEY)!r}, expected {kind!r}: "
            "the file was renamed or copied from elsewhere; retrain it"
        )
    if arch is not None and metadata.get(ARCH_KEY) != arch_json(arch):
        raise ModelError(
            f"checkpoint {path} was trained with architecture {metadata.get(ARCH_KEY)}, but the "
            f"run's config.json says {arch_json(arch)}: the file belongs to another run; "
            "retrain it in this run"
        )
    return tensors, metadata


def load_module_state(module: nn.Module, tensors: dict[str, torch.Tensor], path: Path) -> None:
    """``module.load_state_dict(strict=True)`` with a clear error for any mismatch."""
    expected = module.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    wrong = sorted(
        f"{name} {tuple(tensors[name].shape)} (expected {tuple(expected[name].shape)})"
        for name in set(expected) & set(tensors)
        if tensors[name].shape != expected[name].shape
    )
    if missing or unexpected or wrong:
        details = "; ".join(
            part
            for part in (
                f"missing {missing[:3]}" if missing else "",
                f"unexpected {unexpected[:3]}" if unexpected else "",
                f"wrong shape {wrong[:3]}" if wrong else "",
            )
            if part
        )
        raise ModelError(
            f"checkpoint {path} does not fit the model architecture ({details}): it was "
            "trained with another architecture; retrain it in this run"
        )
    module.load_state_dict(tensors, strict=True)


def optimizer_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], str]:
    """Flatten an optimizer's state into named tensors + its param groups as JSON."""
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    for index, values in state["state"].items():
        for key, value in values.items():
            tensors[f"{index}.{key}"] = torch.as_tensor(value)
    return tensors, json.dumps(state["param_groups"])


def restore_optimizer(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], groups_json: str
) -> None:
    state: dict[int, dict[str, torch.Tensor]] = {}
    for name, value in tensors.items():
        index, key = name.split(".", 1)
        state.setdefault(int(index), {})[key] = value
    try:
        optimizer.load_state_dict({"state": state, "param_groups": json.loads(groups_json)})
    except (ValueError, KeyError, RuntimeError) as error:
        raise ModelError(
            f"the saved optimizer state does not fit this model ({error}): start without --resume"
        ) from error
