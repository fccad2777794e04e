"""Episode clocks: what "now" is, and how to wait for a later time.

The orchestrator never calls ``time`` directly. On hardware it runs on :class:`WallClock`
(monotonic time expressed as epoch nanoseconds); in the simulated lab on
:class:`VirtualClock`, whose waits *advance the simulation*, paced to real time when
recording live or as fast as the machine allows with ``--fast``.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable


class Clock(abc.ABC):
    """A source of episode time in int nanoseconds (epoch-based)."""

    description: str = ""
    is_virtual: bool = False
    """Virtual time stands still while the recorder is busy, so nothing can be missed:
    the frame pipeline waits instead of dropping frames."""

    @abc.abstractmethod
    def now_ns(self) -> int:
        """The current episode time."""

    @abc.abstractmethod
    def sleep_until(self, time_ns: int) -> None:
        """Return once :meth:`now_ns` has reached ``time_ns`` (at once if it has)."""

    def arrival_ns(self) -> int:
        """When a real device's sample arrives, on this clock: the same as :meth:`now_ns`
        for a clock that runs in real time."""
        return self.now_ns()


class WallClock(Clock):
    """Monotonic time expressed as epoch ns: immune to NTP steps, comparable across logs."""

    description = "monotonic clock expressed as epoch nanoseconds"

    def __init__(self) -> None:
        self._epoch_at_start_ns = time.time_ns()
        self._monotonic_at_start_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        return self._epoch_at_start_ns + (time.monotonic_ns() - self._monotonic_at_start_ns)

    def sleep_until(self, time_ns: int) -> None:
        while True:
            remaining_s = (time_ns - self.now_ns()) * 1e-9
            if remaining_s <= 0:
                return
            time.sleep(remaining_s)


class VirtualClock(Clock):
    """Simulated time: waiting advances the simulation through ``advance_to``.

    Args:
        start_ns: the virtual time at creation (epoch ns, so logs carry real dates).
        advance_to: steps the simulated world to a time; called with increasing times.
        paced: when true, waiting also waits for the wall clock, so virtual time runs at
            real-time speed (for a live view or a real camera); when false, as fast as
            possible (``--fast``).
    """

    is_virtual = True

    def __init__(
        self, start_ns: int, advance_to: Callable[[int], None], *, paced: bool = True
    ) -> None:
        self._now_ns = int(start_ns)
        self._advance_to = advance_to
        self.paced = paced
        self._wall = WallClock()
        self._wall_offset_ns = self._wall.now_ns() - self._now_ns
        self.description = "simulated lab virtual clock (epoch ns at episode start), " + (
            "paced to real time" if paced else "unpaced (--fast)"
        )

    def now_ns(self) -> int:
        return self._now_ns

    def sleep_until(self, time_ns: int) -> None:
        if time_ns <= self._now_ns:
            return
        self._advance_to(time_ns)
        self._now_ns = int(time_ns)
        if self.paced:
            self._wall.sleep_until(time_ns + self._wall_offset_ns)

    def arrival_ns(self) -> int:
        """Paced: the real time now, on the episode's epoch. A real device beside the
        simulation (a camera) delivers in real time whether or not the simulation keeps
        up, so its samples are stamped by the wall, not by the simulation's progress.
        Unpaced (``--fast``, simulated devices only): :meth:`now_ns`."""
        if self.paced:
            return self._wall.now_ns() - self._wall_offset_ns
        return self._now_ns

    def behind_real_time_s(self) -> float:
        """How far a paced clock lags the wall clock (the simulation is too slow)."""
        return max(0.0, (self._wall.now_ns() - self._wall_offset_ns - self._now_ns) * 1e-9)
