"""A short measurement of this machine, as loaded as it is now, that sizes the demo.

Two costs decide what fits in the budget: how fast the demo's model trains (windows per
second, for each thread count and precision worth trying) and how long one simulated
episode takes to record and to rebuild into a dataset. Both are measured on the real
code paths for a few seconds, under whatever else the machine is running, so a busy
machine gets a smaller plan instead of an overrun.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

PROBE_FRAMES = 24
TRAIN_PROBE_S = 2.5
# Recording and building do more per frame than render + encode and decode + segment
# (robot state, the MCAP writer; reading and trimming the log, cropping, worker start-up),
# so the stages take a multiple of the probe's per-frame cost: on the idle 2-core machine
# 130 episodes at 640 × 480 recorded and built in 0.8 × what overheads of 1.3 and 3.0
# estimated, and 169 episodes in 0.76 × what 1.1 and 2.4 estimated (2026-12-15; the
# parallel slowdown, 1.05–1.28 there, was not measured yet), hence these.
RECORD_OVERHEAD = 0.95
BUILD_OVERHEAD = 2.0


@dataclass(frozen=True)
class TrainingSpeed:
    threads: int
    bf16: bool
    windows_per_s: float


@dataclass(frozen=True)
class MachineProbe:
    """What the probe measured; ``best`` is the training setting the demo uses."""

    cpu_count: int
    device: str
    training: tuple[TrainingSpeed, ...]
    record_frame_s: float
    build_frame_s: float
    probe_s: float
    parallel_slowdown: float = 1.0

    @property
    def best(self) -> TrainingSpeed:
        return max(self.training, key=lambda speed: speed.windows_per_s)

    def episode_s(self, frames_per_episode: int, clip_frames: int, workers: int) -> float:
        """Seconds to record one episode and rebuild it (``workers`` build processes).

        The per-frame costs were measured in one process; recording (tick and writer
        threads) and building (``workers`` processes) keep several cores busy, so they
        are scaled by how much slower work runs when that many processes share the
        machine as loaded as it is (:attr:`parallel_slowdown`, 1 on an idle machine)."""
        record = RECORD_OVERHEAD * self.record_frame_s * frames_per_episode
        build = BUILD_OVERHEAD * self.build_frame_s * clip_frames / max(workers, 1)
        return (record + build) * self.parallel_slowdown

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["best"] = asdict(self.best)
        return data


def probe_machine(
    arch, *, batch_size: int, resolution: tuple[int, int], device: str = "auto"
) -> MachineProbe:
    """Measure training speed (threads × precision) and the per-frame record/build cost."""
    import torch

    from visclab.models.device import resolve_device

    started = time.perf_counter()
    torch_device = resolve_device(device)
    cpu_count = os.cpu_count() or 1
    speeds: list[TrainingSpeed] = []
    if torch_device.type == "cuda":
        speeds.append(_training_speed(arch, batch_size, torch_device, cpu_count, bf16=True))
    else:
        threads_options = sorted({1, cpu_count})
        previous = torch.get_num_threads()
        try:
            for threads in threads_options:
                torch.set_num_threads(threads)
                for bf16 in (False, True):
                    speeds.append(_training_speed(arch, batch_size, torch_device, threads, bf16))
        finally:
            torch.set_num_threads(previous)
    record_frame_s, build_frame_s = _frame_costs(resolution)
    slowdown = parallel_slowdown(min(cpu_count, 2))
    return MachineProbe(
        cpu_count=cpu_count,
        device=str(torch_device),
        training=tuple(speeds),
        record_frame_s=record_frame_s,
        build_frame_s=build_frame_s,
        probe_s=time.perf_counter() - started,
        parallel_slowdown=slowdown,
    )


def _training_speed(arch, batch_size: int, device, threads: int, bf16: bool) -> TrainingSpeed:
    """Optimiser steps of the real model on random 0/1 windows for ~TRAIN_PROBE_S."""
    import torch

    from visclab.models.architecture import Autoencoder
    from visclab.models.autoencoder_training import reconstruction_step

    torch.manual_seed(0)
    model = Autoencoder(arch).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = (torch.rand(batch_size, 1, *arch.input_shape, device=device) > 0.5).float()

    def step() -> None:
        reconstruction_step(model, optimizer, x, device, bf16)
        if device.type == "cuda":
            torch.cuda.synchronize()

    step()  # warm-up: allocations, kernel selection
    steps, began = 0, time.perf_counter()
    while time.perf_counter() - began < TRAIN_PROBE_S or steps < 2:
        step()
        steps += 1
    elapsed = time.perf_counter() - began
    return TrainingSpeed(threads=threads, bf16=bf16, windows_per_s=steps * batch_size / elapsed)


def _cpu_task() -> float:
    """A fixed amount of single-threaded image work; returns its wall seconds."""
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
    import multiprocessing

    if processes < 2:
        return 1.0
    context = multiprocessing.get_context("spawn")
    ratios = []
    for _ in range(2):  # the VM's noise is ±15 % per round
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


def _frame_costs(resolution: tuple[int, int]) -> tuple[float, float]:
    """Seconds per frame to simulate + render + JPEG-encode, and to decode + segment."""
    import cv2

    from visclab.processing.config import ProcessingConfig
    from visclab.processing.from_logs import choose_reduce
    from visclab.processing.segmenters import make_segmenter
    from visclab.sim import SimConfig, SimLab

    width, height = resolution
    lab = SimLab(SimConfig(width_px=width, height_px=height, seed=0))
    frame_ns = 33_333_333
    lab.command_gripper(0.0, 60.0, 0.1, grasp=True)
    lab.advance_to(lab.time_ns + 10 * frame_ns)
    lab.command_linear_move((0.30, 0.0, 0.0), 1.0)
    jpegs: list[bytes] = []
    began = time.perf_counter()
    for _ in range(PROBE_FRAMES):
        lab.advance_to(lab.time_ns + frame_ns)
        _, data = cv2.imencode(".jpg", lab.render(), [cv2.IMWRITE_JPEG_QUALITY, 90])
        jpegs.append(data.tobytes())
    record_frame_s = (time.perf_counter() - began) / PROBE_FRAMES
    config = ProcessingConfig()
    flag = {
        1: cv2.IMREAD_COLOR,
        2: cv2.IMREAD_REDUCED_COLOR_2,
        4: cv2.IMREAD_REDUCED_COLOR_4,
        8: cv2.IMREAD_REDUCED_COLOR_8,
    }[choose_reduce(width, config)]
    segmenter = make_segmenter(config)
    began = time.perf_counter()
    images = [cv2.imdecode(np.frombuffer(data, np.uint8), flag) for data in jpegs]
    segmenter.segment_many(images)
    build_frame_s = (time.perf_counter() - began) / PROBE_FRAMES
    return record_frame_s, build_frame_s
