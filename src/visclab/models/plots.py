"""The report's figures (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from visclab.atomic_file import FileWriteError, make_dirs, write_atomic
from visclab.models.errors import ModelError


def _save(fig, path: Path) -> Path:
    """Write ``fig`` as a PNG atomically: a full or read-only disk leaves no half-written
    plot (an older one stays whole).

    Raises:
        ModelError: the plot cannot be written.
    """

    try:
        make_dirs(path.parent)
        fig.tight_layout()
        write_atomic(path, lambda stream: fig.savefig(stream, format="png", dpi=120))
    except FileWriteError as error:
        raise ModelError(f"cannot write the plot: {error}") from error
    finally:
        plt.close(fig)
    return path


def confusion_matrix_png(matrix: np.ndarray, classes: list[str], path: Path, title: str) -> Path:
    """Rows: true class; columns: predicted; cells: window counts (share of the row)."""
    fig, ax = plt.subplots(figsize=(1.2 * len(classes) + 2.5, 1.0 * len(classes) + 2))
    shares = matrix / np.maximum(matrix.sum(axis=1, keepdims=True), 1)
    ax.imshow(shares, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(classes)):
        for j in range(len(classes)):
            ax.text(
                j,
                i,
                f"{matrix[i, j]}\n{shares[i, j]:.0%}",
                ha="center",
                va="center",
                color="white" if shares[i, j] > 0.5 else "black",
                fontsize=9,
            )
    ax.set_xticks(range(len(classes)), classes, rotation=30, ha="right")
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title)
    return _save(fig, path)


def pca_png(
    points: np.ndarray,
    groups: list[str],
    trajectory: np.ndarray,
    trajectory_label: str,
    path: Path,
    explained: tuple[float, float],
    order: list[str] | None = None,
) -> Path:
    """(a) test latents in the first two principal components, by group; (b) one video's
    windows in time order over the same plane."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    names = [n for n in (order or []) if n in groups] or list(dict.fromkeys(groups))
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    group_array = np.array(groups)
    for index, name in enumerate(names):
        mask = group_array == name
        axes[0].scatter(
            points[mask, 0], points[mask, 1], s=8, alpha=0.6, color=cmap(index), label=name
        )
    axes[0].legend(fontsize=8, markerscale=2)
    axes[0].set_title("test windows")
    axes[1].scatter(points[:, 0], points[:, 1], s=6, color="0.85")
    order = np.arange(len(trajectory))
    axes[1].plot(trajectory[:, 0], trajectory[:, 1], color="0.4", linewidth=0.8)
    sc = axes[1].scatter(trajectory[:, 0], trajectory[:, 1], c=order, cmap="cool", marker="x", s=25)
    fig.colorbar(sc, ax=axes[1], label="window start (frames)")
    axes[1].set_title(f"one video in time order: {trajectory_label}")
    for ax in axes:
        ax.set_xlabel(f"PC1 ({explained[0]:.1%} variance)")
        ax.set_ylabel(f"PC2 ({explained[1]:.2%} variance)")
    return _save(fig, path)


def reconstructions_png(
    window: np.ndarray, output: np.ndarray, path: Path, title: str, max_frames: int = 6
) -> Path:
    """Rows: input, output (sigmoid), output thresholded at 0.5; columns: frames."""
    frames = np.linspace(0, window.shape[0] - 1, num=min(max_frames, window.shape[0])).astype(int)
    rows = [("input", window), ("output", output), ("thresholded", (output >= 0.5).astype(float))]
    fig, axes = plt.subplots(3, len(frames), figsize=(2.2 * len(frames), 3.2), squeeze=False)
    for r, (name, data) in enumerate(rows):
        for c, frame in enumerate(frames):
            ax = axes[r, c]
            ax.imshow(data[frame], cmap="gray", vmin=0, vmax=1, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"frame {frame}", fontsize=8)
            if c == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def viscosity_png(
    series: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], path: Path
) -> Path:
    """Predicted vs true viscosity, log–log: windows (dots) and video means (markers).

    ``series``: scheme → (window true, window predicted, video true, video predicted), cP.
    """
    fig, ax = plt.subplots(figsize=(6, 5.5))
    markers = {"frozen": "s", "unfrozen": "o", "unpretrained": "^"}
    everything = []
    for index, (scheme, (w_true, w_pred, v_true, v_pred)) in enumerate(series.items()):
        color = plt.get_cmap("tab10")(index)
        jitter = 10 ** np.random.default_rng(index).uniform(-0.01, 0.01, len(w_true))
        ax.scatter(w_true * jitter, np.clip(w_pred, 1e-3, None), s=3, alpha=0.15, color=color)
        ax.scatter(
            v_true,
            np.clip(v_pred, 1e-3, None),
            s=45,
            marker=markers.get(scheme, "o"),
            facecolor="none",
            edgecolor=color,
            label=f"{scheme} (video mean)",
        )
        everything += [w_true, np.clip(w_pred, 1e-3, None)]
    values = np.concatenate(everything)
    low, high = values.min() / 1.5, values.max() * 1.5
    ax.plot([low, high], [low, high], "k--", linewidth=0.8, label="ideal")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(low, high)
    ax.set_ylim(low, high)
    ax.set_xlabel("label viscosity (cP)")
    ax.set_ylabel("predicted viscosity (cP)")
    ax.legend(fontsize=8)
    ax.set_title("test set: predicted vs true (dots: windows)")
    return _save(fig, path)


def training_curves_png(csv_paths: dict[str, Path], path: Path) -> Path | None:
    """Train/validation loss per epoch for every metrics CSV present."""
    curves = {}
    for name, csv_path in csv_paths.items():
        if csv_path.is_file():
            with csv_path.open() as handle:
                rows = list(csv.DictReader(handle))
            if rows:
                curves[name] = rows
    if not curves:
        return None
    fig, axes = plt.subplots(1, len(curves), figsize=(4.5 * len(curves), 3.5), squeeze=False)
    for ax, (name, rows) in zip(axes[0], curves.items(), strict=True):
        epochs = [int(r["epoch"]) for r in rows]
        ax.plot(epochs, [float(r["train_loss"]) for r in rows], label="train")
        ax.plot(epochs, [float(r["val_loss"]) for r in rows], label="test (validation)")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=8)
    return _save(fig, path)
