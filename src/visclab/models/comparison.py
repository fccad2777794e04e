"""``compare``: evaluated runs side by side, with mean ± std — e.g. one run per fold.

The paper reports its figures over repeated train/test splits. Here each split is a run
(``train autoencoder --fold K``), each run is evaluated on its own test videos
(``evaluate``), and this module reads what ``evaluate`` stored in each ``config.json``:
nothing is recomputed, so comparing is instant. A run whose weights changed after it was
evaluated is refused rather than reported with stale figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from visclab.atomic_file import FileWriteError, make_dirs, overwrite_refusal, write_text_atomic
from visclab.models.checkpoint import file_sha256
from visclab.models.clip_head import CLIP_HEAD_FILE
from visclab.models.errors import ModelError
from visclab.models.run import (
    AUTOENCODER_FILE,
    CLASSIFIER_FILE,
    SCHEMES,
    Run,
    autoencoder_file,
    regressor_file,
)

WEIGHT_FILES = (
    AUTOENCODER_FILE,
    CLASSIFIER_FILE,
    CLIP_HEAD_FILE,
    *(regressor_file(s) for s in SCHEMES),
)
"""The files an evaluation depends on; their sha256 at evaluation time are kept with it."""


def evaluated_weights(run: Run) -> dict[str, str]:
    """sha256 of the run's weight files as recorded now (what an evaluation is stamped with),
    the autoencoder snapshot the clip head reads among them."""
    names = list(WEIGHT_FILES)
    head = run.record.clip_head
    if head is not None and head.encoder_epoch is not None:
        names.append(autoencoder_file(head.encoder_epoch))
    return {name: sha for name in names if (sha := run.sha256(name)) and run.has(name)}


def changed_weight_files(run: Run, stamp: dict[str, str]) -> list[str]:
    """The stamped weight files whose bytes on disk no longer have the stamped sha256
    (re-hashed: an edit that bypassed ``config.json`` is caught too), or that vanished."""
    changed = []
    for name, sha in sorted(stamp.items()):
        path = run.file(name)
        try:
            same = path.is_file() and file_sha256(path) == sha
        except OSError:
            same = False
        if not same:
            changed.append(name)
    return changed


@dataclass
class RunFigures:
    """One evaluated run's headline figures (NaN where the run lacks that part)."""

    name: str
    fold: int | None
    dataset_hash: str
    test_videos: int
    reconstruction_mse: float
    window_accuracy: float = math.nan
    video_accuracy: float = math.nan
    window_mae_cp: dict[str, float] = field(default_factory=dict)
    video_mae_cp: dict[str, float] = field(default_factory=dict)

    @classmethod
    def of(cls, run: Run) -> RunFigures:
        record = run.record
        summary = record.evaluation
        if summary is None:
            raise ModelError(
                f"run {run.path} has not been evaluated: run `visclab evaluate {run.path}` first"
            )
        if summary.weights != evaluated_weights(run):
            raise ModelError(
                f"run {run.path} was trained further after it was evaluated, so its stored "
                f"figures are stale: run `visclab evaluate {run.path}` again"
            )
        changed = changed_weight_files(run, summary.weights)
        if changed:
            raise ModelError(
                f"run {run.path}: {', '.join(changed)} changed on disk after it was evaluated "
                "(its sha256 no longer matches): the stored figures do not describe these "
                "weights; restore the run folder or retrain, then `visclab evaluate` again"
            )
        classification = summary.classification
        regression = summary.regression or {}
        return cls(
            name=run.path.name,
            fold=record.autoencoder.training.fold,
            dataset_hash=record.dataset.config_hash,
            test_videos=summary.test_videos,
            reconstruction_mse=summary.reconstruction_mse,
            window_accuracy=classification.window_accuracy if classification else math.nan,
            video_accuracy=classification.video_accuracy if classification else math.nan,
            window_mae_cp={s: r.window_mae_cp for s, r in regression.items()},
            video_mae_cp={s: r.video_mae_cp for s, r in regression.items()},
        )


@dataclass
class Comparison:
    runs: list[RunFigures]

    @property
    def schemes(self) -> list[str]:
        present = {s for run in self.runs for s in run.window_mae_cp}
        return [s for s in SCHEMES if s in present]

    @property
    def has_classification(self) -> bool:
        return any(not math.isnan(run.window_accuracy) for run in self.runs)

    @property
    def mixed_datasets(self) -> bool:
        return len({run.dataset_hash for run in self.runs}) > 1

    def columns(self) -> list[tuple[str, list[float], str]]:
        """(heading, one value per run, format) for every figure some run has."""
        columns = [("recon. MSE", [r.reconstruction_mse for r in self.runs], ".5f")]
        if self.has_classification:
            columns += [
                ("window acc.", [r.window_accuracy for r in self.runs], ".1%"),
                ("video acc.", [r.video_accuracy for r in self.runs], ".1%"),
            ]
        for scheme in self.schemes:
            columns += [
                (
                    f"{scheme} MAE windows (cP)",
                    [r.window_mae_cp.get(scheme, math.nan) for r in self.runs],
                    ".3f",
                ),
                (
                    f"{scheme} MAE videos (cP)",
                    [r.video_mae_cp.get(scheme, math.nan) for r in self.runs],
                    ".3f",
                ),
            ]
        return columns

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: a figure a run lacks is null."""
        return _without_nan(
            {
                "runs": [vars(run) for run in self.runs],
                "mean_std": {
                    heading: list(mean_std(values)) for heading, values, _ in self.columns()
                },
            }
        )


def mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (n − 1) over the runs that have the figure."""
    present = np.array([v for v in values if not math.isnan(v)], dtype=float)
    if len(present) == 0:
        return math.nan, math.nan
    std = float(present.std(ddof=1)) if len(present) > 1 else math.nan
    return float(present.mean()), std


def compare_runs(paths: list[Path]) -> Comparison:
    """Raises ModelError: no runs, a path that is not a run, or one not (freshly) evaluated."""
    if not paths:
        raise ModelError("no runs to compare: pass run folders, e.g. `visclab compare runs/*`")
    return Comparison([RunFigures.of(Run.open(path)) for path in paths])


def comparison_markdown(comparison: Comparison) -> str:
    columns = comparison.columns()
    header = ["run", "fold", "test videos", *(heading for heading, _, _ in columns)]
    lines = [
        f"# {len(comparison.runs)} evaluated runs",
        "",
        "| " + " | ".join(header) + " |",
        "|---" * len(header) + "|",
    ]
    for i, run in enumerate(comparison.runs):
        cells = [run.name, "—" if run.fold is None else str(run.fold), str(run.test_videos)]
        cells += [_cell(values[i], spec) for _, values, spec in columns]
        lines.append("| " + " | ".join(cells) + " |")
    summary = []
    for _, values, spec in columns:
        mean, std = mean_std(values)
        summary.append(_cell(mean, spec) + ("" if math.isnan(std) else f" ± {_cell(std, spec)}"))
    lines.append("| **mean ± std** | | | " + " | ".join(summary) + " |")
    lines += [
        "",
        "std is the sample standard deviation (n − 1) over the runs that have the figure. "
        "Paper: 97.1 % window accuracy (5 fluids); MAE 1.955 / 0.258 / 17.881 cP over "
        "windows for frozen / unfrozen / unpretrained.",
    ]
    if comparison.mixed_datasets:
        lines += [
            "",
            "**Warning:** these runs were trained on datasets with different processing "
            "configs; their figures are not measured on the same data.",
        ]
    return "\n".join(lines) + "\n"


def _without_nan(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _without_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_without_nan(v) for v in value]
    return value


def _cell(value: float, spec: str) -> str:
    return "—" if math.isnan(value) else format(value, spec)


def check_markdown_path(out: Path, *, overwrite: bool = False) -> None:
    """Fail before any work when ``compare --out`` may not write ``out``: a name other
    than ``.md`` (``--out sessions/s1/session.json`` must not replace a record with a
    table), a folder, or an existing file without ``overwrite``.

    Raises:
        ModelError: what is wrong and what to do.
    """
    if out.suffix.lower() != ".md":
        raise ModelError(f"--out {out}: the table is Markdown, give a .md file name")
    if out.is_dir():
        raise ModelError(f"--out {out} is a folder: give a .md file name")
    refusal = overwrite_refusal(out, overwrite, "--overwrite")
    if refusal is not None:
        raise ModelError(refusal)


def write_markdown(out: Path, text: str) -> None:
    """Write ``text`` to ``out`` atomically (the old file stays whole on any failure).

    Raises:
        ModelError: the folder cannot be created or written (full, read-only).
    """
    try:
        make_dirs(out.parent)
        write_text_atomic(out, text)
    except FileWriteError as error:
        raise ModelError(str(error)) from error
