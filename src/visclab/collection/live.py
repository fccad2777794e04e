"""``--live``: the episode streamed to a Rerun viewer as it is recorded, never slowing it.

The view is :mod:`visclab.view.blueprint`'s, the one ``visclab view`` shows:
same entities, timelines (``episode`` seconds since ``record_start``, ``wall_clock``),
colours and blueprint; one recording per episode (id and name = the episode id). Frames
are decimated to 10 Hz and 480 px wide, state to 25 Hz.

The recorder only hands references to bounded queues and never waits: when the viewer
thread is behind, frames and states are dropped (and counted; the log is unaffected).
Episode starts and events go through a small unbounded queue, so none is lost and each
lands at its own time. All Rerun calls run in the ``rerun-live`` thread; the optional live
estimate (a :class:`LiveEstimateSource`, :mod:`visclab.models.live_estimate` for a
run folder) runs in a thread of its own.

Where it goes: ``target=True`` streams to a viewer on 127.0.0.1 (a viewer already
listening on ``port`` is reused; otherwise one is started: a native window when there is
a display, else Rerun's web viewer, whose URL and ssh forwarding are printed). A viewer
visclab started is ended when the session ends. ``target=Path`` writes one
``<episode_id>.rrd`` per episode into that folder instead (tests, benchmarks).
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from visclab.collection.camera import CapturedFrame, camera_pose_of
from visclab.formats.log_schema import EpisodeEvent, EpisodeMetadata, RobotStateSample
from visclab.view import blueprint as vd
from visclab.view import scene as scene_view
from visclab.view.recordings import rrd_file_name
from visclab.view.viewer import (
    grpc_url,
    has_display,
    port_open,
    ssh_hint,
    start_viewer,
    web_url,
)


@dataclass(frozen=True)
class LiveEstimateSource:
    """A model that estimates each episode while it is recorded (``record --model``).

    Collection does not know models: the caller (the CLI) hands one in. ``start`` builds
    the estimator, given the callback its updates go to; the estimator has ``start()``,
    ``close()``, ``episode(id)``, ``log_tap(path, metadata)``, ``final(id, timeout_s)``,
    ``classes`` and ``has_viscosity``.
    """

    name: str
    """What the live view names it by (the run folder)."""
    start: Callable[[Callable[[Any], None]], Any]


LIVE_FRAME_RATE_HZ = 10.0
LIVE_STATE_RATE_HZ = 25.0
LIVE_IMAGE_WIDTH_PX = 480
LIVE_JPEG_QUALITY = 80
STATE_FLUSH_S = 0.2
VIEWER_PORT = 9876
WEB_VIEWER_PORT = 9090
LIVE_SPANS = {
    vd.JOINT_POSITIONS: 0.6,
    vd.EE_POSITION: 0.35,
    vd.WRENCH_FORCE: 10.0,
    vd.WRENCH_TORQUE: 3.0,
}
"""Live y ranges: the first sample of the episode ± these (the data to come is unknown)."""


def live_ranges(
    first: RobotStateSample,
    estimate: bool = False,
    known: dict[str, tuple[float, float]] | None = None,
) -> dict[str, tuple[float, float]]:
    """Y ranges for the live blueprint: ``known`` ones (from the protocol, see
    :func:`protocol_ranges`), the rest from the episode's first state sample."""
    state = vd.StateColumns.from_samples([first])
    ranges = vd.plot_ranges(None, viscosity_cp=(0.0, 50.0) if estimate else None)
    for entity, values in state.by_entity().items():
        if entity in LIVE_SPANS:
            span = LIVE_SPANS[entity]
            ranges[entity] = vd.padded_range(
                float(values.min()) - span, float(values.max()) + span, 0.0
            )
    ranges[vd.GRIPPER_WIDTH] = (0.0, 88.0)  # mm; spans of 4-9 units of ten keep tick labels
    ranges[vd.GRIPPER_FORCE] = vd.padded_range(0.0, 65.0, 0.0)
    ranges.update(known or {})
    return ranges


def protocol_ranges(motion: Any) -> dict[str, tuple[float, float]]:
    """What the protocol says the hand position and grasp force will span."""
    start = np.asarray(motion.start_position_m, dtype=float)
    end = start + np.asarray(motion.push_displacement_m, dtype=float)
    lo, hi = float(min(start.min(), end.min())), float(max(start.max(), end.max()))
    return {
        vd.EE_POSITION: vd.padded_range(lo - 0.02, hi + 0.02, 0.1),
        vd.GRIPPER_FORCE: vd.padded_range(0.0, 1.05 * float(motion.grasp_force_n), 10.0),
    }


class LiveView:
    """Args:
    target: True for a viewer on 127.0.0.1, or a folder for one ``.rrd`` per episode.
    warn: called with a message when the live view cannot go on (recording does).
    info: called with status lines (connected, URL).
    estimate: a model that estimates the fluid from the episode's log as it is written.
    """

    def __init__(
        self,
        target: bool | Path,
        warn: Callable[[str], None] = print,
        *,
        port: int = VIEWER_PORT,
        web_port: int = WEB_VIEWER_PORT,
        info: Callable[[str], None] | None = None,
        estimate: LiveEstimateSource | None = None,
    ) -> None:
        self.target = target
        self._warn = warn
        self._info = info or warn
        self._port = port
        self._web_port = web_port
        self._control: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._data: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=32)
        self.dropped = 0
        self.logged = 0
        self._viewer: Any = None
        self._url: str | None = None
        self._thread: threading.Thread | None = None
        self._failed = False
        self._last_frame_ns: int | None = None
        self._last_further_ns: dict[str, int] = {}  # each further camera's last frame
        self._further: list[str] = []  # the episode's further cameras (one view each)
        self._last_state_ns: int | None = None
        self._estimate = estimate
        self.estimator: Any = None
        # consumer-side state (rerun-live thread only)
        self._rec: Any = None
        self._start_ns: int | None = None
        self._meta: EpisodeMetadata | None = None
        self._states: list[RobotStateSample] = []
        self._last_flush_s = 0.0
        self._blueprint_sent = False
        self.recordings: list[Path] = []
        self.thread_cpu_s = 0.0
        """CPU seconds of the ``rerun-live`` thread, once it has ended."""

    # -- lifecycle (main thread) ------------------------------------------------------------

    def start(self) -> None:
        """Start (or find) the viewer on the calling thread (so it dies with this
        process), the estimator and the consumer thread. Never raises."""
        if self._estimate is not None:
            try:
                self.estimator = self._estimate.start(self._estimate_ready)
                self.estimator.start()
            except Exception as error:
                self._warn(f"warning: live estimate disabled ({error}); recording goes on")
                self.estimator = None
        if self.target is True:
            try:
                self._url = self._find_or_start_viewer()
            except Exception as error:
                self._failed = True
                self._warn(f"warning: live view disabled ({error}); recording goes on")
        elif isinstance(self.target, Path):
            self.target.mkdir(parents=True, exist_ok=True)
        self._thread = threading.Thread(target=self._run, name="rerun-live", daemon=True)
        self._thread.start()

    def _find_or_start_viewer(self) -> str:
        if port_open(self._port):
            url = grpc_url(self._port)
            self._info(
                f"live view: using the Rerun viewer already listening on 127.0.0.1:{self._port}"
                + (
                    f" (web viewer, if it is one: {web_url(self._web_port, self._port)})"
                    if not has_display()
                    else ""
                )
            )
            return url
        web = not has_display()
        self._viewer = start_viewer(web=web, port=self._port, web_port=self._web_port)
        if web:
            self._info(
                "live view: no display, serving Rerun's web viewer at "
                f"{self._viewer.web_url} (ends with this session)"
            )
            self._info(f"live view: {ssh_hint(self._web_port, self._port)}")
        return self._viewer.grpc_url

    def close(self) -> None:
        if self.estimator is not None:
            self.estimator.close()
        if self._thread is not None and self._thread.is_alive():
            self._control.put(("stop", None))
            self._thread.join(timeout=10.0)
        if self._viewer is not None:
            self._viewer.stop()
            self._info("live view: the viewer visclab started is closed")
            self._viewer = None

    # -- producer side (recorder thread; never blocks) --------------------------------------

    def _offer(self, kind: str, item: Any) -> None:
        if self._failed:
            return
        try:
            self._data.put_nowait((kind, item))
        except queue.Full:
            self.dropped += 1

    def frame(self, frame: CapturedFrame) -> None:
        t = frame.capture_time_ns
        if frame.camera is not None:  # a further camera: its own rate limit
            last = self._last_further_ns.get(frame.camera)
            if last is not None and t - last < 1e9 / LIVE_FRAME_RATE_HZ:
                return
            self._last_further_ns[frame.camera] = t
            self._offer("frame", frame)
            return
        if self._last_frame_ns is not None and t - self._last_frame_ns < 1e9 / LIVE_FRAME_RATE_HZ:
            return
        self._last_frame_ns = t
        self._offer("frame", frame)

    def state(self, sample: RobotStateSample) -> None:
        t = sample.time_ns
        if self._last_state_ns is not None and t - self._last_state_ns < 1e9 / LIVE_STATE_RATE_HZ:
            return
        self._last_state_ns = t
        self._offer("state", sample)

    def event(self, time_ns: int, name: str, detail: str) -> None:
        event = EpisodeEvent(time_ns, name, detail)
        if not self._failed:
            self._control.put(("event", event))

    def episode(
        self,
        metadata: EpisodeMetadata,
        description: str = "",
        duration_s: float | None = None,
        ranges: dict[str, tuple[float, float]] | None = None,
        camera: Any = None,
        further_cameras: dict[str, Any] | None = None,
    ) -> None:
        """A new episode starts (before its ``record_start``): a new recording.
        ``duration_s``: how long it should last (the plots' time axes); ``ranges``: y
        ranges known in advance (:func:`protocol_ranges`); ``camera``: the episode's
        camera, whose pose and intrinsics (when known) place it in the 3D scene;
        ``further_cameras``: the episode's further cameras by name (a view each)."""
        self._last_frame_ns = self._last_state_ns = None
        self._last_further_ns = {}
        if self.estimator is not None:
            self.estimator.episode(metadata.episode_id)
        if not self._failed:
            model = None
            pose = camera_pose_of(camera)
            if pose is not None:
                model = (pose, camera.intrinsics(), camera.resolution)
            further = {}
            for name, device in (further_cameras or {}).items():
                pose = camera_pose_of(device)
                further[name] = (
                    None if pose is None else (pose, device.intrinsics(), device.resolution)
                )
            item = (metadata, description, duration_s, ranges, model, further)
            self._control.put(("episode", item))

    def log_tap(self, path: Path, metadata: EpisodeMetadata) -> Callable[[Any], None] | None:
        """The episode sink's tap that feeds the estimator the log's records (None: no
        ``model``)."""
        if self.estimator is None:
            return None
        return self.estimator.log_tap(path, metadata)

    def final_estimate(self, episode_id: str, timeout_s: float = 60.0) -> Any:
        """The episode's final live estimate (computed at ``settle_end``; waits for it)."""
        if self.estimator is None:
            return None
        return self.estimator.final(episode_id, timeout_s)

    def _estimate_ready(self, item: Any) -> None:  # estimator thread
        if not self._failed:
            self._control.put(("estimate", item))

    # -- consumer side (rerun-live thread) --------------------------------------------------

    def _run(self) -> None:
        try:
            while True:
                self._drain_control()
                try:
                    kind, item = self._data.get(timeout=0.05)
                except queue.Empty:
                    self._flush_states(force=False)
                    continue
                # control items put before this data item are handled first (order)
                self._drain_control()
                self._handle(kind, item)
        except _Stop:
            pass
        except Exception as error:
            self._failed = True
            self._warn(f"warning: live view stopped ({error}); recording goes on")
        finally:
            with contextlib.suppress(Exception):
                self._end_recording()
            self.thread_cpu_s = time.thread_time()

    def _drain_control(self) -> None:
        while True:
            try:
                kind, item = self._control.get_nowait()
            except queue.Empty:
                return
            if kind == "stop":
                raise _Stop
            self._handle(kind, item)

    def _handle(self, kind: str, item: Any) -> None:
        if kind == "episode":
            self._begin_recording(*item)
        elif self._rec is None:
            return
        elif kind == "event":
            self._log_event(item)
        elif self._start_ns is None:
            return  # data before record_start belongs to no episode
        elif kind == "frame":
            self._log_frame(item)
        elif kind == "state":
            self._states.append(item)
            self._flush_states(force=False)
        elif kind == "estimate":
            self._log_estimate(item)
        self.logged += 1

    def _begin_recording(
        self,
        meta: EpisodeMetadata,
        description: str,
        duration_s: float | None,
        ranges: dict[str, tuple[float, float]] | None,
        camera: Any = None,
        further: dict[str, Any] | None = None,
    ) -> None:
        self._end_recording()
        self._further = list(further or {})
        rec = vd.new_recording(meta.episode_id)
        if isinstance(self.target, Path):
            path = self.target / rrd_file_name(meta.episode_id)
            rec.save(path)
            self.recordings.append(path)
        else:
            if self._url is None:
                raise RuntimeError("no viewer")
            rec.connect_grpc(self._url)
            if not self.recordings:
                self._info(f"live view: connected to the Rerun viewer at {self._url}")
            self.recordings.append(Path(meta.episode_id))
        self._rec, self._meta, self._start_ns = rec, meta, None
        self._description = description
        self._duration_s = duration_s
        self._known_ranges = ranges
        self._states, self._blueprint_sent = [], False
        self._surface_m: np.ndarray | None = None
        est = self.estimator
        vd.log_styles(
            rec,
            surface=False,
            classes=est.classes if est is not None else None,
            viscosity=bool(est is not None and est.has_viscosity),
        )
        extra = [("live estimate", f"run {self._estimate.name}")] if self._estimate and est else []
        vd.log_labels(rec, meta, extra)
        vd.log_qa(rec, "QA is computed when the episode closes (`visclab view` shows it).")
        scene_view.log_robot_model(rec)
        if camera is not None:
            (position, orientation), k, resolution = camera
            scene_view.log_camera(rec, position, orientation, k, resolution)
        for name, model in (further or {}).items():
            if model is not None:
                (position, orientation), k, resolution = model
                entity = scene_view.camera_3d_entity(name)
                scene_view.log_camera(rec, position, orientation, k, resolution, entity)

    def _end_recording(self) -> None:
        if self._rec is None:
            return
        self._flush_states(force=True)
        self._rec.flush()
        self._rec.disconnect()
        self._rec = None

    def _log_event(self, event: EpisodeEvent) -> None:
        if self._start_ns is None:
            self._start_ns = event.time_ns  # record_start: the first event of an episode
            assert self._meta is not None
            vd.start_recording(self._rec, self._meta.episode_id, self._start_ns)
            marker = EpisodeEvent(
                self._start_ns,
                f"episode {self._meta.episode_id}",
                self._description,
            )
            vd.log_event(self._rec, marker, self._start_ns)
        vd.log_event(self._rec, event, self._start_ns)

    def _log_frame(self, frame: CapturedFrame) -> None:
        image = frame.pixels()  # a pass-through frame's JPEG is decoded here, at live rate
        height, width = image.shape[:2]
        if width > LIVE_IMAGE_WIDTH_PX:
            size = (LIVE_IMAGE_WIDTH_PX, max(1, round(height * LIVE_IMAGE_WIDTH_PX / width)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, LIVE_JPEG_QUALITY])
        if ok:
            entity = vd.camera_entity(frame.camera)
            data = [jpeg.tobytes()]
            vd.log_jpeg_frames(self._rec, [frame.capture_time_ns], data, self._start_ns, entity)
        if frame.surface is not None and len(frame.surface[1]) >= 2:  # the simulated lab
            self._log_surface(frame.capture_time_ns, np.asarray(frame.surface[1]))
        if frame.scene is not None:
            scene_view.log_scene_points(
                self._rec, frame.capture_time_ns, *frame.scene, self._start_ns
            )

    def _log_surface(self, time_ns: int, height_m: np.ndarray) -> None:
        """The true surface at the walls and the middle, as the saved view shows it."""
        # Lazy: rerun loads only where something is drawn (not to record).
        import rerun as rr

        walls = np.array([height_m[0], height_m[height_m.size // 2], height_m[-1]])
        if self._surface_m is None:
            self._surface_m = walls
            self._rec.log(vd.SURFACE, vd.series_lines(vd.SURFACE_STYLE), static=True)
        vd.set_time(self._rec, time_ns, self._start_ns)
        self._rec.log(vd.SURFACE, rr.Scalars(walls))

    def _flush_states(self, *, force: bool) -> None:
        if not self._states or self._rec is None or self._start_ns is None:
            return
        now_s = time.monotonic()
        if not force and now_s - self._last_flush_s < STATE_FLUSH_S:
            return
        self._last_flush_s = now_s
        if not self._blueprint_sent:
            est = self.estimator
            estimate_views: list[str] = []
            if est is not None:
                if est.classes:
                    estimate_views.append(vd.ESTIMATE_CLASS)
                if est.has_viscosity:
                    estimate_views.append(vd.ESTIMATE_VISCOSITY)
            self._rec.send_blueprint(
                vd.blueprint(
                    live_ranges(
                        self._states[0],
                        est is not None,
                        {**(self._known_ranges or {}), **self._surface_range()},
                    ),
                    duration_s=self._duration_s,
                    estimate=estimate_views,
                    cameras=self._further,
                )
            )
            self._blueprint_sent = True
        vd.log_state(self._rec, vd.StateColumns.from_samples(self._states), self._start_ns)
        scene_view.log_arm(
            self._rec,
            np.array([s.time_ns for s in self._states], dtype=np.int64),
            np.array([s.joint_positions_rad for s in self._states], dtype=float),
            np.array([s.finger_positions_m for s in self._states], dtype=float),
            self._start_ns,
        )
        self._states = []

    def _surface_range(self) -> dict[str, tuple[float, float]]:
        if self._surface_m is None:
            return {}
        middle = float(self._surface_m.mean())  # at rest; water sloshes by ±15 mm
        return {vd.SURFACE: vd.padded_range(middle - 0.02, middle + 0.02, 0.0)}

    def _log_estimate(self, item: Any) -> None:
        # Lazy: rerun loads only where something is drawn (not to record).
        import rerun as rr

        if self._meta is None or item.episode_id != self._meta.episode_id:
            return
        if item.note is not None:  # what the provisional one lacks, or the final answer
            note = EpisodeEvent(item.time_ns, "live estimate", item.note)
            vd.log_event(self._rec, note, self._start_ns)
            return
        vd.set_time(self._rec, item.time_ns, self._start_ns)
        if item.class_probs is not None:
            self._rec.log(vd.ESTIMATE_CLASS, rr.Scalars(np.asarray(item.class_probs)))
        if item.viscosity_cp is not None:
            mean, sd = item.running_viscosity_cp, item.running_viscosity_sd_cp
            self._rec.log(
                vd.ESTIMATE_VISCOSITY,
                rr.Scalars(np.asarray([item.viscosity_cp, mean, mean - sd, mean + sd])),
            )


class _Stop(Exception):
    pass
