"""The phases of one episode as QA reads them: event times, state and frames per phase."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from visclab.formats.log_schema import (
    EVENT_GRASP_CLOSED,
    EVENT_PUSH_END,
    EVENT_PUSH_ONSET,
    EVENT_PUSH_START,
    EVENT_RECORD_END,
    EVENT_RELEASED,
    EVENT_SETTLE_END,
)
from visclab.formats.protocol import CameraPose, MotionConfig
from visclab.formats.qa_limits import QaLimits
from visclab.qa.fluid import FluidStrip
from visclab.qa.image_scale import SOURCE_STRIP_WIDTH, ImageScale, calibrated_scale
from visclab.qa.inputs import QaInputs

BOTTLE_LENGTH_CM = 20.0
"""The fluid strip spans the bottle: its width in pixels / this = the image scale where
the log has no camera calibration, as the dataset build derives its px/cm
(``ProcessingConfig.bottle_length_cm``)."""
STRIP_WINDOW_S = 0.3
"""Frames read for the strip's position before the push (the fluid is still)."""
AFTER_PUSH_WINDOW_S = 1.5
"""Frames read for the strip's position after the push: longer than the slowest sloshing
period of a shallow fill (about 1.2 s), so the fluid reaches both ends of the bottle in it
(docs/qa.md, "Slip in both image axes")."""
WIDEST_SHARE = 0.2
"""The bottle's place is read from this share of a window's strips, the widest: a
sloshing shallow fill leaves one end of the bottle dry, which moves the strip's middle
though the bottle did not move."""
AFTER_PUSH_S = 0.2
"""Skip this long after the push end before reading the strip (the end is detected once
the hand has been slow for the hold time, it may still creep a millimetre)."""


@dataclass
class Episode:
    """One episode's log with its protocol's motion, limits, nominal frame rate and camera
    pose (used where the log's ``/tf`` has none)."""

    inputs: QaInputs
    motion: MotionConfig
    limits: QaLimits
    fps: float
    protocol_camera_pose: CameraPose | None = None

    def event(self, name: str) -> int | None:
        return self.inputs.event_ns(name)

    @property
    def push_start_ns(self) -> int | None:
        return self.event(EVENT_PUSH_START)

    @property
    def motion_start_ns(self) -> int | None:
        """QA's t = 0 of the push: the measured onset (``push_onset``) where the log has
        it, else ``push_start`` (older logs; the command's return, maybe before the hand
        moved)."""
        onset = self.event(EVENT_PUSH_ONSET)
        return onset if onset is not None else self.push_start_ns

    @property
    def push_end_ns(self) -> int | None:
        return self.event(EVENT_PUSH_END)

    @property
    def grasp_closed_ns(self) -> int | None:
        return self.event(EVENT_GRASP_CLOSED)

    @property
    def settle_end_ns(self) -> int | None:
        """End of the still part after the push: ``settle_end``, else release or the end."""
        for name in (EVENT_SETTLE_END, EVENT_RELEASED, EVENT_RECORD_END):
            t = self.event(name)
            if t is not None:
                return t
        return int(self.inputs.state_time_ns[-1])

    @property
    def period_ns(self) -> float:
        return 1e9 / self.fps

    def state_mask(self, start_ns: int, end_ns: int) -> np.ndarray:
        t = self.inputs.state_time_ns
        return (t >= start_ns) & (t <= end_ns)

    def position_at(self, time_ns: int) -> np.ndarray:
        """The hand's position at ``time_ns`` (linear between samples)."""
        t = self.inputs.state_time_ns.astype(np.float64)
        p = self.inputs.ee_position_m
        return np.array([np.interp(float(time_ns), t, p[:, k]) for k in range(3)])

    def strips(self, start_ns: int, end_ns: int) -> list[tuple[int, FluidStrip]]:
        return [
            (f.time_ns, f.strip)
            for f in self.inputs.frames
            if start_ns <= f.time_ns <= end_ns and f.strip is not None
        ]

    def strip_center(self, start_ns: int, end_ns: int) -> float | None:
        position = self.strip_position(start_ns, end_ns)
        return None if position is None else position[0]

    def strip_position(self, start_ns: int, end_ns: int) -> tuple[float, float] | None:
        """The bottle's place in the image over a window, in px: over the widest strips
        (:data:`WIDEST_SHARE`), the median middle of the span (x) and of the lowest row
        (y, down), the bottle's wall under the fluid, which sloshing does not move as it
        moves the surface."""
        found = self.strips(start_ns, end_ns)
        if not found:
            return None
        widths = np.asarray([s.width_px for _, s in found])
        least = np.quantile(widths, 1.0 - WIDEST_SHARE, method="lower")
        found = [(t, s) for t, s in found if s.width_px >= least]
        return (
            float(np.median([s.x_center for _, s in found])),
            float(np.median([s.y_max for _, s in found])),
        )

    @property
    def px_per_cm(self) -> float | None:
        scale = self.image_scale
        return None if scale is None else scale.px_per_cm

    @cached_property
    def image_scale(self) -> ImageScale | None:
        """From the camera calibration where the log has it, else the strip's width."""
        return self._calibrated_scale() or self._strip_width_scale()

    def _calibrated_scale(self) -> ImageScale | None:
        """The pinhole's scale at the bottle, which the hand holds: at the middle of the
        push (or the first state sample)."""
        calibration, pose = self.inputs.calibration, self.inputs.camera_pose
        given = self.protocol_camera_pose
        if pose is None and given is not None:
            pose = (given.position_m, given.orientation_xyzw)
        if calibration is None or pose is None:
            return None
        start, end = self.motion_start_ns, self.push_end_ns
        if start is not None and end is not None:
            bottle_m = (self.position_at(start) + self.position_at(end)) / 2
        else:
            bottle_m = self.inputs.ee_position_m[0]
        return calibrated_scale(
            float(calibration.k[0, 0]),
            calibration.width,
            self.inputs.image_width_px,
            pose[0],
            pose[1],
            bottle_m,
        )

    def _strip_width_scale(self) -> ImageScale | None:
        """The strip's width before the push (or over the episode) over the bottle's."""
        start = self.push_start_ns
        found = self.strips(0, start) if start is not None else []
        found = found or self.strips(0, int(self.inputs.state_time_ns[-1]))
        if not found:
            return None
        width_px = float(np.median([s.width_px for _, s in found]))
        return ImageScale(width_px / BOTTLE_LENGTH_CM, SOURCE_STRIP_WIDTH)

    def before_push_center(self) -> float | None:
        position = self.before_push_position()
        return None if position is None else position[0]

    def after_push_center(self) -> float | None:
        position = self.after_push_position()
        return None if position is None else position[0]

    def before_push_position(self) -> tuple[float, float] | None:
        start = self.push_start_ns
        if start is None:
            return None
        return self.strip_position(start - int(STRIP_WINDOW_S * 1e9), start)

    def after_push_position(self) -> tuple[float, float] | None:
        end = self.push_end_ns
        if end is None:
            return None
        first = end + int(AFTER_PUSH_S * 1e9)
        last = min(first + int(AFTER_PUSH_WINDOW_S * 1e9), self.settle_end_ns)
        return self.strip_position(first, last)

    def clip_frames(self, count: int) -> list:
        """The first ``count`` frames at or after the push end (the dataset's clip)."""
        end = self.push_end_ns
        if end is None:
            return []
        return [f for f in self.inputs.frames if f.time_ns >= end][:count]
