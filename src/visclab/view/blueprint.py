"""The one Rerun view of an episode: entity paths, timelines, series styles, blueprint.

Both the saved view (``visclab view``, ``--save``: :mod:`visclab.view.recordings`) and
the live view (``visclab record --live``: :mod:`visclab.collection.live`) log through
this module, so a live episode and the same episode opened later look alike: same
entities, same colours, same layout.

* **Timelines**: ``episode`` (the default) is the time since the episode's
  ``record_start`` event, in seconds; ``wall_clock`` is the episode clock as UTC
  timestamps. Every entity is logged on both.
* **One recording per episode**: application ``visclab``, recording id = the episode id,
  recording name = the episode id, recording start time = its ``record_start``.
* **Phase**: one point per phase marker (its ordinal in :data:`PHASE_EVENTS`), drawn as a
  step (``StepAfter``) with aggregation off, so the viewer shows a staircase at any zoom.
* **Scales**: every plot gets an explicit y range (:func:`plot_ranges`) with a minimum
  span, so a near-constant series still shows ticks; the time axes run 40 % past the
  episode's end, where the legends sit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from visclab.formats.log_schema import (
    DEPTH_MM_PER_M,
    PHASE_EVENTS,
    DepthFrame,
    EpisodeEvent,
    EpisodeMetadata,
)

APPLICATION_ID = "visclab"
EPISODE_TIMELINE = "episode"
"""Seconds since ``record_start`` (a duration timeline): the default."""
WALL_TIMELINE = "wall_clock"
"""The episode clock (epoch ns) as UTC timestamps."""

CAMERA = "/camera/color"
"""The primary camera's images (a further camera ``<name>``'s: :func:`camera_entity`)."""
EVENTS = "/episode/events"
LABELS = "/episode/labels"
QA = "/episode/qa"
JOINT_POSITIONS = "/robot/joint_states/position"
EE_POSITION = "/plots/ee/position_m"
WRENCH_FORCE = "/plots/wrench/force_n"
WRENCH_TORQUE = "/plots/wrench/torque_nm"
GRIPPER_WIDTH = "/plots/gripper/width_mm"
GRIPPER_FORCE = "/plots/gripper/grasp_force_n"
PHASE = "/plots/phase"
SURFACE = "/plots/sim/surface_height_m"
ESTIMATE_CLASS = "/estimate/class_probability"
ESTIMATE_VISCOSITY = "/estimate/viscosity_cp"
SCENE_3D = "/world"
"""The 3D scene's root (arm, camera frustum, sim bottle): see logging/scene_view.py."""

PHASE_ORDER = {name: i for i, name in enumerate(PHASE_EVENTS)}
WARNING_EVENTS = frozenset({"fault", "aborted", "frame_dropped"})

RED, GREEN, BLUE = (228, 26, 28), (30, 160, 60), (40, 100, 230)
XYZ_COLORS = (RED, GREEN, BLUE)
PALETTE = (
    (228, 26, 28),
    (255, 127, 0),
    (200, 170, 0),
    (30, 160, 60),
    (23, 190, 207),
    (40, 100, 230),
    (152, 78, 163),
    (140, 86, 75),
    (230, 100, 180),
)
JOINT_NAMES = tuple(f"j{i}" for i in range(1, 8))


@dataclass(frozen=True)
class SeriesStyle:
    """Names and colours of one plot's series."""

    names: tuple[str, ...]
    colors: tuple[tuple[int, int, int], ...]
    step: bool = False
    points: bool = False


STATE_SERIES: dict[str, SeriesStyle] = {
    JOINT_POSITIONS: SeriesStyle(JOINT_NAMES, PALETTE[:7]),
    EE_POSITION: SeriesStyle(("x", "y", "z"), XYZ_COLORS),
    WRENCH_FORCE: SeriesStyle(("fx", "fy", "fz"), XYZ_COLORS),
    WRENCH_TORQUE: SeriesStyle(("tx", "ty", "tz"), XYZ_COLORS),
    GRIPPER_WIDTH: SeriesStyle(("width",), (PALETTE[6],)),
    GRIPPER_FORCE: SeriesStyle(("grasp force",), (PALETTE[1],)),
}
PHASE_STYLE = SeriesStyle(("phase",), ((60, 60, 60),), step=True)
SURFACE_STYLE = SeriesStyle(("trailing wall", "middle", "leading wall"), XYZ_COLORS)
MIN_SPAN = {
    JOINT_POSITIONS: 0.2,
    EE_POSITION: 0.1,
    WRENCH_FORCE: 2.0,
    WRENCH_TORQUE: 0.2,
    GRIPPER_WIDTH: 20.0,
    GRIPPER_FORCE: 10.0,
    SURFACE: 0.01,
    ESTIMATE_VISCOSITY: 1.0,
}
LEGEND_ROOM = 0.4
"""Time shown after the episode's end, as a share of its duration: the legends (top
right) sit over that empty stretch, never over data, however small the plot."""


def viscosity_style() -> SeriesStyle:
    return SeriesStyle(
        ("window", "running mean", "mean - sd", "mean + sd"),
        ((120, 120, 120), BLUE, (130, 170, 240), (130, 170, 240)),
    )


def class_style(classes: Sequence[str]) -> SeriesStyle:
    return SeriesStyle(
        tuple(classes), tuple(PALETTE[i % len(PALETTE)] for i in range(len(classes)))
    )


# -- time ----------------------------------------------------------------------------------


def time_columns(times_ns: np.ndarray, start_ns: int) -> list[Any]:
    """Both timelines for a column of episode-clock times."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    times = np.asarray(times_ns, dtype=np.int64)
    return [
        rr.TimeColumn(EPISODE_TIMELINE, duration=(times - start_ns) * 1e-9),
        rr.TimeColumn(WALL_TIMELINE, timestamp=times.astype("datetime64[ns]")),
    ]


def set_time(rec: Any, time_ns: int, start_ns: int) -> None:
    rec.set_time(EPISODE_TIMELINE, duration=(time_ns - start_ns) * 1e-9)
    rec.set_time(WALL_TIMELINE, timestamp=np.datetime64(int(time_ns), "ns"))


def start_recording(rec: Any, episode_id: str, record_start_ns: int) -> None:
    """Name the recording after its episode; its start time is when it was recorded."""
    rec.send_recording_name(episode_id)
    rec.send_recording_start_time_nanos(int(record_start_ns))


def new_recording(episode_id: str) -> Any:
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    return rr.RecordingStream(APPLICATION_ID, recording_id=episode_id, send_properties=False)


# -- styles and data -----------------------------------------------------------------------


def series_lines(style: SeriesStyle) -> Any:
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    if style.step:
        return rr.SeriesLines(
            names=list(style.names),
            colors=list(style.colors),
            widths=[2.0] * len(style.names),
            interpolation_mode="StepAfter",
            aggregation_policy="Off",
        )
    return rr.SeriesLines(
        names=list(style.names), colors=list(style.colors), widths=[1.5] * len(style.names)
    )


def log_styles(
    rec: Any,
    *,
    surface: bool = False,
    classes: Sequence[str] | None = None,
    viscosity: bool = False,
) -> None:
    """The static series styles (names, colours, step mode) of every plot."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    for entity, style in STATE_SERIES.items():
        rec.log(entity, series_lines(style), static=True)
    rec.log(PHASE, series_lines(PHASE_STYLE), static=True)
    if surface:
        rec.log(SURFACE, series_lines(SURFACE_STYLE), static=True)
    if classes:
        rec.log(ESTIMATE_CLASS, series_lines(class_style(classes)), static=True)
    if viscosity:
        style = viscosity_style()
        rec.log(
            ESTIMATE_VISCOSITY,
            rr.SeriesLines(
                names=list(style.names),
                colors=list(style.colors),
                widths=[1.0, 2.5, 1.0, 1.0],
            ),
            static=True,
        )


@dataclass
class StateColumns:
    """Robot state as columns (N samples), what the plots show."""

    time_ns: np.ndarray
    joint_positions_rad: np.ndarray  # (N, 7)
    ee_position_m: np.ndarray  # (N, 3)
    ee_force_n: np.ndarray  # (N, 3)
    ee_torque_nm: np.ndarray  # (N, 3)
    gripper_width_m: np.ndarray  # (N,)
    grasp_force_n: np.ndarray  # (N,)

    @classmethod
    def from_arrays(cls, arrays: Any) -> StateColumns:
        return cls(
            np.asarray(arrays.time_ns, dtype=np.int64),
            np.asarray(arrays.joint_positions_rad, dtype=np.float64)[:, :7],
            np.asarray(arrays.ee_position_m, dtype=np.float64),
            np.asarray(arrays.ee_force_n, dtype=np.float64),
            np.asarray(arrays.ee_torque_nm, dtype=np.float64),
            np.asarray(arrays.gripper_width_m, dtype=np.float64),
            np.asarray(arrays.grasp_force_n, dtype=np.float64),
        )

    @classmethod
    def from_samples(cls, samples: Sequence[Any]) -> StateColumns:
        return cls(
            np.array([s.time_ns for s in samples], dtype=np.int64),
            np.array([s.joint_positions_rad[:7] for s in samples], dtype=np.float64),
            np.array([s.ee_position_m for s in samples], dtype=np.float64),
            np.array([s.ee_force_n for s in samples], dtype=np.float64),
            np.array([s.ee_torque_nm for s in samples], dtype=np.float64),
            np.array([s.gripper_width_m for s in samples], dtype=np.float64),
            np.array([s.grasp_force_n for s in samples], dtype=np.float64),
        )

    def __len__(self) -> int:
        return int(self.time_ns.size)

    def by_entity(self) -> dict[str, np.ndarray]:
        return {
            JOINT_POSITIONS: self.joint_positions_rad,
            EE_POSITION: self.ee_position_m,
            WRENCH_FORCE: self.ee_force_n,
            WRENCH_TORQUE: self.ee_torque_nm,
            GRIPPER_WIDTH: self.gripper_width_m[:, None] * 1e3,  # mm: readable ticks
            GRIPPER_FORCE: self.grasp_force_n[:, None],
        }


def log_state(rec: Any, state: StateColumns, start_ns: int) -> None:
    """Every plotted state series, as columns on both timelines."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    if not len(state):
        return
    index = time_columns(state.time_ns, start_ns)
    for entity, values in state.by_entity().items():
        rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))


def camera_entity(name: str | None = None) -> str:
    """Where a camera's images go: :data:`CAMERA` for the primary camera (None), else
    ``/camera/<name>/color``, as the log's topics."""
    return CAMERA if name is None else f"/camera/{name}/color"


def depth_entity(name: str | None = None) -> str:
    """Where a camera's depth images go: ``/camera/depth`` for the primary camera (None),
    else ``/camera/<name>/depth``, as the log's topics."""
    return "/camera/depth" if name is None else f"/camera/{name}/depth"


def log_depth_frames(rec: Any, frames: Iterable[DepthFrame], start_ns: int, entity: str) -> None:
    """Depth images (``uint16`` mm) as Rerun depth images, each at its capture time."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    for frame in frames:
        set_time(rec, frame.capture_time_ns, start_ns)
        rec.log(entity, rr.DepthImage(frame.depth_mm, meter=DEPTH_MM_PER_M))


def log_jpeg_frames(
    rec: Any,
    times_ns: Sequence[int],
    jpegs: Sequence[bytes],
    start_ns: int,
    entity: str = CAMERA,
) -> None:
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    if not len(jpegs):
        return
    rec.send_columns(
        entity,
        indexes=time_columns(np.asarray(times_ns, dtype=np.int64), start_ns),
        columns=rr.EncodedImage.columns(blob=list(jpegs), media_type=["image/jpeg"] * len(jpegs)),
    )


def event_text(event: EpisodeEvent) -> str:
    return f"{event.name}: {event.detail}" if event.detail else event.name


def log_event(rec: Any, event: EpisodeEvent, start_ns: int) -> None:
    """One event in the event log and, for phase markers, one step of the phase plot."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    set_time(rec, event.time_ns, start_ns)
    level = "WARN" if event.name in WARNING_EVENTS else "INFO"
    rec.log(EVENTS, rr.TextLog(event_text(event), level=level))
    if event.name in PHASE_ORDER:
        rec.log(PHASE, rr.Scalars([float(PHASE_ORDER[event.name])]))


def log_labels(rec: Any, meta: EpisodeMetadata, extra: Sequence[tuple[str, str]] = ()) -> None:
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    rec.log(
        LABELS,
        rr.TextDocument(labels_markdown(meta, extra), media_type="text/markdown"),
        static=True,
    )


def log_qa(rec: Any, markdown: str) -> None:
    """The QA panel's text (``visclab.qa.QaReport.markdown``), static like the labels."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    rec.log(QA, rr.TextDocument(markdown, media_type="text/markdown"), static=True)


def labels_markdown(meta: EpisodeMetadata, extra: Sequence[tuple[str, str]] = ()) -> str:
    """The labels as a compact table (readable in a small panel); phase ordinals last."""
    concentration = (
        "—"
        if meta.concentration_percent is None
        else f"{meta.concentration_percent:g} % {meta.concentration_basis or ''}".strip()
    )
    rows = [
        ("episode", meta.episode_id),
        ("sample", f"{meta.sample} (rep {meta.repetition})"),
        ("fluid", meta.fluid_class),
        ("viscosity", f"{meta.viscosity_cp:g} cP"),
        ("source", meta.viscosity_provenance),
        ("concentration", concentration),
        ("temperature", f"{meta.temperature_c:g} °C"),
        ("protocol", f"{meta.protocol_name} {meta.protocol_sha256[:8]}"),
        ("robot/camera", f"{meta.robot_backend}/{meta.camera_backend}"),
        *extra,
        ("phases", " ".join(f"{i}={n}" for n, i in PHASE_ORDER.items())),
    ]
    body = "\n".join(f"| {k} | {v} |" for k, v in rows)
    return f"| label | value |\n|---|---|\n{body}\n"


# -- scales and layout ---------------------------------------------------------------------


def padded_range(lo: float, hi: float, min_span: float) -> tuple[float, float]:
    """``[lo, hi]`` widened to ``min_span``, with 8 % of margin each side."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = 0.0, min_span
    span = hi - lo
    if span < min_span:
        middle = (lo + hi) / 2
        lo, hi, span = middle - min_span / 2, middle + min_span / 2, min_span
    return float(lo - 0.08 * span), float(hi + 0.08 * span)


def plot_ranges(
    state: StateColumns | None,
    *,
    surface_m: np.ndarray | None = None,
    viscosity_cp: tuple[float, float] | None = None,
) -> dict[str, tuple[float, float]]:
    """Y ranges of every plot from the data it shows (or what is known of it)."""
    ranges: dict[str, tuple[float, float]] = {
        PHASE: padded_range(0.0, float(len(PHASE_EVENTS) - 1), 1.0),
        ESTIMATE_CLASS: padded_range(0.0, 1.0, 1.0),
    }
    if state is not None and len(state):
        for entity, values in state.by_entity().items():
            finite = values[np.isfinite(values)]
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
            ranges[entity] = padded_range(lo, hi, MIN_SPAN[entity])
    if surface_m is not None and surface_m.size:
        ranges[SURFACE] = padded_range(
            float(np.nanmin(surface_m)), float(np.nanmax(surface_m)), MIN_SPAN[SURFACE]
        )
    if viscosity_cp is not None:
        ranges[ESTIMATE_VISCOSITY] = padded_range(*viscosity_cp, MIN_SPAN[ESTIMATE_VISCOSITY])
    return ranges


@dataclass(frozen=True)
class PlotSpec:
    entity: str
    title: str


PLOTS = (
    PlotSpec(JOINT_POSITIONS, "joint positions (rad)"),
    PlotSpec(EE_POSITION, "hand position (m)"),
    PlotSpec(WRENCH_FORCE, "force (N)"),
    PlotSpec(WRENCH_TORQUE, "torque (N m)"),
    PlotSpec(GRIPPER_WIDTH, "gripper width (mm)"),
    PlotSpec(GRIPPER_FORCE, "grasp force (N)"),
    PlotSpec(PHASE, "phase (ordinals: see labels)"),
    PlotSpec(SURFACE, "sim: true surface height (m)"),
)


def blueprint(
    ranges: Mapping[str, tuple[float, float]] | None = None,
    *,
    duration_s: float | None = None,
    estimate: Sequence[str] = (),
    cameras: Sequence[str] = (),
    depths: Sequence[str | None] = (),
) -> Any:
    """The layout: camera and 3D scene side by side and the event log left, labels below,
    plots in a grid right.

    ``estimate`` names the estimate plots to add beside the camera (``record --live
    --model``): any of :data:`ESTIMATE_CLASS`, :data:`ESTIMATE_VISCOSITY`. ``cameras``
    names the further cameras of the episode: each gets its own view beside the primary
    camera's. ``depths`` names the cameras (None: the primary) whose depth images get a
    view of their own.
    """
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun.blueprint as rrb

    ranges = ranges or {}
    time_axis = None  # (linking the axes to the global one would ignore view_range)
    if duration_s is not None and duration_s > 0:
        time_axis = rrb.TimeAxis(
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seconds=-0.02 * duration_s),
                end=rrb.TimeRangeBoundary.absolute(seconds=(1 + LEGEND_ROOM) * duration_s),
            ),
        )

    def plot(entity: str, title: str) -> Any:
        axis = rrb.ScalarAxis(range=ranges[entity]) if entity in ranges else None
        return rrb.TimeSeriesView(
            origin=entity,
            name=title,
            axis_x=time_axis,
            axis_y=axis,
            plot_legend=rrb.PlotLegend(corner="RightTop", visible=True),
        )

    image_views = [
        rrb.Spatial2DView(origin=CAMERA, name="camera"),
        *(rrb.Spatial2DView(origin=camera_entity(n), name=f"camera {n}") for n in cameras),
        *(
            rrb.Spatial2DView(origin=depth_entity(n), name="depth" if n is None else f"depth {n}")
            for n in depths
        ),
    ]
    images = rrb.Vertical(*image_views) if len(image_views) > 1 else image_views[0]
    camera = rrb.Horizontal(
        images,
        rrb.Spatial3DView(origin=SCENE_3D, name="3D scene"),
        column_shares=[1, 1],
    )
    if estimate:
        titles = {
            ESTIMATE_CLASS: "provisional, per window: class probability",
            ESTIMATE_VISCOSITY: "provisional, per window: viscosity (cP)",
        }
        estimates = [plot(entity, titles[entity]) for entity in estimate]
        camera = rrb.Horizontal(camera, rrb.Vertical(*estimates), column_shares=[3, 2])
    events = rrb.TextLogView(
        origin=EVENTS,
        name="events",
        columns=rrb.archetypes.TextLogColumns(
            timeline_columns=[rrb.encodings.TimelineColumn(EPISODE_TIMELINE)],
            text_log_columns=[
                rrb.components.TextLogColumn("LogLevel", visible=False),
                rrb.components.TextLogColumn("EntityPath", visible=False),
                rrb.components.TextLogColumn("Body", visible=True),
            ],
        ),
    )
    left = rrb.Vertical(
        camera,
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TextDocumentView(origin=LABELS, name="labels"),
                rrb.TextDocumentView(origin=QA, name="quality control"),
            ),
            events,
            column_shares=[1, 1],
        ),
        row_shares=[10, 9],
    )
    views = [plot(p.entity, p.title) for p in PLOTS]
    # two plots a row; the first row is taller: the joints' legend has 7 entries
    plots = rrb.Vertical(
        *(rrb.Horizontal(*views[i : i + 2]) for i in range(0, len(views), 2)),
        row_shares=[5, 4, 4, 4],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, plots, column_shares=[6, 5]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=EPISODE_TIMELINE, state="collapsed"),
    )
