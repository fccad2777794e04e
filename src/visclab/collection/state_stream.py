"""A bounded hand-off of robot states from a driver's callback thread to the recorder.

A driver that reports every state of its control loop (franky's motion callback, 1 kHz)
offers each one here from its own thread; the recorder takes them all on its next tick and
hands them to the episode sink, whose writer thread encodes them. :meth:`StateStream.offer`
never blocks and never waits for the taker: a full stream refuses the state and counts it
as dropped (the recorder logs a ``state_dropped`` event), so a stalled recorder can cost
samples, never the control loop its time.

One producer thread and one taker thread: ``deque.append`` and ``popleft`` are atomic, the
length check before an append can only be stale towards fewer states (the taker only
removes), so no lock is needed.
"""

from __future__ import annotations

from collections import deque
from typing import Generic, TypeVar

Item = TypeVar("Item")

DEFAULT_CAPACITY = 2000
"""States held at most: 2 s at 1 kHz, longer than any stall of a working recorder (a
1920 × 1440 sim frame renders in ~90 ms on the recorder's thread, ``bench_record.py``)."""


class StateStream(Generic[Item]):
    """Args:
    capacity: states held at most before new ones are dropped.
    """

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"a state stream needs room for at least one state, not {capacity}")
        self.capacity = capacity
        self._items: deque[Item] = deque()
        self.offered = 0
        self.dropped = 0
        """States refused because the stream was full (never reset)."""

    def offer(self, item: Item) -> bool:
        """Add one state; False (and counted in :attr:`dropped`) when the stream is full."""
        self.offered += 1
        if len(self._items) >= self.capacity:
            self.dropped += 1
            return False
        self._items.append(item)
        return True

    def take_all(self) -> list[Item]:
        """Every state offered since the last call, oldest first."""
        taken: list[Item] = []
        items = self._items
        for _ in range(len(items)):
            taken.append(items.popleft())
        return taken

    def __len__(self) -> int:
        return len(self._items)
