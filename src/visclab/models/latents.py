"""Encoding windows into latents in batches (eval mode, no augmentation).

Batch inference puts the module it is given in eval mode and channels_last_3d weights, in
place, and runs a copy with its BatchNorms folded into the convolutions
(:func:`~visclab.models.architecture.folded_for_inference`). Neither changes the
precision: the latents are the same to float rounding; both make it faster
(benchmarks/README.md, "Batch inference").
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from visclab.models.architecture import folded_for_inference
from visclab.models.data import batches, windows_tensor
from visclab.models.device import memory_format

# Small batches stay in cache (benchmarks/README.md, "Batch inference").
INFERENCE_BATCH_SIZE = 32


def inference_copy(module: nn.Module) -> nn.Module:
    """``module`` in eval mode with channels_last_3d weights (in place), and the folded copy
    that the batches run through."""
    memory_format(module, True).eval()
    return memory_format(folded_for_inference(module), True)


@dataclass(frozen=True)
class ThreadChoice:
    """The intra-op thread count batch inference runs fastest with, as measured."""

    threads: int
    windows_per_s: dict[int, float]

    def text(self) -> str:
        """``1 thread (312 windows/s; 2 threads 190)``."""
        others = "; ".join(
            f"{n} thread{'s' * (n != 1)} {rate:.0f}"
            for n, rate in sorted(self.windows_per_s.items())
            if n != self.threads
        )
        rate = self.windows_per_s.get(self.threads, 0.0)
        plural = "s" * (self.threads != 1)
        return f"{self.threads} thread{plural} ({rate:.0f} windows/s" + (
            f"; {others})" if others else ")"
        )


def fastest_inference_threads(
    encoder: nn.Module,
    window_shape: tuple[int, int, int],
    options: Sequence[int],
    *,
    batches_timed: int = 2,
    rounds: int = 2,
) -> ThreadChoice:
    """Time the encoder's batch-inference copy on CPU at each thread count in ``options``
    and leave torch at the fastest.

    Why: with another process keeping a core busy, a second intra-op thread waits on it at
    every operation's barrier, so the fastest count depends on the machine's load
    (benchmarks/README.md, "Batch inference"). So it is measured where it runs: the
    rounds alternate the options, each rate is the best of its rounds, and the input is
    zeros of the window's shape (a convolution's cost does not depend on the values).
    """
    model = inference_copy(encoder)
    x = torch.zeros((INFERENCE_BATCH_SIZE, 1, *window_shape)).to(
        memory_format=torch.channels_last_3d
    )
    best_s: dict[int, float] = {}
    with torch.no_grad():
        for _ in range(rounds):
            for threads in options:
                torch.set_num_threads(threads)
                model(x)  # the thread pool resized and warm
                began = time.perf_counter()
                for _ in range(batches_timed):
                    model(x)
                took = time.perf_counter() - began
                best_s[threads] = min(best_s.get(threads, took), took)
    rates = {n: batches_timed * INFERENCE_BATCH_SIZE / s for n, s in best_s.items()}
    fastest = max(rates, key=lambda n: rates[n])
    torch.set_num_threads(fastest)
    return ThreadChoice(fastest, rates)


def encode_rows(
    encoder: nn.Module,
    store,
    rows: np.ndarray,
    device: torch.device,
    batch_size: int = INFERENCE_BATCH_SIZE,
) -> np.ndarray:
    """(M, L) float32 latents of the store windows ``rows``."""
    encoder = inference_copy(encoder)
    outputs = []
    with torch.no_grad():
        for batch_rows in batches(rows, batch_size):
            outputs.append(encoder(windows_tensor(store, batch_rows, device)).float().cpu().numpy())
    if not outputs:
        return np.zeros((0, 0), dtype=np.float32)
    return np.concatenate(outputs)


def encode_and_reconstruct(
    autoencoder: nn.Module,
    store,
    rows: np.ndarray,
    device: torch.device,
    batch_size: int = INFERENCE_BATCH_SIZE,
    reconstruct_every: int = 1,
) -> tuple[np.ndarray, float]:
    """(M, L) latents of ``rows`` and the mean squared reconstruction error, from one
    encoder pass; the decoder runs on every ``reconstruct_every``-th window of each batch
    (the error is a summary figure, so a sample spread over every video serves, and the
    decoder costs several times the encoder)."""
    encoder, decoder = inference_copy(autoencoder.encoder), inference_copy(autoencoder.decoder)
    outputs, squared_sum, count = [], 0.0, 0
    with torch.no_grad():
        for batch_rows in batches(rows, batch_size):
            x = windows_tensor(store, batch_rows, device)
            latents = encoder(x)
            sampled = x[::reconstruct_every]
            reconstruction = decoder(latents[::reconstruct_every]).float()
            squared_sum += torch.sum((reconstruction - sampled) ** 2).item()
            count += sampled.numel()
            outputs.append(latents.float().cpu().numpy())
    if not outputs:
        return np.zeros((0, 0), dtype=np.float32), 0.0
    return np.concatenate(outputs), squared_sum / count


def encode_windows(
    encoder: nn.Module,
    windows: np.ndarray,
    device: torch.device,
    batch_size: int = INFERENCE_BATCH_SIZE,
) -> np.ndarray:
    """(M, L) latents of (M, d, h, w) uint8/bool windows (not from a store)."""
    encoder = inference_copy(encoder)
    outputs = []
    with torch.no_grad():
        for start in range(0, len(windows), batch_size):
            chunk = np.ascontiguousarray(windows[start : start + batch_size], dtype=np.float32)
            x = torch.from_numpy(chunk).unsqueeze(1).to(device)
            outputs.append(encoder(x).float().cpu().numpy())
    return np.concatenate(outputs) if outputs else np.zeros((0, 0), dtype=np.float32)
