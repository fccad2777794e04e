"""The colour segmenter per frame: as shipped against its steps written as defined.

    .venv/bin/python benchmarks/bench_segment.py [--episodes 2] [--repeats 5]

Records ``--episodes`` simulated episodes of the demo's classification protocol at the
demo's 640 × 480 into ``benchmarks/out/bench_segment/`` once, decodes their clip frames as
the build does (full size at 640 px, and 1/2 as QA reads them), then times in the same run,
best of ``--repeats`` passes, milliseconds per frame:

* ``shipped``: :class:`ColorSegmenter` as it is: the threshold's background mean and fluid
  median read from the chroma histogram, the fluid strip labelled in its bounding box;
* ``by definition``: the same steps with the threshold taken from boolean selections of the
  chroma (``chroma[chroma <= otsu].mean()``, ``np.median(chroma[chroma > otsu])``) and the
  components labelled over the whole frame.

Both masks are checked identical on every frame.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from visclab.collection.session import SessionOptions
from visclab.masks.segmenters.color import ColorSegmenter
from visclab.stock_protocols import stock_protocol

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out" / "bench_segment"
# The definitions are the property tests' oracles; one copy serves both.
sys.path.insert(0, str(ROOT / "tests" / "processing"))
from segmenter_definitions import strip_by_definition, threshold_by_definition  # noqa: E402


class DefinitionSegmenter(ColorSegmenter):
    """The colour segmenter's steps as its module docstring defines them."""

    def threshold(self, chroma: np.ndarray) -> float:
        return threshold_by_definition(self, chroma)

    def keep_strip(self, mask: np.ndarray) -> np.ndarray:
        return strip_by_definition(mask, self.piece_fraction)


def clip_frames(episodes: int) -> dict[str, list[np.ndarray]]:
    from visclab.collection import record_session
    from visclab.episode_log import EpisodeReader

    logs = sorted((OUT / "sessions").glob("*/episodes/*.mcap"))
    if len(logs) < episodes:
        shutil.rmtree(OUT / "sessions", ignore_errors=True)
        result = record_session(
            stock_protocol("classification-5-fluids.yaml"),
            SessionOptions(
                fast=True,
                yes=True,
                out=OUT / "sessions",
                only=["water", "mango_juice"],
                repetitions=max(1, -(-episodes // 2)),
                resolution=(640, 480),
            ),
        )
        logs = sorted(result.episodes)
    frames: dict[str, list[np.ndarray]] = {"640 × 480": [], "320 × 240": []}
    for path in logs[:episodes]:
        reader = EpisodeReader(path)
        frames["640 × 480"] += [f.image for f in reader.frames(60, 210, reduce=1)]
        frames["320 × 240"] += [f.image for f in reader.frames(0, None, reduce=2)]
    return frames


def best_ms_per_frame(segment, images: list[np.ndarray], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        for image in images:
            segment(image)
        best = min(best, time.perf_counter() - started)
    return best / len(images) * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if args.episodes < 1 or args.repeats < 1:
        parser.error("--episodes and --repeats must be at least 1")
    cv2.setNumThreads(1)
    shipped = ColorSegmenter(piece_fraction=0.02)
    definition = DefinitionSegmenter(piece_fraction=0.02)
    print(f"{'frames':<12} {'n':>5} {'shipped ms':>11} {'definition ms':>14} {'speed-up':>9}")
    for size, images in clip_frames(args.episodes).items():
        for image in images:
            if not np.array_equal(shipped.segment(image), definition.segment(image)):
                raise SystemExit(f"{size}: the shipped mask differs from the definition's")
        fast = best_ms_per_frame(shipped.segment, images, args.repeats)
        slow = best_ms_per_frame(definition.segment, images, args.repeats)
        print(f"{size:<12} {len(images):>5} {fast:>11.3f} {slow:>14.3f} {slow / fast:>8.2f}×")


if __name__ == "__main__":
    main()
