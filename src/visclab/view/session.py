"""A whole session in one viewer: the session overview recording.

``visclab view SESSION`` (or any several episodes) sends every episode as its own
recording (application ``visclab``, id and name = the episode id, all with one blueprint
whose y ranges cover every episode: :func:`shared_blueprint`) and one more recording, the
**overview** (application :data:`OVERVIEW_APPLICATION_ID`, id ``<session>/overview``):

* ``/overview/surface/<episode>``: each episode's surface motion against episode time
  (``episode`` timeline: seconds since its ``record_start``), coloured by sample (one
  colour per fluid or glycerol level, in viscosity order): the slope of the fluid's top
  edge in each frame, image rows per column, as QA measures it (``visclab.qa.fluid``; the
  sloshing metrics the outlier check compares come from the same series);
* ``/overview/outliers/<episode>``: crosses over the curve of each QA outlier (an episode
  whose stored ``outlier.sloshing`` check is not ``pass``), which is also drawn thicker and
  named ``… OUTLIER`` in the legend;
* ``/overview/episodes``: the table of episodes (sample, repetition, status, QA verdict
  and the failing checks, duration, dropped frames), every episode ``session.json`` plans
  included (those without a log to show say so).

The overview has its own application id because Rerun keeps one blueprint per
application: the episodes share theirs, the overview has its layout.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from visclab.episode_log.reader import EpisodeReader
from visclab.formats.errors import FormatError
from visclab.formats.log_schema import QA_METADATA_NAME
from visclab.formats.qa_record import QaReport
from visclab.formats.session_record import MANIFEST_NAME, SessionManifest
from visclab.qa.errors import QaError
from visclab.qa.inputs import read_qa_inputs
from visclab.view import blueprint as vd
from visclab.view.recordings import episode_view_ranges, further_cameras, record_start_ns

OVERVIEW_APPLICATION_ID = "visclab-session"
SURFACE = "/overview/surface"
OUTLIERS = "/overview/outliers"
TABLE = "/overview/episodes"
OUTLIER_CHECK = "outlier.sloshing"
OUTLIER_WIDTH, NORMAL_WIDTH = 4.0, 1.5
OUTLIER_MARK_EVERY = 6
"""One cross every this many frames along an outlier's curve."""


@dataclass
class EpisodeRow:
    """One row of the overview's table (and, with a log, one curve of its plot)."""

    episode_id: str
    sample: str
    repetition: int
    status: str
    qa: str | None = None  # "pass", "fail (grasp.slip)"…; None: no QA in the log
    outlier: bool = False
    outlier_detail: str = ""
    duration_s: float | None = None
    dropped_frames: int | None = None
    viscosity_cp: float | None = None
    path: Path | None = None
    note: str = ""

    @property
    def label(self) -> str:
        """The curve's name in the legend: sample and repetition, OUTLIER when it is one."""
        text = f"{self.sample} #{self.repetition}"
        return f"{text} OUTLIER" if self.outlier else text


@dataclass
class SessionOverview:
    """What the overview shows: its id, the rows, and each viewable episode's curve."""

    recording_id: str
    title: str
    rows: list[EpisodeRow]
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """episode id -> (seconds since record_start, surface tilt), frames with fluid only."""

    def colors(self) -> dict[str, tuple[int, int, int]]:
        """One colour per sample, in viscosity order (then by name)."""
        samples: dict[str, float] = {}
        for row in self.rows:
            v = row.viscosity_cp if row.viscosity_cp is not None else math.inf
            samples[row.sample] = min(samples.get(row.sample, math.inf), v)
        order = sorted(samples, key=lambda s: (samples[s], s))
        return {s: SAMPLE_COLORS[i % len(SAMPLE_COLORS)] for i, s in enumerate(order)}


SAMPLE_COLORS = (
    (68, 1, 84),
    (59, 82, 139),
    (33, 145, 140),
    (94, 201, 98),
    (253, 231, 37),
    (228, 26, 28),
    (255, 127, 0),
    (152, 78, 163),
    (140, 86, 75),
    (230, 100, 180),
)
"""Sample colours: viridis steps first (glycerol levels read from dark to light), then
distinct hues for more samples."""


def session_ids(readers: Sequence[EpisodeReader]) -> list[str]:
    """The session ids the episodes' metadata name (``episodes`` when none does)."""
    ids = sorted({r.metadata.session_id for r in readers if r.metadata.session_id})
    return ids or ["episodes"]


def _qa_of(reader: EpisodeReader) -> tuple[str | None, bool, str]:
    """(QA verdict text, outlier?, the outlier check's detail) from the stored record."""
    record = reader.metadata_record(QA_METADATA_NAME)
    if record is None:
        return None, False, ""
    try:
        report = QaReport.from_metadata(record, str(reader.path))
    except FormatError:
        return "unreadable QA record", False, ""
    check = report.check(OUTLIER_CHECK)
    outlier = check is not None and check.verdict != "pass"
    return report.short(), outlier, (check.detail if outlier and check is not None else "")


def _session_entries(logs: Sequence[Path]) -> dict[Path, tuple[Any, Any]]:
    """Session folders of the logs -> (manifest, entries by resolved log path)."""
    found: dict[Path, tuple[Any, Any]] = {}
    for log in logs:
        folder = log.resolve().parent.parent
        if folder in found or not (folder / MANIFEST_NAME).is_file():
            continue
        try:
            manifest = SessionManifest.load(folder)
        except FormatError:
            continue
        by_path = {(folder / e.file).resolve(): e for e in manifest.entries}
        found[folder] = (manifest, by_path)
    return found


def surface_curve(reader: EpisodeReader, start_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """The fluid's top-edge slope per frame (QA's measure), against seconds since
    ``start_ns``; frames where no fluid was found are left out."""

    try:
        inputs = read_qa_inputs(reader.path)
    except QaError:
        return np.zeros(0), np.zeros(0)
    found = [(f.time_ns, f.strip.tilt) for f in inputs.frames if f.strip is not None]
    if not found:
        return np.zeros(0), np.zeros(0)
    times = np.asarray([t for t, _ in found], dtype=np.int64)
    return (times - start_ns) * 1e-9, np.asarray([v for _, v in found], dtype=np.float64)


def build_overview(readers: Sequence[EpisodeReader]) -> SessionOverview:
    """The overview of these episodes, with the rest of their sessions' plan."""
    logs = [r.path for r in readers]
    sessions = _session_entries(logs)
    rows: list[EpisodeRow] = []
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    shown: set[Path] = set()
    for reader in readers:
        meta = reader.metadata
        resolved = reader.path.resolve()
        shown.add(resolved)
        entry = None
        for _, by_path in sessions.values():
            entry = by_path.get(resolved, entry)
        status = entry.status.value if entry is not None else (reader.close_status or "unknown")
        qa, outlier, detail = _qa_of(reader)
        summary = reader.summary()
        rows.append(
            EpisodeRow(
                episode_id=meta.episode_id,
                sample=meta.sample,
                repetition=meta.repetition,
                status=status,
                qa=qa,
                outlier=outlier,
                outlier_detail=detail,
                duration_s=summary.duration_s,
                dropped_frames=summary.dropped_frames,
                viscosity_cp=meta.viscosity_cp,
                path=reader.path,
            )
        )
        curves[meta.episode_id] = surface_curve(reader, record_start_ns(reader))
    for manifest, by_path in sessions.values():
        for resolved, entry in by_path.items():
            if resolved in shown:
                continue
            qa = entry.summary.qa if entry.summary is not None else None
            rows.append(
                EpisodeRow(
                    episode_id=f"{manifest.session_id}/{entry.stem}",
                    sample=entry.sample,
                    repetition=entry.repetition,
                    status=entry.status.value,
                    qa=qa,
                    duration_s=entry.summary.duration_s if entry.summary else None,
                    dropped_frames=entry.summary.dropped_frames if entry.summary else None,
                    note=entry.reason or "no log to show",
                )
            )
    rows.sort(key=lambda r: (r.sample, r.repetition, r.episode_id))
    ids = sorted({m.session_id for m, _ in sessions.values()}) or session_ids(readers)
    recording_id = "+".join(ids) + "/overview"
    title = f"session {' + '.join(ids)}: {len(readers)} episode(s) shown"
    return SessionOverview(recording_id, title, rows, curves)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table_markdown(overview: SessionOverview) -> str:
    """The episodes as a markdown table, QA outliers and failures in bold."""
    counts: dict[str, int] = {}
    for row in overview.rows:
        counts[row.status] = counts.get(row.status, 0) + 1
    verdicts: dict[str, int] = {}
    for row in overview.rows:
        key = (row.qa or "no QA").split(" ", 1)[0]
        verdicts[key] = verdicts.get(key, 0) + 1
    outliers = [r for r in overview.rows if r.outlier]
    lines = [
        f"**{_cell(overview.title)}** — "
        + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
        + "; QA "
        + ", ".join(f"{n} {v}" for v, n in sorted(verdicts.items()))
        + f"; {len(outliers)} outlier(s)",
        "",
        "| sample | rep | status | QA | outlier | duration | dropped | episode |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in overview.rows:
        qa = row.qa or "—"
        if row.qa is not None and not row.qa.startswith("pass"):
            qa = f"**{qa}**"
        outlier = f"**OUTLIER** {row.outlier_detail}" if row.outlier else ""
        duration = "—" if row.duration_s is None else f"{row.duration_s:.1f} s"
        dropped = "—" if row.dropped_frames is None else str(row.dropped_frames)
        episode = row.episode_id + (f" ({row.note})" if row.note else "")
        cells = (
            row.sample,
            str(row.repetition),
            row.status,
            qa,
            outlier,
            duration,
            dropped,
            episode,
        )
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def _entity(episode_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", episode_id)


def log_overview(rec: Any, overview: SessionOverview) -> None:
    """Send the overview's plot and table to ``rec``."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    rec.send_recording_name(f"overview: {overview.recording_id.removesuffix('/overview')}")
    colors = overview.colors()
    by_id = {row.episode_id: row for row in overview.rows}
    for episode_id, (seconds, tilt) in overview.curves.items():
        row = by_id[episode_id]
        color = colors[row.sample]
        entity = f"{SURFACE}/{_entity(episode_id)}"
        width = OUTLIER_WIDTH if row.outlier else NORMAL_WIDTH
        rec.log(
            entity, rr.SeriesLines(names=[row.label], colors=[color], widths=[width]), static=True
        )
        if not seconds.size:
            continue
        index = [rr.TimeColumn(vd.EPISODE_TIMELINE, duration=seconds)]
        rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=tilt))
        if row.outlier:
            marks = f"{OUTLIERS}/{_entity(episode_id)}"
            rec.log(
                marks,
                rr.SeriesPoints(
                    names=[f"{row.label} (QA)"],
                    colors=[(228, 26, 28)],
                    markers=["cross"],
                    marker_sizes=[5.0],
                ),
                static=True,
            )
            every = slice(None, None, OUTLIER_MARK_EVERY)
            rec.send_columns(
                marks,
                indexes=[rr.TimeColumn(vd.EPISODE_TIMELINE, duration=seconds[every])],
                columns=rr.Scalars.columns(scalars=tilt[every]),
            )
    rec.log(
        TABLE, rr.TextDocument(table_markdown(overview), media_type="text/markdown"), static=True
    )


def overview_blueprint(overview: SessionOverview) -> Any:
    """The overview's layout: the plot above the table; the recordings list open, so every
    episode can be picked from it."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun.blueprint as rrb

    legend = len(overview.curves) <= 40
    ends = [float(t[-1]) for t, _ in overview.curves.values() if t.size]
    time_axis = None
    if ends and max(ends) > 0:  # absolute: whatever the time cursor of the other recordings
        time_axis = rrb.TimeAxis(
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seconds=0.0),
                end=rrb.TimeRangeBoundary.absolute(seconds=(1 + vd.LEGEND_ROOM) * max(ends)),
            )
        )
    plot = rrb.TimeSeriesView(
        origin="/overview",
        contents=[f"{SURFACE}/**", f"{OUTLIERS}/**"],
        name="surface motion (fluid top-edge slope, rows per column) by sample; "
        "thick with crosses: QA outliers",
        axis_x=time_axis,
        plot_legend=rrb.PlotLegend(corner="RightTop", visible=legend),
    )
    table = rrb.TextDocumentView(origin=TABLE, name="episodes")
    return rrb.Blueprint(
        rrb.Vertical(plot, table, row_shares=[3, 2]),
        rrb.BlueprintPanel(state="expanded"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=vd.EPISODE_TIMELINE, state="expanded"),
    )


def new_overview_recording(overview: SessionOverview) -> Any:
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    return rr.RecordingStream(
        OVERVIEW_APPLICATION_ID, recording_id=overview.recording_id, send_properties=False
    )


def shared_blueprint(readers: Sequence[EpisodeReader]) -> Any:
    """The episode blueprint for several episodes at once: y ranges covering them all and
    the longest duration, so every episode recording has the same one."""
    ranges: dict[str, tuple[float, float]] = {}
    longest = 0.0
    cameras: list[str] = []
    for reader in readers:
        cameras += [n for n in further_cameras(reader) if n not in cameras]
        episode_ranges, duration_s = episode_view_ranges(reader)
        longest = max(longest, duration_s or 0.0)
        for entity, (lo, hi) in episode_ranges.items():
            old = ranges.get(entity)
            ranges[entity] = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
    return vd.blueprint(ranges, duration_s=longest or None, cameras=cameras)
