"""Synthetic sloshing-mask datasets for tests, benchmarks and trying the models quickly.

A "video" is a fluid strip whose free surface tilts back and forth with a damped
oscillation; thicker fluids settle faster and oscillate more slowly, so class and
viscosity are visible in the motion as in the lab (but far simpler than the simulated lab
in :mod:`visclab.sim`, which needs recording and processing first).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from visclab.formats.dataset_manifest import SURFACE_MOTION_MEASURE
from visclab.masks.surface import MOTION_FRAMES, surface_motion_percent
from visclab.processing import ProcessingConfig, VideoEntry, write_store


def sloshing_clip(
    viscosity_cp: float, rng: np.random.Generator, frames: int, height: int, width: int
) -> np.ndarray:
    """(frames, height, width) uint8 0/1 masks of a damped sloshing strip."""
    damping_per_frame = 0.02 + 0.12 * np.log10(viscosity_cp + 1.0)
    period_frames = 6.0 + 3.0 * np.log10(viscosity_cp + 1.0)
    amplitude_px = height * 0.35 * rng.uniform(0.85, 1.15)
    phase = rng.uniform(-0.3, 0.3)
    t = np.arange(frames)[:, None]
    x = (np.arange(width)[None, :] - width / 2) / (width / 2)
    decay = np.exp(-damping_per_frame * t)
    tilt = amplitude_px * decay * np.cos(2 * np.pi * t / period_frames + phase)
    surface = height * 0.5 + rng.uniform(-1, 1) + tilt * x  # (frames, width), row from top
    rows = np.arange(height)[None, :, None]
    return (rows >= surface[:, None, :]).astype(np.uint8)


def write_synthetic_dataset(
    out: Path,
    levels: dict[str, tuple[str, float]],
    videos_per_level: int,
    *,
    frames: int = 150,
    window: int = 12,
    height: int = 40,
    width: int = 100,
    seed: int = 0,
    test_fraction: float = 0.2,
):  # -> DatasetStore
    """Write a dataset with ``write_store``; ``levels``: sample → (fluid class, cP).

    Each entry carries the surface motion of its clip (the clips are the only masks there
    are), for clips long enough for it."""

    rng = np.random.default_rng(seed)
    config = ProcessingConfig(frames=frames, window=window, height=height, width=width)
    entries, clips = [], []
    for sample, (fluid_class, viscosity_cp) in levels.items():
        for repetition in range(videos_per_level):
            clip = sloshing_clip(viscosity_cp, rng, frames, height, width)
            entries.append(
                VideoEntry(
                    id=f"{sample}-{repetition:02d}",
                    sample=sample,
                    fluid_class=fluid_class,
                    viscosity_cp=viscosity_cp,
                    source=f"synthetic://{sample}/{repetition}",
                    sha256="0" * 64,
                    repetition=repetition,
                    surface_motion_percent=(
                        surface_motion_percent(clip) if frames >= MOTION_FRAMES else None
                    ),
                    surface_motion_measure=(
                        SURFACE_MOTION_MEASURE if frames >= MOTION_FRAMES else None
                    ),
                )
            )
            clips.append(clip)
    return write_store(
        out, entries, clips, config, test_fraction=test_fraction, seed=seed, kind="mask_videos"
    )
