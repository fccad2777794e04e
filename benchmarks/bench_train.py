"""Autoencoder training throughput and peak memory: store views vs materialised windows.

Both loaders train the same paper-sized model (1 × 12 × 40 × 100 → latent 512) on the same
batches with the same augmentation; only where a batch comes from differs:

- ``store``: :meth:`DatasetStore.window_batch` — one fancy-index read of the stored
  uint8 frames per batch (each frame stored once; windows are views);
- ``materialized``: every train window copied up front into one float32 array
  (N, 12, 40, 100), batches indexed from it — the way the paper's code loads data.

Each loader runs in its own process so peak RSS is its own.

``--candidates`` measures instead, side by side, what a training step costs for the
settings worth choosing between on a small machine (issue 11): the ``paper`` and
``compact`` architectures, fp32 against bf16 autocast, ``channels_last_3d``, 1 against
all threads, and ``torch.compile``; each in its own process, on the same random 0/1
windows, as windows per second.

    .venv/bin/python benchmarks/bench_train.py [--videos 24] [--steps 6] [--batch-size 64]
        [--threads N] [--amp] [--device auto|cpu|cuda]
    .venv/bin/python benchmarks/bench_train.py --candidates [--steps 6] [--batch-size 32]
        [--device auto|cpu|cuda]

``--inference`` measures batch inference (what ``evaluate``, the classifier's fit and batch
``predict`` run): encoder and encoder + decoder windows/s, fp32 / bf16 × contiguous /
channels_last_3d / channels_last_3d with the BatchNorms folded, for both architectures;
then encoder and decoder alone, as batch inference runs them, at batches of 16–256.

    .venv/bin/python benchmarks/bench_train.py --inference [--batch-size 256] [--threads N]
        [--budget-s 4] [--device auto|cpu|cuda]

``--convergence DATASET`` trains, one after the other, the learning candidates for the same
wall time on a real (simulated) classification or regression dataset with a validation
split, and prints what each reached on the validation videos in that time: the
autoencoder + logistic-regression classifier's window and video accuracy, or the unfrozen
regressor's median relative error per level. Candidates: ``paper`` against ``compact``,
every 4th window each epoch against a fresh draw of 24 windows per video, and for
regression the target in cP against log10 cP.

    .venv/bin/python benchmarks/bench_train.py --convergence datasets/demo-classification
        [--budget-s 240] [--only NAME,NAME] [--device auto|cpu|cuda]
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
from dataclasses import replace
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


CANDIDATES = (
    # (architecture, bf16, channels_last_3d, threads (0: all cores), torch.compile)
    ("paper", False, False, 0, False),
    ("paper", True, False, 0, False),
    ("paper", True, True, 0, False),
    ("paper", True, False, 1, False),
    ("compact", False, False, 0, False),
    ("compact", True, False, 0, False),
    ("compact", True, True, 0, False),
    ("compact", True, False, 1, False),
    ("compact", True, False, 0, True),
    ("paper", False, True, 0, False),
    ("compact", False, True, 0, False),
    ("compact", False, True, 1, False),
    ("compact", True, True, 1, False),
)


def candidate_child(args: argparse.Namespace) -> None:
    """One candidate's training-step throughput (printed as JSON)."""
    import torch

    from visclab.models.architecture import Autoencoder, named_architecture
    from visclab.models.autoencoder_training import reconstruction_step
    from visclab.models.device import resolve_device

    arch_name, bf16, channels_last, threads, compiled = json.loads(args.candidate)
    torch.set_num_threads(threads or os.cpu_count() or 1)
    device = resolve_device(args.device)
    torch.manual_seed(0)
    model = Autoencoder(named_architecture(arch_name)).to(device)
    x = (torch.rand(args.batch_size, 1, 12, 40, 100, device=device) > 0.5).float()
    if channels_last:
        model = model.to(memory_format=torch.channels_last_3d)
        x = x.to(memory_format=torch.channels_last_3d)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    forward = torch.compile(model) if compiled else model
    started = time.perf_counter()
    times = []
    for step in range(args.steps + 2):  # two warm-up steps (and compilation)
        began = time.perf_counter()
        reconstruction_step(forward, optimizer, x, device, bf16)
        if device.type == "cuda":
            torch.cuda.synchronize()
        if step >= 2:
            times.append(time.perf_counter() - began)
    print(
        json.dumps(
            {
                "arch": arch_name,
                "bf16": bf16,
                "channels_last": channels_last,
                "threads": torch.get_num_threads(),
                "compile": compiled,
                "device": str(device),
                "windows_per_s": args.batch_size * len(times) / sum(times),
                "warmup_s": time.perf_counter() - started - sum(times),
            }
        )
    )


def run_candidates(args: argparse.Namespace) -> None:
    print(
        f"training-step candidates: batch {args.batch_size}, {args.steps} timed steps after 2 "
        f"warm-up steps, device {args.device}, {os.cpu_count()} cores"
    )
    print(
        f"{'arch':8s} {'precision':9s} {'layout':13s} {'threads':>7s} {'compile':>7s} "
        f"{'windows/s':>10s} {'warm-up s':>10s}"
    )
    for candidate in CANDIDATES:
        output = subprocess.run(
            [
                sys.executable,
                __file__,
                "--candidate",
                json.dumps(candidate),
                "--steps",
                str(args.steps),
                "--batch-size",
                str(args.batch_size),
                "--device",
                args.device,
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        r = json.loads(output.strip().splitlines()[-1])
        print(
            f"{r['arch']:8s} {'bf16' if r['bf16'] else 'fp32':9s} "
            f"{'channels_last' if r['channels_last'] else 'contiguous':13s} {r['threads']:7d} "
            f"{'yes' if r['compile'] else 'no':>7s} {r['windows_per_s']:10.1f} "
            f"{r['warmup_s']:10.1f}",
            flush=True,
        )


def _windows_per_s(forward, given, budget_s: float, device) -> float:
    """Windows a second of ``forward(given)`` over ``budget_s``, after one warm-up call."""
    import torch

    forward(given)
    windows, began = 0, time.perf_counter()
    while time.perf_counter() - began < budget_s:
        forward(given)
        if device.type == "cuda":
            torch.cuda.synchronize()
        windows += len(given)
    return windows / (time.perf_counter() - began)


def run_inference(args: argparse.Namespace) -> None:
    """Batch inference (evaluation, the classifier's fit, batch predict): windows/s of the
    encoder alone and of encoder + decoder, fp32 / bf16 × contiguous / channels_last_3d /
    channels_last_3d with the BatchNorms folded (what batch inference runs), on the same
    random 0/1 windows, one process, ``--threads`` threads."""
    import torch

    from visclab.models.architecture import Autoencoder, named_architecture
    from visclab.models.device import memory_format, resolve_device
    from visclab.models.latents import inference_copy

    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    print(
        f"batch inference: batch {args.batch_size}, {args.budget_s:.0f} s per figure, "
        f"{torch.get_num_threads()} threads, device {device}"
    )
    print(f"{'arch':8s} {'precision':9s} {'layout':22s} {'encoder w/s':>12s} {'enc+dec w/s':>12s}")
    most = max(args.batch_size, *INFERENCE_BATCH_SIZES)
    windows_all = (torch.rand(most, 1, 12, 40, 100, device=device) > 0.5).float()
    x = windows_all[: args.batch_size]
    for arch_name in ("compact", "paper"):
        torch.manual_seed(0)
        model = Autoencoder(named_architecture(arch_name)).to(device).eval()
        for layout in ("contiguous", "channels_last", "channels_last folded"):
            channels_last = layout != "contiguous"
            if not channels_last:
                model = model.to(memory_format=torch.contiguous_format)
            memory_format(model, channels_last)
            encoder, decoder = model.encoder, model.decoder
            if layout.endswith("folded"):
                encoder, decoder = inference_copy(encoder), inference_copy(decoder)
            for bf16 in (False, True):
                rates = []
                for forward in (encoder, lambda batch: decoder(encoder(batch))):  # noqa: B023
                    with (
                        torch.no_grad(),
                        torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16),
                    ):
                        rates.append(_windows_per_s(forward, x, args.budget_s, device))
                print(
                    f"{arch_name:8s} {'bf16' if bf16 else 'fp32':9s} {layout:22s} "
                    f"{rates[0]:12.0f} {rates[1]:12.0f}",
                    flush=True,
                )
    print("batch size, fp32 channels_last folded (what batch inference runs), two rounds:")
    for arch_name in ("compact", "paper"):
        torch.manual_seed(0)
        model = Autoencoder(named_architecture(arch_name)).to(device)
        encoder, decoder = inference_copy(model.encoder), inference_copy(model.decoder)
        for round_index in range(2):
            for batch_size in INFERENCE_BATCH_SIZES:
                windows_in = windows_all[:batch_size]
                rates = []
                with torch.no_grad():
                    latents = encoder(windows_in)
                    for forward, given in ((encoder, windows_in), (decoder, latents)):
                        rates.append(_windows_per_s(forward, given, args.budget_s, device))
                print(
                    f"{arch_name:8s} round {round_index + 1} batch {batch_size:4d}: encoder "
                    f"{rates[0]:5.0f} w/s, decoder {rates[1]:5.0f} w/s",
                    flush=True,
                )


INFERENCE_BATCH_SIZES = (16, 32, 64, 128, 256)

CONVERGENCE = {
    # name: (architecture, windows per video (None: every 4th window), regression target)
    "paper-stride4": ("paper", None, "log_cp"),
    "compact-stride4": ("compact", None, "log_cp"),
    "compact-24pv": ("compact", 24, "log_cp"),
    "paper-24pv": ("paper", 24, "log_cp"),
    "compact-24pv-cp": ("compact", 24, "cp"),
}


def run_convergence(args: argparse.Namespace) -> None:
    import numpy as np

    from visclab.models import TrainConfig, train_autoencoder, train_classifier, train_regressor
    from visclab.models.architecture import named_architecture
    from visclab.models.data import open_store, split_rows
    from visclab.models.device import resolve_device
    from visclab.models.evaluation import regression_predictions
    from visclab.models.run import Run

    store = open_store(args.convergence)
    classification = len(store.classes) > 1
    names = args.only.split(",") if args.only else list(CONVERGENCE)
    if classification:
        names = [n for n in names if CONVERGENCE[n][2] == "log_cp"]
    print(
        f"convergence on {args.convergence}: {len(store.videos)} videos "
        f"({len(store.indices('train'))} train / {len(store.indices('val'))} val), "
        f"{args.budget_s:.0f} s per candidate, device {args.device}, {os.cpu_count()} cores"
    )
    for name in names:
        arch, per_video, target = CONVERGENCE[name]
        config = TrainConfig(
            epochs=1000,
            batch_size=32,
            lr=1e-3,
            window_stride=1 if per_video else 4,
            windows_per_video=per_video,
            val_max_windows=480,
            amp=True,
            device=args.device,
            seed=0,
        )
        with tempfile.TemporaryDirectory() as tmp:
            run = Path(tmp) / "run"
            started = time.perf_counter()
            share = 1.0 if classification else 0.45
            train_autoencoder(
                args.convergence,
                run,
                replace(config, time_budget_s=args.budget_s * share, patience_epochs=25),
                arch=named_architecture(arch),
                show_progress=False,
            )
            ae = Run.open(run).record.autoencoder
            if classification:
                metrics = train_classifier(run, window_stride=2, device=args.device)["val"]
                result = (
                    f"val windows {metrics['window_accuracy']:.1%}, "
                    f"videos {metrics['video_accuracy']:.1%} of {metrics['videos']}"
                )
            else:
                train_regressor(
                    run,
                    "unfrozen",
                    replace(
                        config,
                        lr=3e-4,
                        augment=False,
                        time_budget_s=args.budget_s * (1 - share),
                        patience_epochs=25,
                    ),
                    target=target,
                    show_progress=False,
                )
                opened = Run.open(run)
                rows = split_rows(store, "val")
                predicted = regression_predictions(
                    opened, "unfrozen", store, rows, resolve_device(args.device)
                )
                errors = []
                for video in np.unique(rows[:, 0]):
                    label = store.videos[int(video)].viscosity_cp
                    value = predicted[rows[:, 0] == video].mean()
                    errors.append((label, abs(value - label) / label))
                levels = sorted({label for label, _ in errors})
                medians = [
                    float(np.median([e for label, e in errors if label == level]))
                    for level in levels
                ]
                result = "val median rel. error per level " + " ".join(f"{m:.0%}" for m in medians)
            print(
                f"{name:18s} {time.perf_counter() - started:6.0f} s, autoencoder "
                f"{ae.windows_seen} windows in {ae.epochs_done} epochs: {result}",
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=int, default=24, help="synthetic videos (150 frames)")
    parser.add_argument("--steps", type=int, default=6, help="timed optimiser steps")
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--amp", action="store_true", help="bf16 autocast (as train --amp)")
    parser.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    parser.add_argument(
        "--candidates", action="store_true", help="training-step cost of the candidate settings"
    )
    parser.add_argument(
        "--inference", action="store_true", help="batch-inference cost (--budget-s per figure)"
    )
    parser.add_argument("--candidate", help=argparse.SUPPRESS)
    parser.add_argument("--convergence", help="dataset to compare learning candidates on")
    parser.add_argument("--budget-s", type=float, default=240.0, help="per candidate")
    parser.add_argument("--only", help="comma-separated candidate names")
    parser.add_argument("--child", choices=["store", "materialized"], help=argparse.SUPPRESS)
    parser.add_argument("--dataset", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.candidate:
        candidate_child(args)
        return
    if args.candidates:
        run_candidates(args)
        return
    if args.inference:
        run_inference(args)
        return
    if args.convergence:
        run_convergence(args)
        return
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
