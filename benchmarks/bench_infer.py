"""OnlineEstimator per-frame latency on one CPU thread (target: p99 ≤ 10 ms).

Builds a small synthetic dataset at the paper's frame size (40 × 100, window 12), a run
with the paper's architecture (latent 512) trained for a few steps (latency does not
depend on how well it is trained), a classifier and a frozen regressor; then streams
test videos frame by frame through ``OnlineEstimator`` and reports p50 / p99 / max of the
per-frame ``push`` time, for the viscosity task, the class task and both, against the
non-incremental encoder (every window encoded from scratch).

    .venv/bin/python benchmarks/bench_infer.py [--videos 4] [--threads 1]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from visclab.models import (
    OnlineEstimator,
    TrainConfig,
    train_autoencoder,
    train_classifier,
    train_regressor,
)
from visclab.models.data import open_store
from visclab.models.synthetic import write_synthetic_dataset

LEVELS = {"water": ("water", 1.0), "oil": ("oil", 27.0), "dish_soap": ("dish_soap", 600.0)}


def build_run(root: Path) -> Path:
    store = write_synthetic_dataset(root / "dataset", LEVELS, 4, test_fraction=0.34)
    run = root / "run"
    quick = TrainConfig(
        epochs=1,
        batch_size=32,
        max_windows_per_epoch=64,
        val_max_windows=64,
        window_stride=8,
        device="cpu",
    )
    train_autoencoder(store.path, run, quick, show_progress=False)
    train_classifier(run, window_stride=8, device="cpu")
    for scheme in ("frozen", "unfrozen"):
        head = TrainConfig(
            epochs=1,
            batch_size=32,
            lr=3e-5,
            window_stride=8,
            max_windows_per_epoch=64,
            val_max_windows=64,
            augment=False,
            device="cpu",
        )
        train_regressor(run, scheme, head, show_progress=False)
    return run


def stream(estimator: OnlineEstimator, clips: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame push times (s) of all frames, and of frames that completed a window."""
    every, windows = [], []
    for clip in clips:
        estimator.reset()
        for frame in clip:
            started = time.perf_counter()
            estimate = estimator.push(frame)
            elapsed = time.perf_counter() - started
            every.append(elapsed)
            if estimate is not None:
                windows.append(elapsed)
    return np.array(every), np.array(windows)


def row(name: str, times_s: np.ndarray) -> str:
    ms = times_s * 1e3
    return (
        f"{name:58s} n={len(ms):5d}  p50 {np.percentile(ms, 50):6.2f} ms  "
        f"p99 {np.percentile(ms, 99):6.2f} ms  max {ms.max():6.2f} ms"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=int, default=4, help="test videos to stream")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        print("building a synthetic dataset and a paper-sized run …", flush=True)
        run = build_run(root)
        torch.set_num_threads(args.threads)
        store = open_store(root / "dataset")
        clips = [store.video_frames(i) for i in store.indices("all")[: args.videos]]
        print(
            f"torch threads: {torch.get_num_threads()}, frames: {sum(len(c) for c in clips)} "
            f"({len(clips)} videos of {len(clips[0])} frames, 40 × 100 px, window 12)"
        )
        cases = [
            ("viscosity (unfrozen regressor)", "viscosity", "unfrozen"),
            ("class (logistic regression)", "class", None),
            ("class + viscosity, frozen (one encoder)", "auto", "frozen"),
            ("class + viscosity, unfrozen (two encoders)", "auto", "unfrozen"),
        ]
        for label, task, scheme in cases:
            estimator = OnlineEstimator(run, task=task, scheme=scheme)
            stream(estimator, clips[:1])  # warm-up
            every, windows = stream(estimator, clips)
            print(row(f"{label}: all frames", every))
            print(row(f"{label}: window frames", windows))
        estimator = OnlineEstimator(run, task="viscosity", scheme="unfrozen")
        estimator._visc_stream.incremental = False  # the plain module on each window
        stream(estimator, clips[:1])
        _, windows = stream(estimator, clips)
        print(row("baseline: encoder(whole window) every frame", windows))


if __name__ == "__main__":
    main()
