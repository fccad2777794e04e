"""Tiny synthetic datasets written with the real dataset store (``write_store``); see
:mod:`visclab.models.synthetic` for what a synthetic video looks like."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from visclab.models.architecture import ArchitectureConfig
from visclab.models.synthetic import write_synthetic_dataset

HEIGHT, WIDTH, FRAMES, WINDOW = 16, 32, 24, 12
TINY_ARCH = ArchitectureConfig(
    channels=(4, 8, 8), fc_hidden=(64,), latent_dim=16, head_hidden=(32, 32)
)


def write_synthetic(
    out: Path,
    levels: dict[str, tuple[str, float]],
    videos_per_level: int,
    seed: int = 0,
    test_fraction: float = 0.25,
    frames: int = FRAMES,
):
    """``levels``: sample name → (fluid class, viscosity cP); tiny frames."""
    return write_synthetic_dataset(
        out,
        levels,
        videos_per_level,
        frames=frames,
        window=WINDOW,
        height=HEIGHT,
        width=WIDTH,
        seed=seed,
        test_fraction=test_fraction,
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
    write_synthetic(out, CLASS_LEVELS, videos_per_level=6)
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
