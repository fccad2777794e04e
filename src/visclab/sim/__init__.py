"""The simulated lab: pymunk rigid bodies + reduced-order sloshing + OpenCV camera.

Entry points: :class:`SimConfig` and :class:`SimLab` (see docs/sim.md and
docs/architecture.md). Heavy modules (pymunk, OpenCV) load when these are first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from visclab.sim.errors import SimError

if TYPE_CHECKING:
    from visclab.sim.config import SimConfig
    from visclab.sim.lab import SimLab

__all__ = ["SimConfig", "SimError", "SimLab"]


def __getattr__(name: str) -> Any:
    if name == "SimConfig":
        # Lazy: `visclab --help` loads only what lists the commands.
        from visclab.sim.config import SimConfig

        return SimConfig
    if name == "SimLab":
        # Lazy: `visclab --help` must not load cv2 or pymunk.
        from visclab.sim.lab import SimLab

        return SimLab
    raise AttributeError(f"module 'visclab.sim' has no attribute {name!r}")
