"""Device and thread choices shared by training and inference."""

from __future__ import annotations

import os

import torch

from visclab.cli_bounds import THREADS_MAX
from visclab.models.errors import ModelError


def resolve_device(name: str = "auto") -> torch.device:
    """``auto`` → CUDA when present, else CPU; ``cpu`` / ``cuda`` / ``cuda:N`` as given."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError as error:
        raise ModelError(f"unknown device {name!r}: use auto, cpu or cuda") from error
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ModelError(
            f"device {name!r} asked for but no CUDA GPU is available: use --device cpu"
        )
    return device


def set_threads(num_threads: int | None) -> None:
    """Intra-op threads for CPU work (``None`` leaves torch's default: one per core)."""
    if num_threads is not None:
        if not 1 <= num_threads <= THREADS_MAX:
            raise ModelError(f"--threads must be in 1–{THREADS_MAX}, got {num_threads}")
        torch.set_num_threads(num_threads)


def thread_options() -> list[int]:
    """The CPU thread counts worth timing against each other: 1 and one per core. With
    another process keeping a core busy, one thread beats all of them on this project's
    2-core machine; idle, all of them win (benchmarks/README.md)."""
    return sorted({1, os.cpu_count() or 1})


def memory_format(module: torch.nn.Module, channels_last: bool) -> torch.nn.Module:
    """``module`` with channels_last_3d weights when asked for; its convolutions then
    run and return channels_last (saved tensors are made contiguous again)."""
    return module.to(memory_format=torch.channels_last_3d) if channels_last else module
