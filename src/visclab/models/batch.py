"""Batch prediction: one row per log or mask video, on a local pool or a Ray cluster.

Every input is processed with the run's dataset config exactly as :func:`predict` does;
a URL (``s3://…``) is read by the worker that predicts it. The table (``.csv``, or
``.parquet`` with pyarrow) names the run by the sha256 of its ``config.json``, which
itself holds the sha256 of every weights file.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from pydantic import BaseModel, ConfigDict

from visclab.atomic_file import overwrite_refusal, write_bytes_atomic, write_text_atomic
from visclab.errors import VisclabError
from visclab.models.errors import ModelError
from visclab.models.prediction import MASK_VIDEO_SUFFIXES, Prediction, predict
from visclab.processing.engines import LostWork
from visclab.storage import is_url, staged

TABLE_SUFFIXES = (".csv", ".parquet")
INPUT_PATTERNS = ("*.mcap", *(f"*{suffix}" for suffix in MASK_VIDEO_SUFFIXES))


class PredictionRow(BaseModel):
    """One input's prediction (``error`` set instead when it could not be predicted)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    source: str
    run_sha256: str
    error: str | None = None
    frames: int | None = None
    windows: int | None = None
    fluid_class: str | None = None
    class_vote_share: float | None = None
    class_probabilities: dict[str, float] | None = None  # mean over windows
    scheme: str | None = None
    viscosity_cp: float | None = None
    viscosity_std_cp: float | None = None
    clip_head_fluid_class: str | None = None  # the run's clip head: one answer per video
    clip_head_viscosity_cp: float | None = None
    clip_head_skipped: str | None = None  # why the clip head made no call
    in_range: str | None = None
    """The window heads' answers' training-range verdict: ``yes``, ``no``, or why it is
    unknown (:mod:`visclab.models.feature_range`)."""
    ood_distance: float | None = None
    ood_threshold: float | None = None
    clip_head_in_range: str | None = None  # the clip head's answer's verdict
    clip_head_ood_distance: float | None = None
    clip_head_ood_threshold: float | None = None

    def flat(self, classes: Sequence[str]) -> dict[str, object]:
        """The row as table columns: one ``p_<class>`` column per class of the run."""
        data = self.model_dump(exclude={"class_probabilities"})
        probabilities = self.class_probabilities or {}
        for name in classes:
            data[f"p_{name}"] = probabilities.get(name)
        return data


def run_sha256(run: Path) -> str:
    try:
        return hashlib.sha256((Path(run) / "config.json").read_bytes()).hexdigest()
    except OSError as error:
        raise ModelError(f"{run}: not a run folder ({error.strerror or error})") from None


def prediction_row(source: str, sha: str, prediction: Prediction) -> PredictionRow:
    probabilities = None
    if prediction.window_class_probs is not None and prediction.classes is not None:
        means = prediction.window_class_probs.mean(axis=0)
        probabilities = {
            c: round(float(p), 6) for c, p in zip(prediction.classes, means, strict=True)
        }
    return PredictionRow(
        source=source,
        run_sha256=sha,
        frames=prediction.frames,
        windows=len(prediction.window_starts),
        fluid_class=prediction.fluid_class,
        class_vote_share=prediction.class_vote_share,
        class_probabilities=probabilities,
        scheme=prediction.scheme,
        viscosity_cp=prediction.viscosity_cp,
        viscosity_std_cp=prediction.viscosity_std_cp,
        clip_head_fluid_class=prediction.clip_head_fluid_class,
        clip_head_viscosity_cp=prediction.clip_head_viscosity_cp,
        clip_head_skipped=prediction.clip_head_skipped,
        **_range_columns("", prediction.window_range),
        **_range_columns("clip_head_", prediction.clip_head_range),
    )


def _range_columns(prefix: str, verdict) -> dict[str, object]:
    """A verdict (:class:`~visclab.models.feature_range.RangeVerdict` or None) as the
    row's ``in_range``, ``ood_distance`` and ``ood_threshold``."""
    if verdict is None:
        return {}
    return {
        f"{prefix}in_range": verdict.column,
        f"{prefix}ood_distance": verdict.distance,
        f"{prefix}ood_threshold": verdict.threshold,
    }


def predict_source(
    source: Path | str, run: Path, sha: str, scheme: str | None, device: str
) -> PredictionRow:
    """One input's row; a user-fixable failure becomes the row's ``error``."""
    local: Path | None = None
    try:
        if not is_url(source):
            return prediction_row(
                str(source), sha, predict(run, source, scheme=scheme, device=device)
            )
        with staged(str(source)) as local:
            prediction = predict(run, local, scheme=scheme, device=device)
        return prediction_row(str(source), sha, prediction)
    except VisclabError as error:
        message = str(error)
        if local is not None:
            message = message.replace(str(local), str(source))
        return PredictionRow(source=str(source), run_sha256=sha, error=message)


def predict_many(
    run: Path,
    sources: Sequence[Path | str],
    engine,  # visclab.processing.engines.Engine
    *,
    scheme: str | None = None,
    device: str = "auto",
    on_progress: Callable[[str, str | None], None] | None = None,
) -> list[PredictionRow]:
    """Rows in the order of ``sources`` (whatever order the engine finishes them in)."""
    sha = run_sha256(run)
    task = functools.partial(predict_source, run=Path(run), sha=sha, scheme=scheme, device=device)
    rows: dict[int, PredictionRow] = {}
    for index, outcome in engine.imap_unordered(task, list(sources)):
        if isinstance(outcome, LostWork):
            outcome = PredictionRow(
                source=str(sources[index]), run_sha256=sha, error=outcome.reason
            )
        rows[index] = outcome
        if on_progress is not None:
            on_progress(outcome.source, outcome.error)
    return [rows[i] for i in sorted(rows)]


def check_table_path(out: Path, force: bool = True) -> Path:
    """``out`` if it names a table this module writes (.csv or .parquet), and, unless
    ``force``, no file that exists already."""
    out = Path(out)
    if out.suffix.lower() not in TABLE_SUFFIXES:
        raise ModelError(f"--out {out}: give a .csv or .parquet file")
    refusal = overwrite_refusal(out, force)
    if refusal is not None:
        raise ModelError(refusal)
    return out


def write_table(rows: Sequence[PredictionRow], classes: Sequence[str], out: Path) -> None:
    """``out`` (.csv or .parquet) with one row per input, written atomically."""
    out = check_table_path(out)
    suffix = out.suffix.lower()
    records = [row.flat(classes) for row in rows]
    columns = list(PredictionRow.model_fields)
    columns.remove("class_probabilities")
    columns += [f"p_{name}" for name in classes]
    if suffix == ".csv":
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows({k: _cell(v) for k, v in record.items()} for record in records)
        write_text_atomic(out, text.getvalue())
        return
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ModelError(
            f"--out {out}: Parquet needs pyarrow: pip install 'visclab[cluster]' (or write .csv)"
        ) from None
    table = pa.Table.from_pylist(records, schema=_schema(pa, columns))
    buffer = pa.BufferOutputStream()
    pq.write_table(table, buffer)
    write_bytes_atomic(out, buffer.getvalue().to_pybytes())


def _cell(value: object) -> object:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return value


def _schema(pa, columns: Sequence[str]):
    ints = {"frames", "windows"}
    texts = {
        "source",
        "run_sha256",
        "error",
        "fluid_class",
        "scheme",
        "clip_head_fluid_class",
        "clip_head_skipped",
        "in_range",
        "clip_head_in_range",
    }
    return pa.schema(
        [
            (c, pa.string() if c in texts else pa.int64() if c in ints else pa.float64())
            for c in columns
        ]
    )
