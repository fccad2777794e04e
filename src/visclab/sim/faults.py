"""The simulated lab's faults applied to one episode: frames lost, dimmed, occluded, late.

What each fault is, and its defaults, is the protocol's record
(:mod:`visclab.formats.sim_faults`).
"""

from __future__ import annotations

import cv2
import numpy as np

from visclab.formats.sim_faults import SimFault


class EpisodeFaults:
    """The faults of one episode: the camera's applied to each rendered frame, the
    robot's read by the sim backend."""

    def __init__(self, faults: list[SimFault]) -> None:
        self._faults = faults

    def keep(self, index: int, elapsed_s: float) -> bool:
        """False for a frame the camera loses."""
        for f in self._faults:
            periodic = index > 0 and index % f.period == 0  # a lost first frame is invisible
            if f.kind == "dropped_frames" and f.active(elapsed_s) and periodic:
                return False
        return True

    def stamp_offset_ns(self, index: int) -> int:
        offset = 0.0
        for f in self._faults:
            late = f.kind == "late_frames" and index % f.period == f.period // 2
            if f.kind == "clock_offset" or late:
                offset += f.size
        return round(offset * 1e6)

    def _product(self, kind: str) -> float:
        return float(np.prod([f.size for f in self._faults if f.kind == kind]))

    @property
    def push_fraction(self) -> float:
        """Share of the commanded push the hand covers (``short_push``)."""
        return self._product("short_push")

    def fill_factor(self) -> float:
        return self._product("wrong_fill")

    def friction_factor(self) -> float:
        return self._product("weak_grasp")

    def image(self, image: np.ndarray, elapsed_s: float) -> np.ndarray:
        for f in self._faults:
            inside = f.active(elapsed_s)
            if f.kind == "dark_frames" and inside:
                image = cv2.convertScaleAbs(image, alpha=f.size)
            elif f.kind == "occluder" and inside:
                image = _occlude(image, (elapsed_s - f.start) / f.duration)
        return image


def _occlude(image: np.ndarray, progress: float) -> np.ndarray:
    """A neutral grey board a fifth of the image wide crossing it left to right."""
    image = image.copy()
    width = image.shape[1]
    board = max(width // 5, 1)
    x0 = int(-board + progress * (width + board))
    image[:, max(x0, 0) : max(x0 + board, 0)] = 128
    return image
