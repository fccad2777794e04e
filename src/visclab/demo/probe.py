"""A short measurement of this machine, as loaded as it is now, that sizes the demo.

Two costs decide what fits in the budget: how fast the demo's model trains (windows per
second, for each thread count and precision worth trying) and how long one
simulated episode takes to record and to rebuild into a dataset. Both are measured on the
real code paths (training steps of the real model; two real episodes recorded and rebuilt)
for about half a minute, under whatever else the machine is running, so a busy machine
gets a smaller plan instead of an overrun.
"""

from __future__ import annotations

import io
import math
import multiprocessing
import os
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from visclab.formats.protocol import load_protocol
from visclab.processing.options import BuildOptions

TRAIN_PROBE_S = 1.5
# A setting whose first step alone takes this many times the fastest setting's step so far
# is measured by that step only: it cannot be the fastest. Once a bf16 setting is given up
# so, the other bf16 settings are not tried: the lack of fast bf16 kernels is the CPU's,
# whatever the layout or thread count (benchmarks/README.md, "The probe's settings").
SLOW_SETTING_FACTOR = 3.0
# Only channels_last_3d is probed: it was never slower than the contiguous layout, and each
# contiguous setting costs the probe seconds (benchmarks/README.md, "The probe's settings").
PROBED_CHANNELS_LAST = True
PROBE_EPISODES = 2  # recorded and rebuilt for real; the first one's warm-up is shared


@dataclass(frozen=True)
class TrainingSpeed:
    threads: int
    bf16: bool
    windows_per_s: float
    channels_last: bool = False
    first_step_only: bool = False  # given up after its warm-up step (a lower bound)


@dataclass(frozen=True)
class MachineProbe:
    """What the probe measured; ``best`` is the training setting the demo uses."""

    cpu_count: int
    device: str
    training: tuple[TrainingSpeed, ...]
    record_episode_s: float
    build_episode_s: float
    probe_s: float
    parallel_slowdown: float = 1.0

    @property
    def best(self) -> TrainingSpeed:
        return max(self.training, key=lambda speed: speed.windows_per_s)

    def episode_s(self, workers: int) -> float:
        """Seconds to record one episode and rebuild it (``workers`` build processes).

        Both costs were measured on real episodes in one process (recording's own threads
        included); building runs ``workers`` processes at once, so its share is scaled by
        how much slower work runs when that many processes share the machine as loaded as
        it is (:attr:`parallel_slowdown`, 1 on an idle machine)."""
        return self.record_episode_s + self.build_share_s(workers)

    def build_share_s(self, workers: int) -> float:
        """Seconds of the build stage per episode with ``workers`` build processes."""
        return self.build_episode_s / max(workers, 1) * self.parallel_slowdown

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["best"] = asdict(self.best)
        return data


def probe_machine(
    arch,
    *,
    batch_size: int,
    resolution: tuple[int, int],
    protocol: Path,
    scratch: Path,
    device: str = "auto",
) -> MachineProbe:
    """Measure training speed (threads × precision × memory format) and what one episode
    of ``protocol`` costs to record and to rebuild, on the real code paths (in a folder
    made and removed under ``scratch``)."""
    # Lazy: `visclab --help` must not load torch.
    import torch

    # Lazy: `visclab --help` must not load torch.
    from visclab.models.device import resolve_device, thread_options

    started = time.perf_counter()
    torch_device = resolve_device(device)
    cpu_count = os.cpu_count() or 1
    speeds: list[TrainingSpeed] = []
    if torch_device.type == "cuda":
        speeds.append(_training_speed(arch, batch_size, torch_device, cpu_count, True, False))
    else:
        previous = torch.get_num_threads()
        try:
            for threads in thread_options():
                torch.set_num_threads(threads)
                for bf16 in (False, True):
                    if bf16 and any(s.bf16 and s.first_step_only for s in speeds):
                        continue
                    fastest = max((s.windows_per_s for s in speeds), default=0.0)
                    speeds.append(
                        _training_speed(
                            arch,
                            batch_size,
                            torch_device,
                            threads,
                            bf16,
                            PROBED_CHANNELS_LAST,
                            give_up_after_s=(
                                SLOW_SETTING_FACTOR * batch_size / fastest if fastest else None
                            ),
                        )
                    )
        finally:
            torch.set_num_threads(previous)
    speeds = sound_speeds(speeds)
    record_episode_s, build_episode_s = _episode_costs(protocol, resolution, scratch)
    slowdown = parallel_slowdown(min(cpu_count, 2))
    return MachineProbe(
        cpu_count=cpu_count,
        device=str(torch_device),
        training=tuple(speeds),
        record_episode_s=record_episode_s,
        build_episode_s=build_episode_s,
        probe_s=time.perf_counter() - started,
        parallel_slowdown=slowdown,
    )


def sound_speeds(speeds: list[TrainingSpeed]) -> list[TrainingSpeed]:
    """``speeds`` with every bf16 setting ruled out (0 windows/s) when one of them gave a
    non-finite loss: the machine's bf16 kernels are then unsound (now and then, from finite
    inputs), whichever layout or thread count happened to pass its few steps."""
    if not any(speed.bf16 and speed.windows_per_s == 0.0 for speed in speeds):
        return speeds
    return [replace(speed, windows_per_s=0.0) if speed.bf16 else speed for speed in speeds]


def _training_speed(
    arch,
    batch_size: int,
    device,
    threads: int,
    bf16: bool,
    channels_last: bool,
    give_up_after_s: float | None = None,
) -> TrainingSpeed:
    """Optimiser steps of the real model on random 0/1 windows for ~TRAIN_PROBE_S; only
    the warm-up step, its speed a lower bound, when that step took over ``give_up_after_s``."""
    # Lazy: `visclab --help` must not load torch.
    import torch

    # Lazy: `visclab --help` must not load torch.
    from visclab.models.architecture import Autoencoder
    from visclab.models.autoencoder_training import reconstruction_step
    from visclab.models.device import memory_format

    torch.manual_seed(0)
    model = memory_format(Autoencoder(arch).to(device), channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = (torch.rand(batch_size, 1, *arch.input_shape, device=device) > 0.5).float()

    finite = True

    def step() -> None:
        nonlocal finite
        finite &= math.isfinite(reconstruction_step(model, optimizer, x, device, bf16))
        if device.type == "cuda":
            torch.cuda.synchronize()

    began = time.perf_counter()
    step()  # warm-up: allocations, kernel selection
    steps, elapsed = 1, time.perf_counter() - began
    first_step_only = give_up_after_s is not None and elapsed > give_up_after_s
    if not first_step_only:
        steps, began = 0, time.perf_counter()
        while time.perf_counter() - began < TRAIN_PROBE_S or steps < 2:
            step()
            steps += 1
        elapsed = time.perf_counter() - began
    return TrainingSpeed(
        threads=threads,
        bf16=bf16,
        # A setting that gave a non-finite loss is never the fastest: it cannot train.
        windows_per_s=steps * batch_size / elapsed if finite else 0.0,
        channels_last=channels_last,
        first_step_only=first_step_only,
    )


def _cpu_task() -> float:
    """A fixed amount of single-threaded image work; returns its wall seconds."""
    # Lazy: `visclab --help` must not load cv2.
    import cv2

    cv2.setNumThreads(1)
    image = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    began = time.perf_counter()
    for _ in range(150):
        image = cv2.GaussianBlur(image, (7, 7), 0)
        cv2.imencode(".jpg", image)
    return time.perf_counter() - began


def _timed_after(barrier, results) -> None:  # a spawned process: module-level, picklable
    barrier.wait()
    results.put(_cpu_task())


def parallel_slowdown(processes: int) -> float:
    """How much slower the same work runs when ``processes`` processes do it at once than
    when one does it alone, on this machine as loaded as it is: ≈ 1 when that many cores
    are free, ≈ 2 for two processes when another job holds one of two cores."""
    if processes < 2:
        return 1.0
    context = multiprocessing.get_context("spawn")
    ratios = []
    for _ in range(2):  # one round alone is noisy on a shared machine
        alone = _cpu_task()
        barrier, results = context.Barrier(processes), context.Queue()
        children = [
            context.Process(target=_timed_after, args=(barrier, results)) for _ in range(processes)
        ]
        for child in children:
            child.start()
        together = [results.get(timeout=120) for _ in children]
        for child in children:
            child.join(timeout=30)
        ratios.append(float(np.mean(together)) / alone)
    return max(float(np.mean(ratios)), 1.0)


def _episode_costs(
    protocol: Path, resolution: tuple[int, int], scratch: Path
) -> tuple[float, float]:
    """Seconds per episode to record (simulated lab, as fast as it runs, QA at close) and
    to rebuild into a dataset (one process, QA and all), from :data:`PROBE_EPISODES` real
    episodes of the protocol's first sample in a scratch folder."""

    # Lazy: `visclab --help` must not load protobuf.
    from visclab.collection import SessionOptions, record_session

    # Lazy: `visclab --help` must not load cv2.
    from visclab.processing import build_dataset

    quiet = Console(file=io.StringIO())
    first_sample = load_protocol(protocol).samples[0].name
    with tempfile.TemporaryDirectory(prefix="probe-", dir=scratch) as folder:
        began = time.perf_counter()
        result = record_session(
            protocol,
            SessionOptions(
                robot="sim",
                camera="sim",
                out=Path(folder) / "sessions",
                only=[first_sample],
                repetitions=PROBE_EPISODES,
                fast=True,
                yes=True,
                resolution=resolution,
                console=quiet,
                session_id="probe",
            ),
        )
        record_s = (time.perf_counter() - began) / PROBE_EPISODES
        began = time.perf_counter()
        build_dataset(
            [result.session_dir],
            Path(folder) / "dataset",
            options=BuildOptions(test_fraction=0.0, val_fraction=0.0),
        )
        build_s = (time.perf_counter() - began) / PROBE_EPISODES
    return record_s, build_s
