"""Write throughput of EpisodeWriter vs a bare ``mcap`` writer loop, same run, same frames.

A handful of 1920 × 1440 JPEGs are encoded once (encoding is the camera thread's job, not
the writer's); then N frames are written through

* a bare ``mcap.writer.Writer`` loop (uncompressed chunks, 1 MiB default chunk size, fsync
  at the end) with the raw JPEG bytes as payload, and with each frame wrapped in a
  ``foxglove.CompressedImage`` by the protobuf library (the same on-disk messages as ours);
* ``EpisodeWriter`` (CompressedImage, time-based chunking, fsync + rename at close), with
  frames only and with 100 Hz robot state interleaved as in a recording.

MB/s counts JPEG bytes only. Target: EpisodeWriter ≥ 0.9 × the bare writer.

    .venv/bin/python benchmarks/bench_log_write.py [--frames 300] [--repeat 3] [--dir /tmp]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.writer import CompressionType, Writer

from visclab.episode_log.writer import EpisodeWriter
from visclab.formats.log_schema import CameraFrame, EpisodeMetadata, RobotStateSample

WIDTH, HEIGHT = 1920, 1440
FPS = 30.0
STATE_HZ = 100.0


def make_jpegs(count: int, quality: int = 90) -> list[bytes]:
    """Lab-like frames: white background, a dyed fluid column with a tilted surface, noise."""
    rng = np.random.default_rng(0)
    jpegs = []
    for k in range(count):
        image = np.full((HEIGHT, WIDTH, 3), 235, np.uint8)
        tilt = np.linspace(-60, 60, 500) * np.sin(k)
        top = (700 + tilt).astype(int)
        for i, x in enumerate(range(710, 1210)):
            image[top[i] : 1300, x] = (40, 90, 200)
        image = cv2.add(image, rng.integers(0, 12, image.shape, dtype=np.uint8))
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
        assert ok
        jpegs.append(data.tobytes())
    return jpegs


def _metadata() -> EpisodeMetadata:
    return EpisodeMetadata(
        episode_id="bench",
        session_id="bench",
        sample="water",
        repetition=0,
        fluid_class="water",
        viscosity_cp=1.0,
        viscosity_provenance="benchmark",
        camera_fps=FPS,
    )


def _state(time_ns: int) -> RobotStateSample:
    return RobotStateSample(
        time_ns, (0.1,) * 7, (0.0,) * 7, (0.5,) * 7, (0.02, 0.02), (0.4, 0.0, 0.2),
        (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 60.0), (0.0, 0.0, 0.0), 0.04, 60.0, True,
    )  # fmt: skip


def bench_episode_writer(
    path: Path, jpegs: list[bytes], frames: int, with_state: bool = False
) -> float:
    t0 = 1_765_000_000_000_000_000
    frame_ns, state_ns = int(1e9 / FPS), int(1e9 / STATE_HZ)
    start = time.perf_counter()
    with EpisodeWriter(path, _metadata()) as writer:
        next_state = t0
        for k in range(frames):
            t = t0 + k * frame_ns
            while with_state and next_state <= t:
                writer.write_state(_state(next_state))
                next_state += state_ns
            writer.write_frame(CameraFrame(jpegs[k % len(jpegs)], t, k, WIDTH, HEIGHT))
    return time.perf_counter() - start


def bench_bare_writer(
    path: Path, jpegs: list[bytes], frames: int, as_compressed_image: bool = False
) -> float:
    """The baseline: a plain loop over ``mcap.writer.Writer.add_message``.

    With ``as_compressed_image`` each frame is wrapped in a ``foxglove.CompressedImage``
    through the protobuf library (the message the design card puts on disk, as
    ``mcap-protobuf-support`` would write it); otherwise the raw JPEG bytes are the payload
    (not a valid episode log, but the floor of what any MCAP writer costs).
    """
    t0 = 1_765_000_000_000_000_000
    frame_ns = int(1e9 / FPS)
    start = time.perf_counter()
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start()
        schema = writer.register_schema("foxglove.CompressedImage", "protobuf", b"")
        channel = writer.register_channel("/camera/color", "protobuf", schema)
        for k in range(frames):
            t = t0 + k * frame_ns
            jpeg = jpegs[k % len(jpegs)]
            if as_compressed_image:
                message = CompressedImage(frame_id="camera", data=jpeg, format="jpeg")
                message.timestamp.FromNanoseconds(t)
                data = message.SerializeToString()
            else:
                data = jpeg
            writer.add_message(channel, log_time=t, data=data, publish_time=t, sequence=k)
        writer.finish()
        f.flush()
        os.fsync(f.fileno())  # the same durability EpisodeWriter gives at close
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--distinct", type=int, default=4, help="distinct JPEGs to cycle")
    parser.add_argument("--dir", type=Path, default=None, help="where to write (default: tmp)")
    args = parser.parse_args()

    t = time.perf_counter()
    jpegs = make_jpegs(args.distinct)
    encode_s = time.perf_counter() - t
    mean_kb = np.mean([len(j) for j in jpegs]) / 1e3
    payload_mb = sum(len(jpegs[k % len(jpegs)]) for k in range(args.frames)) / 1e6
    print(
        f"{args.distinct} JPEGs {WIDTH}x{HEIGHT} q90, mean {mean_kb:.0f} kB "
        f"(encoded in {encode_s / args.distinct * 1e3:.0f} ms each); "
        f"{args.frames} frames = {payload_mb:.0f} MB per run, best of {args.repeat}"
    )
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        folder = Path(tmp)
        runs = {
            "bare raw": bench_bare_writer,
            "bare protobuf": lambda p, j, n: bench_bare_writer(p, j, n, as_compressed_image=True),
            "episode": bench_episode_writer,
            "episode+state": lambda p, j, n: bench_episode_writer(p, j, n, with_state=True),
        }
        best = dict.fromkeys(runs, float("inf"))
        for r in range(args.repeat):
            for name, bench in runs.items():
                path = folder / f"{name.replace(' ', '-')}-{r}.mcap"
                best[name] = min(best[name], bench(path, jpegs, args.frames))
                os.unlink(path)
    mb_s = {name: payload_mb / seconds for name, seconds in best.items()}
    labels = {
        "bare raw": "bare mcap loop, raw JPEG payload",
        "bare protobuf": "bare mcap loop, CompressedImage (protobuf lib)",
        "episode": "EpisodeWriter, frames only",
        "episode+state": "EpisodeWriter, frames + 100 Hz robot state",
    }
    for name, label in labels.items():
        print(f"{label:47s}: {mb_s[name]:6.0f} MB/s  ({args.frames / best[name]:5.0f} frames/s)")
    for base in ("bare protobuf", "bare raw"):
        print(
            f"ratio EpisodeWriter / {base:13s}: {mb_s['episode'] / mb_s[base]:5.2f}x "
            f"(with state {mb_s['episode+state'] / mb_s[base]:4.2f}x; target >= 0.90x)"
        )
    print(f"real-time need at {FPS:g} fps: {payload_mb / args.frames * FPS:.1f} MB/s")


if __name__ == "__main__":
    main()
