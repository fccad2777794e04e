"""``record --live --model runs/NAME``: the fluid estimated while the episode is recorded.

One processing path. The estimator reads the frames the log holds: the episode sink
hands it each record once written (the frame's JPEG bytes as they are in the log), kept
in a :class:`~visclab.episode_log.written.WrittenLog`. Both of its estimates call the
processing's own functions with the run's dataset config (reduced JPEG decode, segmenter,
crop, resize, frame offset):

* **Final answer**, at ``settle_end`` (once a frame captured after it is in the log, or
  the episode ends): the clip is processed from what the log holds by
  :func:`~visclab.processing.from_logs.processed_clip_from_reader` and predicted by
  :class:`~visclab.models.prediction.Predictor`, both heads, exactly as ``visclab predict``
  does on the closed log. It goes into the session table and ``session.json``.
* **Provisional plots** while the episode runs: :class:`~visclab.models.OnlineEstimator`
  on the frames after the ``push_end`` event + the dataset's ``offset_frames``, only the
  clip's windows (the dataset's 138). What it cannot know yet, it says in the live view:
  the push end measured from the whole state, the crop centred on the whole clip's fluid
  (it centres on the first window's), the clip head's call.

The writer thread only appends records under a lock; the estimator thread polls them.
When it falls behind it skips to the newest frame and counts the skipped ones
(``frames_skipped``); no window spans a skipped frame.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from visclab.collection.live import LiveEstimateSource
from visclab.episode_log.written import WrittenLog
from visclab.formats.log_schema import (
    EVENT_ABORTED,
    EVENT_PUSH_END,
    EVENT_PUSH_START,
    EVENT_RECORD_END,
    EVENT_SETTLE_END,
    CameraFrame,
    EpisodeEvent,
    EpisodeMetadata,
)
from visclab.formats.session_record import LiveEstimateRecord
from visclab.masks.segmenters import make_segmenter
from visclab.models import OnlineEstimator
from visclab.models.batch import prediction_row
from visclab.models.prediction import Predictor
from visclab.processing.crop import crop_box, crop_with_box
from visclab.processing.from_logs import processed_clip_from_reader, segment_frames

BEHIND_FRAMES = 16
"""Frames the provisional estimate may fall behind before it skips to the newest."""


@dataclass(frozen=True)
class EstimateUpdate:
    """One provisional window's estimate, or (``final`` set) the final answer."""

    episode_id: str
    time_ns: int
    class_probs: list[float] | None = None
    viscosity_cp: float | None = None
    running_viscosity_cp: float | None = None
    running_viscosity_sd_cp: float = 0.0
    note: str | None = None  # what the provisional estimate has not seen yet
    final: LiveEstimateRecord | None = None


class LiveEstimator:
    """Estimates each episode from its log as it is written; see the module docstring.

    Raises (at construction): ModelError for a run without heads, ProcessingError for a
    run whose dataset config has no crop scale.
    """

    def __init__(self, run: Path, on_update: Callable[[EstimateUpdate], None]) -> None:

        self.run = Path(run)
        self._predictor = Predictor(run, device="cpu")
        self._online = OnlineEstimator(run)
        self.config = self._predictor.run.processing_config()
        self.config.scale_for_width(self.config.scale_reference_width_px or 1)  # has a scale
        self._segmenter = make_segmenter(self.config)
        heads = self._online
        self.classes: list[str] = (
            list(heads.class_head.classifier.classes) if heads.class_head else []
        )
        self.has_viscosity = heads.viscosity_head is not None
        self._on_update = on_update
        self._control: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._finals: dict[str, LiveEstimateRecord | None] = {}
        self.final_latency_s: dict[str, float] = {}
        """Wall seconds from ``settle_end`` reaching the log to the final answer."""
        self._done = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="live-estimate", daemon=True)
        # writer-thread state
        self._log: WrittenLog | None = None
        self._settle_end_ns: int | None = None
        self._settle_end_wall_s = 0.0
        self._final_asked = False
        self.error: str | None = None
        self.thread_cpu_s = 0.0

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._control.put(("stop", None))
        self._thread.join(timeout=10.0)

    # -- producer side: never blocks --------------------------------------------------------

    def episode(self, episode_id: str) -> None:
        """A new episode starts; its records come through :meth:`log_tap`."""
        self._log, self._settle_end_ns = None, None

    def log_tap(self, path: Path, metadata: EpisodeMetadata) -> Callable[[Any], None]:
        """The episode sink's tap for the log at ``path`` (called on the writer thread)."""
        log = WrittenLog(path, metadata)
        episode_id = metadata.episode_id
        self._log, self._settle_end_ns, self._final_asked = log, None, False
        self._control.put(("episode", (episode_id, log)))

        def written(record: Any) -> None:
            if self._final_asked:
                return  # the final answer reads what the log held then; keep no more
            log.add(record)
            if isinstance(record, EpisodeEvent):
                self._on_event(episode_id, log, record)
            elif (
                isinstance(record, CameraFrame)
                and self._settle_end_ns is not None
                and record.capture_time_ns > self._settle_end_ns
            ):
                self._ask_final(episode_id)

        return written

    def _on_event(self, episode_id: str, log: WrittenLog, event: EpisodeEvent) -> None:
        if event.name == EVENT_PUSH_START and log.keep_frames_from_ns is None:
            log.keep_frames_from_ns = event.time_ns
        elif event.name == EVENT_PUSH_END:
            self._control.put(("push_end", (episode_id, event.time_ns)))
        elif event.name == EVENT_SETTLE_END:
            self._settle_end_ns, self._settle_end_wall_s = event.time_ns, time.monotonic()
        elif event.name in (EVENT_RECORD_END, EVENT_ABORTED):
            self._ask_final(episode_id)

    def _ask_final(self, episode_id: str) -> None:
        if (
            self._log is not None
            and self._log.metadata.episode_id == episode_id
            and not self._final_asked
        ):
            self._final_asked = True
            self._control.put(("final", (episode_id, self._settle_end_ns is not None)))

    def final(self, episode_id: str, timeout_s: float) -> LiveEstimateRecord | None:
        """The episode's final answer (None: the episode never reached ``settle_end``, or
        the answer took longer than ``timeout_s``)."""
        if self._log is None or self._log.metadata.episode_id != episode_id:
            return None  # no log was written for it
        self._ask_final(episode_id)
        with self._done:
            self._done.wait_for(lambda: episode_id in self._finals, timeout=timeout_s)
            return self._finals.get(episode_id)

    # -- the estimator thread ---------------------------------------------------------------

    def _run(self) -> None:
        torch.set_num_threads(1)
        self._current: tuple[str, WrittenLog] | None = None
        try:
            self._loop()
        finally:
            self.thread_cpu_s = time.thread_time()

    def _loop(self) -> None:
        busy = False
        while True:
            try:
                kind, item = self._control.get(timeout=0.0 if busy else 0.02)
            except queue.Empty:
                busy = self._current is not None and self._provisional_step()
                continue
            if kind == "stop":
                return
            if kind == "episode":
                self._current = item
                self._provisional = _Provisional(self, *item)
            elif self._current is None or item[0] != self._current[0]:
                continue  # an earlier episode's
            elif kind == "push_end":
                self._provisional.push_end(item[1])
            elif kind == "final":
                self._publish_final(*item)
                self._current = None

    def _provisional_step(self) -> bool:
        """One provisional frame; True when there may be more waiting."""
        try:
            return self._provisional.step()
        except Exception as error:  # the provisional plots stop; the final answer follows
            self.error = str(error)
            self._provisional.done = True
            return False

    def _publish_final(self, episode_id: str, settled: bool) -> None:
        final = None
        if settled:
            assert self._current is not None
            final = self._final_answer(self._current[1], self._provisional.skipped)
            self.final_latency_s[episode_id] = time.monotonic() - self._settle_end_wall_s
            note = f"final (as `visclab predict` on the log): {final.short()}"
            self._on_update(
                EstimateUpdate(episode_id, self._settle_end_ns or 0, note=note, final=final)
            )
        with self._done:
            self._finals[episode_id] = final
            self._done.notify_all()

    def _final_answer(self, log: WrittenLog, skipped: int) -> LiveEstimateRecord:
        """``predict`` on what the log holds at ``settle_end``."""

        written = log.snapshot()
        try:
            clip = processed_clip_from_reader(written, self.config)
            prediction = self._predictor.predict_clip(
                clip.frames,
                source=str(log.path),
                surface_motion_percent=clip.surface_motion_percent,
                motion_problem=clip.motion_problem,
            )
            row = prediction_row(str(log.path), "", prediction)
        except Exception as error:  # ProcessingError, ModelError, a bug: said in the table
            return LiveEstimateRecord(
                run=str(self.run),
                windows=0,
                frames_skipped=skipped,
                complete=False,
                error=str(error),
            )
        fields = row.model_dump(exclude={"source", "run_sha256", "error", "frames", "scheme"})
        record = LiveEstimateRecord(run=str(self.run), frames_skipped=skipped, **fields)
        if row.clip_head_fluid_class is not None:
            record.answer, record.answer_head = row.clip_head_fluid_class, "clip head"
        elif row.clip_head_viscosity_cp is not None:
            record.answer = f"{row.clip_head_viscosity_cp:.3g} cP"
            record.answer_head = "clip head"
        elif row.fluid_class is not None:
            record.answer, record.answer_head = row.fluid_class, "windows"
        elif row.viscosity_cp is not None:
            record.answer = f"{row.viscosity_cp:.3g} ± {row.viscosity_std_cp or 0:.2g} cP"
            record.answer_head = "windows"
        return record


class _Provisional:
    """The provisional windows of one episode (estimator thread): the processing's
    functions on the logged frames after the ``push_end`` event + ``offset_frames``."""

    def __init__(self, owner: LiveEstimator, episode_id: str, log: WrittenLog) -> None:
        self.owner, self.episode_id, self.log = owner, episode_id, log
        self.config = owner.config
        self.estimator = owner._online
        self.estimator.reset()
        self.first: int | None = None  # log position of the clip's first frame (provisional)
        self.next = 0
        self.last_pushed: int | None = None
        self.buffer: list[tuple[int, int, np.ndarray]] = []  # (position, time, mask)
        self.box: tuple[int, int, int, int] | None = None
        self.viscosities: list[float] = []
        self.skipped = 0
        self.done = False

    def push_end(self, push_end_ns: int) -> None:
        times = self.log.frame_times_ns()
        self.first = int(np.searchsorted(times, push_end_ns)) + self.config.offset_frames
        self.next = self.first

    def step(self) -> bool:

        if self.first is None or self.done:
            return False
        end = self.first + self.config.frames  # the clip's frames only
        available = min(self.log.frame_count, end)
        if available <= self.next:
            self.done = self.next >= end
            return False
        if available - self.next > BEHIND_FRAMES:  # behind: skip to the newest frame
            self.skipped += available - 1 - self.next
            self.next = available - 1
        position = self.next
        self.next += 1
        masks, _ = segment_frames(
            self.log, position, position + 1, self.config, self.owner._segmenter
        )
        time_ns = int(self.log.frame_times_ns()[position])
        self.buffer.append((position, time_ns, masks[0]))
        if self.box is None:
            if len(self.buffer) < self.estimator.window:
                return True
            stack = np.stack([m for _, _, m in self.buffer])
            self.box = crop_box(stack, self.config, str(self.log.path))
            self._note(time_ns)
        pending, self.buffer = self.buffer, []
        frames = crop_with_box(np.stack([m for _, _, m in pending]), self.box, self.config)
        for (pos, t, _), frame in zip(pending, frames, strict=True):
            self._push(pos, t, frame)
        return True

    def _note(self, time_ns: int) -> None:
        self.owner._on_update(
            EstimateUpdate(
                self.episode_id,
                time_ns,
                note=(
                    "provisional: push end from the push_end event, crop "
                    f"centred on the fluid of the first {self.estimator.window} frames; not "
                    "seen yet: the clip's whole fluid position, its push end measured from "
                    f"the robot state, frames after the clip's {self.config.frames}, the clip "
                    "head's call. The final answer (as `visclab predict`) comes at settle_end."
                ),
            )
        )

    def _push(self, position: int, time_ns: int, frame: np.ndarray) -> None:
        if self.last_pushed is not None and position != self.last_pushed + 1:
            self.estimator.skip(position - self.last_pushed - 1)  # no window spans a gap
        self.last_pushed = position
        estimate = self.estimator.push(frame)
        if estimate is None:
            return
        probs = None
        if estimate.class_probs is not None:
            probs = [estimate.class_probs[c] for c in self.owner.classes]
        sd = 0.0
        if estimate.viscosity_cp is not None:
            self.viscosities.append(estimate.viscosity_cp)
            sd = float(np.std(self.viscosities))
        self.owner._on_update(
            EstimateUpdate(
                self.episode_id,
                time_ns,
                probs,
                estimate.viscosity_cp,
                estimate.running_viscosity_cp,
                sd,
            )
        )


def source(run: Path) -> LiveEstimateSource:
    """``record --live --model RUN``: the run's heads as the live view's estimate."""
    return LiveEstimateSource(str(run), lambda on_update: LiveEstimator(Path(run), on_update))
