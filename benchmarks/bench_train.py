"""Autoencoder training throughput and peak memory: store views vs materialised windows.

Both loaders train the same paper-sized model (1 × 12 × 40 × 100 → latent 512) on the same
batches with the same augmentation; only where a batch comes from differs:

- ``store``: :meth:`DatasetStore.window_batch` — one fancy-index read of the stored
  uint8 frames per batch (each frame stored once; windows are views);
- ``materialized``: every train window copied up front into one float32 array
  (N, 12, 40, 100), batches indexed from it — the way the paper's code loads data.

Each loader runs in its own process so peak RSS is its own.

    .venv/bin/python benchmarks/bench_train.py [--videos 24] [--steps 6] [--batch-size 64]
        [--threads N] [--amp] [--device auto|cpu|cuda]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

LEVELS = {"water": ("water", 1.0), "oil": ("oil", 27.0), "dish_soap": ("dish_soap", 600.0)}


def child(args: argparse.Namespace) -> None:
    import numpy as np
    import psutil
    import torch
    import torch.nn.functional as F

    from visclab.models.architecture import ArchitectureConfig, Autoencoder
    from visclab.models.augment import AugmentConfig, augment_batch
    from visclab.models.data import open_store, windows_tensor
    from visclab.models.device import resolve_device

    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    process = psutil.Process()
    tracemalloc.start()
    rss_start = process.memory_info().rss
    setup_start = time.perf_counter()
    store = open_store(args.dataset)
    rows = store.window_index("train")
    if args.child == "materialized":
        windows = np.concatenate([store.windows(i) for i in store.indices("train")])
        data = torch.from_numpy(windows.astype(np.float32))
        del windows

        def batch(selected: np.ndarray) -> torch.Tensor:
            return data[torch.from_numpy(selected)].unsqueeze(1).to(device)
    else:

        def batch(selected: np.ndarray) -> torch.Tensor:
            return windows_tensor(store, rows[selected], device)

    setup_s = time.perf_counter() - setup_start
    rss_data = process.memory_info().rss - rss_start
    torch.manual_seed(0)
    model = Autoencoder(ArchitectureConfig()).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=5e-5, weight_decay=1e-5)
    rng = np.random.default_rng(0)
    generator = torch.Generator().manual_seed(0)
    augment = AugmentConfig()
    gather_s = step_s = 0.0
    for step in range(args.steps + 1):  # step 0 warms up
        selected = np.sort(rng.choice(len(rows), size=args.batch_size, replace=False))
        started = time.perf_counter()
        x = augment_batch(batch(selected), augment, generator)
        if device.type == "cuda":
            torch.cuda.synchronize()
        gathered = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=args.amp):
            loss = F.mse_loss(model(x).float(), x)
        loss.backward()
        optimizer.step()
        if device.type == "cuda":
            torch.cuda.synchronize()
        done = time.perf_counter()
        if step > 0:
            gather_s += gathered - started
            step_s += done - started
    _, traced_peak = tracemalloc.get_traced_memory()
    windows = args.steps * args.batch_size
    print(
        json.dumps(
            {
                "loader": args.child,
                "device": str(device),
                "train_windows": len(rows),
                "setup_s": setup_s,
                "data_rss_mb": rss_data / 1e6,
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3,
                "tracemalloc_peak_mb": traced_peak / 1e6,
                "windows_per_s": windows / step_s,
                "gather_ms_per_batch": 1e3 * gather_s / args.steps,
                "final_loss": float(loss),
            }
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=int, default=24, help="synthetic videos (150 frames)")
    parser.add_argument("--steps", type=int, default=6, help="timed optimiser steps")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--amp", action="store_true", help="bf16 autocast (as train --amp)")
    parser.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    parser.add_argument("--child", choices=["store", "materialized"], help=argparse.SUPPRESS)
    parser.add_argument("--dataset", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    from visclab.models.synthetic import write_synthetic_dataset

    with tempfile.TemporaryDirectory() as tmp:
        per_level = max(1, args.videos // len(LEVELS))
        store = write_synthetic_dataset(Path(tmp) / "ds", LEVELS, per_level)
        print(
            f"dataset: {len(store.videos)} videos × 150 frames of 40 × 100 "
            f"({store.nbytes / 1e6:.1f} MB on disk, packbits); batch {args.batch_size}, "
            f"{args.steps} timed steps, {args.threads} threads, device {args.device}"
            f"{', bf16 autocast' if args.amp else ''}"
        )
        results = []
        for loader in ("store", "materialized"):
            output = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--child",
                    loader,
                    "--dataset",
                    str(store.path),
                    "--steps",
                    str(args.steps),
                    "--batch-size",
                    str(args.batch_size),
                    "--threads",
                    str(args.threads),
                    "--device",
                    args.device,
                    *(["--amp"] if args.amp else []),
                ],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
            results.append(json.loads(output.strip().splitlines()[-1]))
    print(
        f"{'loader':14s} {'windows':>8s} {'setup s':>8s} {'data RSS MB':>12s} "
        f"{'peak RSS MB':>12s} {'tracemalloc MB':>15s} {'gather ms':>10s} {'windows/s':>10s}"
    )
    for r in results:
        print(
            f"{r['loader']:14s} {r['train_windows']:8d} {r['setup_s']:8.2f} "
            f"{r['data_rss_mb']:12.1f} {r['peak_rss_mb']:12.1f} "
            f"{r['tracemalloc_peak_mb']:15.1f} {r['gather_ms_per_batch']:10.1f} "
            f"{r['windows_per_s']:10.1f}"
        )
    same = abs(results[0]["final_loss"] - results[1]["final_loss"]) < 1e-5
    print(
        f"same batches, same model: final losses {'match' if same else 'DIFFER'} "
        f"({results[0]['final_loss']:.6f} vs {results[1]['final_loss']:.6f})"
    )


if __name__ == "__main__":
    main()
