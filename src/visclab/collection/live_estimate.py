"""``record --live --model runs/NAME``: the fluid estimated while the episode is recorded.

A thread of its own (one torch thread) runs :class:`~visclab.models.OnlineEstimator` on
the camera frames after the push end, processed as the run's dataset was: the dataset's
``offset_frames`` skipped after ``push_end``, each frame shrunk by the dataset's decode
reduction (an area resize of the raw image; the dataset decodes the JPEG reduced),
segmented with the dataset's segmenter, cropped with the dataset's scale around the
fluid of the first window (the dataset centres the crop on the whole clip's fluid, which
is not known yet live) and resized to the run's frame size; ``frames`` frames (150) give
the dataset's 138 windows. The final estimate is the majority vote (share of windows)
and/or the mean viscosity (± sd over the windows), as ``visclab predict`` reports them.

The recorder only hands frame references to a bounded queue (``put_nowait``): what the
estimator cannot keep up with is dropped and counted (``frames_skipped``), never waited
for.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from visclab.collection.camera import CapturedFrame
from visclab.collection.manifest import LiveEstimateRecord
from visclab.logging.schema import EVENT_PUSH_END, EpisodeEvent

QUEUE_FRAMES = 16


@dataclass(frozen=True)
class EstimateUpdate:
    """One window's estimate, for the live plots."""

    episode_id: str
    time_ns: int
    class_probs: list[float] | None
    viscosity_cp: float | None
    running_viscosity_cp: float | None
    running_viscosity_sd_cp: float


class LiveEstimator:
    """Feeds live frames to an :class:`OnlineEstimator`; see the module docstring.

    Raises (at construction): ModelError for a run without heads, ProcessingError for a
    run whose dataset config has no crop scale.
    """

    def __init__(self, run: Path, on_update: Callable[[EstimateUpdate], None]) -> None:
        from visclab.models import OnlineEstimator
        from visclab.models.run import Run
        from visclab.processing.segmenters import make_segmenter

        self.run = Path(run)
        self._estimator = OnlineEstimator(run)
        self.config = Run.open(run).processing_config()
        self.config.scale_for_width(self.config.scale_reference_width_px or 1)  # has a scale
        self._segmenter = make_segmenter(self.config)
        heads = self._estimator
        self.classes: list[str] = (
            list(heads.class_head.classifier.classes) if heads.class_head else []
        )
        self.has_viscosity = heads.viscosity_head is not None
        self._on_update = on_update
        self._queue: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=QUEUE_FRAMES)
        self._control: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._finals: dict[str, LiveEstimateRecord] = {}
        self._done = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="live-estimate", daemon=True)
        # producer-side state (recorder thread)
        self._episode: str | None = None
        self._push_end_ns: int | None = None
        self.skipped = 0
        self.error: str | None = None
        self.thread_cpu_s = 0.0

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._control.put(("stop", None))
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(("wake", None))
        self._thread.join(timeout=10.0)

    # -- producer side: never blocks --------------------------------------------------------

    def episode(self, episode_id: str) -> None:
        self._episode, self._push_end_ns, self.skipped = episode_id, None, 0
        self._control.put(("episode", episode_id))

    def event(self, event: EpisodeEvent) -> None:
        if event.name == EVENT_PUSH_END:
            self._push_end_ns = event.time_ns
            self._control.put(("push_end", event.time_ns))

    def frame(self, frame: CapturedFrame) -> None:
        if self._push_end_ns is None or frame.capture_time_ns < self._push_end_ns:
            return
        try:
            self._queue.put_nowait(("frame", frame))
        except queue.Full:
            self.skipped += 1

    def final(self, episode_id: str, timeout_s: float) -> LiveEstimateRecord | None:
        """The final estimate once the clip is done, or what there is after ``timeout_s``."""
        self._control.put(("finish", (episode_id, self.skipped)))
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(("wake", None))
        with self._done:
            self._done.wait_for(lambda: episode_id in self._finals, timeout=timeout_s)
            return self._finals.get(episode_id)

    # -- the estimator thread ---------------------------------------------------------------

    def _run(self) -> None:
        import torch

        torch.set_num_threads(1)
        self._reset(None)
        try:
            self._loop()
        finally:
            self.thread_cpu_s = time.thread_time()

    def _loop(self) -> None:
        while True:
            if not self._drain_control():
                return
            try:
                kind, item = self._queue.get(timeout=0.1)
            except queue.Empty:
                self._maybe_publish(force=True)
                continue
            if not self._drain_control():
                return
            if kind == "frame" and self._current is not None and not self._clip_done:
                try:
                    self._process(item)
                except Exception as error:
                    self.error = str(error)
                    self._clip_done = True
            self._maybe_publish(force=self._queue.empty())

    def _maybe_publish(self, *, force: bool) -> None:
        """After ``final`` was asked: publish when the clip is done, or when no frame is
        left (the episode has ended, what came is all there is)."""
        if self._finish is None or self._current is None or self._current in self._finals:
            return
        if self._clip_done or force:
            self._publish(self._finish, complete=self._clip_done)

    def _drain_control(self) -> bool:
        while True:
            try:
                kind, item = self._control.get_nowait()
            except queue.Empty:
                return True
            if kind == "stop":
                return False
            if kind == "episode":
                self._reset(item)
            elif kind == "push_end":
                self._armed = True
            elif kind == "finish":
                episode_id, skipped = item
                if episode_id == self._current:
                    self._finish = skipped

    def _reset(self, episode_id: str | None) -> None:
        self._estimator.reset()
        self._current = episode_id
        self._finish: int | None = None
        self._armed = False
        self._clip_done = False
        self._seen = 0
        self._buffer: list[tuple[int, np.ndarray]] = []
        self._box: tuple[int, int, int, int] | None = None
        self._votes: Counter[str] = Counter()
        self._viscosities: list[float] = []

    def _segment(self, image: np.ndarray) -> np.ndarray:
        from visclab.processing.from_logs import choose_reduce

        height, width = image.shape[:2]
        reduce = choose_reduce(width, self.config)
        if reduce > 1:
            size = (max(1, width // reduce), max(1, height // reduce))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        return (self._segmenter.segment(image) > 0).astype(np.uint8)

    def _crop(self, mask: np.ndarray) -> np.ndarray:
        assert self._box is not None
        x, y, w, h = self._box
        out = np.zeros((h, w), dtype=np.uint8)
        sx0, sy0 = max(x, 0), max(y, 0)
        sx1, sy1 = min(x + w, mask.shape[1]), min(y + h, mask.shape[0])
        if sx1 > sx0 and sy1 > sy0:
            out[sy0 - y : sy1 - y, sx0 - x : sx1 - x] = mask[sy0:sy1, sx0:sx1]
        size = (self.config.width, self.config.height)
        return cv2.resize(out * np.uint8(255), size, interpolation=cv2.INTER_AREA) > 127

    def _process(self, frame: CapturedFrame) -> None:
        from visclab.processing.crop import crop_box

        if not self._armed:
            return
        self._seen += 1
        if self._seen <= self.config.offset_frames:
            return
        mask = self._segment(frame.image)
        if self._box is None:
            self._buffer.append((frame.capture_time_ns, mask))
            if len(self._buffer) < self._estimator.window:
                return
            self._box = crop_box(np.stack([m for _, m in self._buffer]), self.config, "live")
            pending, self._buffer = self._buffer, []
        else:
            pending = [(frame.capture_time_ns, mask)]
        for time_ns, m in pending:
            self._push(time_ns, self._crop(m))

    def _push(self, time_ns: int, mask: np.ndarray) -> None:
        estimate = self._estimator.push(mask)
        if estimate is None:
            return
        if estimate.windows >= self.config.windows_per_video:  # 138, as the dataset's
            self._clip_done = True
        probs = None
        if estimate.class_probs is not None:
            probs = [estimate.class_probs[c] for c in self.classes]
            self._votes[estimate.fluid_class or ""] += 1
        sd = 0.0
        if estimate.viscosity_cp is not None:
            self._viscosities.append(estimate.viscosity_cp)
            sd = float(np.std(self._viscosities))
        assert self._current is not None
        self._on_update(
            EstimateUpdate(
                self._current,
                time_ns,
                probs,
                estimate.viscosity_cp,
                estimate.running_viscosity_cp,
                sd,
            )
        )

    def _publish(self, skipped: int, *, complete: bool) -> None:
        assert self._current is not None
        windows = max(sum(self._votes.values()), len(self._viscosities))
        final = LiveEstimateRecord(
            run=str(self.run), windows=windows, frames_skipped=skipped, complete=complete
        )
        if self._votes:
            top = max(self._votes.values())
            final.fluid_class = next(c for c in self.classes if self._votes.get(c, 0) == top)
            final.class_vote_share = top / sum(self._votes.values())
        if self._viscosities:
            final.viscosity_cp = float(np.mean(self._viscosities))
            final.viscosity_std_cp = float(np.std(self._viscosities))
        with self._done:
            self._finals[self._current] = final
            self._done.notify_all()
