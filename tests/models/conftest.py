"""Tiny synthetic datasets written with the real dataset store (``write_store``).

A "video" is a fluid strip whose free surface tilts back and forth with a damped
oscillation; thicker fluids settle faster and oscillate more slowly, so class and
viscosity are visible in the motion, as in the lab.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from visclab.models.architecture import ArchitectureConfig
from visclab.processing import ProcessingConfig, VideoEntry, write_store

HEIGHT, WIDTH, FRAMES, WINDOW = 16, 32, 24, 12
TINY_ARCH = ArchitectureConfig(
    channels=(4, 8, 8), fc_hidden=(64,), latent_dim=16, head_hidden=(32, 32)
)


def sloshing_clip(
    viscosity_cp: float,
    rng: np.random.Generator,
    frames: int = FRAMES,
    height: int = HEIGHT,
    width: int = WIDTH,
) -> np.ndarray:
    """(frames, height, width) uint8 0/1 masks of a damped sloshing strip."""
    damping_per_frame = 0.02 + 0.12 * np.log10(viscosity_cp + 1.0)
    period_frames = 6.0 + 3.0 * np.log10(viscosity_cp + 1.0)
    amplitude_px = height * 0.35 * rng.uniform(0.85, 1.15)
    phase = rng.uniform(-0.3, 0.3)
    t = np.arange(frames)[:, None]
    x = (np.arange(width)[None, :] - width / 2) / (width / 2)
    tilt = (
        amplitude_px
        * np.exp(-damping_per_frame * t)
        * np.cos(2 * np.pi * t / period_frames + phase)
    )
    surface = height * 0.5 + rng.uniform(-1, 1) + tilt * x  # (frames, width), rows from the top
    rows = np.arange(height)[None, :, None]
    return (rows >= surface[:, None, :]).astype(np.uint8)


def write_synthetic(
    out: Path,
    levels: dict[str, tuple[str, float]],
    videos_per_level: int,
    seed: int = 0,
    test_fraction: float = 0.25,
    frames: int = FRAMES,
):
    """``levels``: sample name → (fluid class, viscosity cP)."""
    rng = np.random.default_rng(seed)
    config = ProcessingConfig(frames=frames, window=WINDOW, height=HEIGHT, width=WIDTH)
    entries, clips = [], []
    for sample, (fluid_class, viscosity_cp) in levels.items():
        for repetition in range(videos_per_level):
            entries.append(
                VideoEntry(
                    id=f"{sample}-{repetition:02d}",
                    sample=sample,
                    fluid_class=fluid_class,
                    viscosity_cp=viscosity_cp,
                    source=f"synthetic://{sample}/{repetition}",
                    sha256="0" * 64,
                    repetition=repetition,
                )
            )
            clips.append(sloshing_clip(viscosity_cp, rng, frames=frames))
    return write_store(
        out, entries, clips, config, test_fraction=test_fraction, seed=seed, kind="mask_videos"
    )


CLASS_LEVELS = {"water": ("water", 1.0), "dish_soap": ("dish_soap", 600.0)}
GLYCEROL_LEVELS = {
    "glycerol_0": ("glycerol", 1.01),
    "glycerol_50": ("glycerol", 6.05),
    "glycerol_90": ("glycerol", 234.6),
}


@pytest.fixture(scope="session")
def class_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("data") / "classes"
    write_synthetic(out, CLASS_LEVELS, videos_per_level=4)
    return out


@pytest.fixture(scope="session")
def glycerol_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("data") / "glycerol"
    write_synthetic(out, GLYCEROL_LEVELS, videos_per_level=4, seed=1, test_fraction=0.34)
    return out


@pytest.fixture
def tiny_arch() -> ArchitectureConfig:
    return TINY_ARCH


@pytest.fixture
def synthetic_writer() -> Callable[..., object]:
    return write_synthetic


def make_tiny_config(**overrides: object):
    from visclab.models.training import TrainConfig

    values: dict[str, object] = {
        "epochs": 3,
        "batch_size": 16,
        "lr": 1e-3,
        "num_threads": 1,
        "device": "cpu",
    }
    values.update(overrides)
    return TrainConfig(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="session")
def class_run(class_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run with an autoencoder and a classifier on the two-class dataset."""
    from visclab.models import train_autoencoder, train_classifier

    out = tmp_path_factory.mktemp("runs") / "classes"
    train_autoencoder(
        class_dataset, out, make_tiny_config(epochs=4), arch=TINY_ARCH, show_progress=False
    )
    train_classifier(out, device="cpu", num_threads=1)
    return out


@pytest.fixture(scope="session")
def glycerol_run(glycerol_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run with an autoencoder and all three regressors on the glycerol dataset."""
    from visclab.models import train_autoencoder, train_regressor

    out = tmp_path_factory.mktemp("runs") / "glycerol"
    train_autoencoder(
        glycerol_dataset, out, make_tiny_config(epochs=2), arch=TINY_ARCH, show_progress=False
    )
    for scheme in ("frozen", "unfrozen", "unpretrained"):
        train_regressor(
            out,
            scheme,
            make_tiny_config(epochs=3, augment=False),
            target="log_cp",
            show_progress=False,
        )
    return out


@pytest.fixture
def tiny_config() -> Callable[..., object]:
    """TrainConfig factory with tiny-test defaults (3 epochs, batch 16, lr 1e-3, CPU)."""
    return make_tiny_config


@pytest.fixture(scope="session")
def tiny_arch_session() -> ArchitectureConfig:
    return TINY_ARCH


@pytest.fixture(scope="session")
def tiny_config_session() -> Callable[..., object]:
    return make_tiny_config
