"""Rebuild throughput from 1920 × 1440 JPEG logs, and stored bytes per video.

    .venv/bin/python benchmarks/bench_build.py [--episodes 4] [--workers 2]
    .venv/bin/python benchmarks/bench_build.py --engine ray --episodes 40 [--workers 2]

Records ``--episodes`` simulated episodes (smoke protocol, full camera resolution) into
``benchmarks/out/bench_build/`` once, then times, on the same logs in the same run:

* ``reduced``: the build as shipped: JPEG reduced decode (1/4 for 1920 px) → segment → crop,
  with the QA written at close (still true of the log) deciding what is left out;
* ``reduced, QA recomputed``: the same with the QA limits given in the processing config,
  so every log's QA is recomputed (decode and segment every frame again): what the build
  cost before it reused the record; the two datasets are checked identical;
* ``full+resize``: full-resolution decode, then ``cv2.resize`` (area) to the same size,
  then the same processing (what the build would cost without reduced decode);
* ``full-res segment``: full-resolution decode and segmentation at full size;
* ``reduced, N workers``: the shipped build with a process pool.

With ``--engine ray`` it compares the engines instead, on the same logs and the same
number of workers, after a one-log warm-up build that fixes the crop scale (so every log
runs in parallel on both): the local pool, then Ray (started here with ``--workers`` CPUs; its
start-up is reported apart, as a cluster is already running in use) cold (fresh worker
processes, as the pool's) and warm (workers kept from the cold build). Ray's overhead per
log is its extra time over the pool's divided by the logs (``ray start+cold`` adds the
start-up: what one build on a Ray started for it costs); from the measured per-log cost
the time for 10 000 logs on N nodes of ``--node-cpus`` CPUs follows. Both datasets are
checked byte-identical.

Frames/s counts the D = 150 clip frames per video. Bytes: ``frames.npy`` per video and
the whole dataset folder per video, against the paper's materialized float32 windows
(138 × 12 × 40 × 100 × 4 B ≈ 26.5 MB per video).
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import cv2
import numpy as np

from visclab.collection.session import SessionOptions
from visclab.masks.segmenters import make_segmenter
from visclab.processing import ProcessingConfig, build_dataset
from visclab.processing.crop import crop_and_resize, resolve_scale
from visclab.processing.from_logs import clip_positions, open_log
from visclab.processing.options import BuildOptions
from visclab.qa import QaLimits

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out" / "bench_build"
PAPER_WINDOW_BYTES = 138 * 12 * 40 * 100 * 4


def record_logs(episodes: int) -> list[Path]:
    from visclab.collection import record_session

    logs_dir = OUT / "sessions"
    existing = sorted(logs_dir.glob("*/episodes/*.mcap"))
    if len(existing) >= episodes:
        return existing[:episodes]
    shutil.rmtree(logs_dir, ignore_errors=True)
    repetitions = max(1, -(-episodes // 2))  # smoke protocol: 2 samples
    result = record_session(
        ROOT / "protocols" / "smoke.yaml",
        SessionOptions(
            fast=True, yes=True, out=logs_dir, repetitions=repetitions, resolution=(1920, 1440)
        ),
    )
    return sorted(result.episodes)[:episodes]


def full_decode_resize(logs: list[Path], config: ProcessingConfig, reduce: int) -> float:
    """Seconds for the same processing on full-resolution decodes resized by ``reduce``."""
    segmenter = make_segmenter(config)
    started = time.perf_counter()
    for path in logs:
        reader = open_log(path)
        first, _ = clip_positions(reader, config)
        images = []
        for frame in reader.frames(first, first + config.frames, reduce=1):
            h, w = frame.image.shape[:2]
            images.append(
                cv2.resize(frame.image, (w // reduce, h // reduce), interpolation=cv2.INTER_AREA)
            )
        masks = segmenter.segment_many(images)
        config = resolve_scale(config, masks, str(path))
        crop_and_resize(masks, config, str(path))
    return time.perf_counter() - started


def timed_build(logs: list[Path], name: str, config: ProcessingConfig, workers: int):
    out = OUT / "datasets" / name
    started = time.perf_counter()
    store = build_dataset(logs, out, config, options=BuildOptions(workers=workers, force=True))
    return time.perf_counter() - started, store


def compare_engines(logs: list[Path], workers: int, node_cpus: int) -> dict[str, object]:
    """Local pool against Ray at ``workers`` workers on ``logs`` (see the module doc)."""
    from visclab.processing.engines import LocalEngine, RayEngine

    # A warm-up build fixes the crop scale (so every log runs in parallel on both engines,
    # none alone on the driver first) and warms the page cache and the driver's imports.
    config = build_dataset(
        logs[:1],
        OUT / "datasets" / "engine-warmup",
        ProcessingConfig(),
        options=BuildOptions(force=True),
    ).config
    frames = 150 * len(logs)
    seconds: dict[str, float] = {}
    stores = {}

    def build(name: str, engine) -> None:
        started = time.perf_counter()
        stores[name] = build_dataset(
            logs,
            OUT / "datasets" / f"engine-{name}",
            config,
            options=BuildOptions(engine=engine, force=True),
        )
        seconds[name] = time.perf_counter() - started

    build("local", LocalEngine(workers))
    started = time.perf_counter()
    ray_engine = RayEngine(workers)
    ray_start_s = time.perf_counter() - started
    with ray_engine:
        build("ray cold", ray_engine)
        build("ray warm", ray_engine)
    for name in ("ray cold", "ray warm"):
        for file in ("frames.npy", "manifest.json"):
            same = (stores[name].path / file).read_bytes() == (
                stores["local"].path / file
            ).read_bytes()
            if not same:
                raise SystemExit(f"{name}: {file} differs from the local build")
    seconds["ray start+cold"] = ray_start_s + seconds["ray cold"]  # Ray started per build
    print(f"\n{len(logs)} logs, {workers} workers; Ray start-up {ray_start_s:.2f} s")
    print(f"{'engine':<15} {'s':>8} {'frames/s':>10} {'overhead/log s':>15} {'overhead':>9}")
    local_s = seconds["local"]
    rows: dict[str, dict[str, float]] = {}
    for name, value in seconds.items():
        overhead = (value - local_s) / len(logs)
        rows[name] = {
            "seconds": value,
            "frames_per_s": frames / value,
            "overhead_per_log_s": overhead,
            "overhead_fraction": value / local_s - 1,
        }
        print(
            f"{name:<15} {value:>8.2f} {frames / value:>10.1f} {overhead:>15.3f} "
            f"{value / local_s - 1:>8.1%}"
        )
    per_log_cpu_s = seconds["ray warm"] * workers / len(logs)
    print(f"\n10 000 logs at {per_log_cpu_s:.2f} CPU-s per log (Ray, warm), {node_cpus} CPUs/node:")
    estimate = {}
    for nodes in (1, 4, 16, 64):
        hours = 10_000 * per_log_cpu_s / (nodes * node_cpus) / 3600
        estimate[str(nodes)] = hours
        print(f"  {nodes:>3} nodes: {hours:6.2f} h")
    print("  (CPU-bound estimate; object-store bandwidth and the driver's store writer are")
    print("   not in it: the driver holds every clip until the dataset is written)")
    return {
        "episodes": len(logs),
        "workers": workers,
        "ray_start_s": ray_start_s,
        "engines": rows,
        "node_cpus": node_cpus,
        "hours_for_10000_logs_by_nodes": estimate,
        "byte_identical": True,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=None, help="default 4 (40 with ray)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--engine", choices=("local", "ray"), default="local")
    parser.add_argument("--node-cpus", type=int, default=16, help="CPUs per node (estimate)")
    args = parser.parse_args()
    cv2.setNumThreads(1)  # compare like with like: one core per process
    if args.engine == "ray":
        logs = record_logs(args.episodes or 40)
        summary = compare_engines(logs, args.workers, args.node_cpus)
        (OUT / "bench_build_engines.json").write_text(json.dumps(summary, indent=2) + "\n")
        print(f"\nwritten {OUT / 'bench_build_engines.json'}")
        return
    args.episodes = args.episodes or 4

    t0 = time.perf_counter()
    logs = record_logs(args.episodes)
    print(f"logs: {len(logs)} episodes at 1920x1440 ({time.perf_counter() - t0:.1f} s to get)")
    frames = 150 * len(logs)
    config = ProcessingConfig()
    results: dict[str, dict[str, float]] = {}

    seconds, store = timed_build(logs, "reduced", config, workers=1)
    reduce = store.videos[0].details.decode_reduce
    results["reduced"] = {"seconds": seconds, "reduce": reduce}
    seconds, again = timed_build(
        logs, "qa-recomputed", config.model_copy(update={"qa_limits": QaLimits()}), workers=1
    )
    results["reduced, QA recomputed"] = {"seconds": seconds}
    same = np.array_equal(again.frames, store.frames) and [v.id for v in again.videos] == [
        v.id for v in store.videos
    ]
    print(f"QA reused and recomputed: identical datasets: {same}")
    seconds = full_decode_resize(logs, config, reduce)
    results["full+resize"] = {"seconds": seconds}
    seconds, _ = timed_build(
        logs, "fullres", config.model_copy(update={"segment_min_width_px": 100_000}), workers=1
    )
    results["full-res segment"] = {"seconds": seconds}
    if args.workers > 1:
        seconds, _ = timed_build(logs, "workers", config, workers=args.workers)
        results[f"reduced, {args.workers} workers"] = {"seconds": seconds}

    print(f"\n{'variant':<22} {'s':>8} {'frames/s':>10} {'vs full+resize':>15}")
    base = results["full+resize"]["seconds"]
    for name, row in results.items():
        row["frames_per_s"] = frames / row["seconds"]
        print(
            f"{name:<22} {row['seconds']:>8.2f} {row['frames_per_s']:>10.1f} "
            f"{base / row['seconds']:>14.2f}x"
        )

    frames_bytes = (store.path / "frames.npy").stat().st_size
    folder_bytes = store.nbytes
    per_video = frames_bytes / len(store.videos)
    per_video_all = folder_bytes / len(store.videos)
    unpacked = int(np.prod(store.frames.shape[1:])) * 150
    print(
        f"\nstored bytes per video: frames.npy {per_video:,.0f} B "
        f"(1/{PAPER_WINDOW_BYTES / per_video:,.0f} of {PAPER_WINDOW_BYTES:,} B float32 windows); "
        f"whole folder {per_video_all:,.0f} B (1/{PAPER_WINDOW_BYTES / per_video_all:,.0f}); "
        f"uint8 unpacked would be {unpacked:,} B (1/{PAPER_WINDOW_BYTES / unpacked:.0f})"
    )
    summary = {
        "episodes": len(logs),
        "frames": frames,
        "results": results,
        "bytes_per_video_frames": per_video,
        "bytes_per_video_folder": per_video_all,
        "paper_window_bytes_per_video": PAPER_WINDOW_BYTES,
    }
    (OUT / "bench_build.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"\nwritten {OUT / 'bench_build.json'}")


if __name__ == "__main__":
    main()
