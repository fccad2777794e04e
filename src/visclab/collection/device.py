"""``Device``: what the robot and the camera share — connect, disconnect, context manager."""

from __future__ import annotations

import abc
from types import TracebackType
from typing import Self


class Device(abc.ABC):
    """A device to reach and release. Use as a context manager (connect / disconnect)."""

    @abc.abstractmethod
    def connect(self) -> None:
        """Reach the device; raise ``CollectionError`` with what to check when it fails."""

    @abc.abstractmethod
    def disconnect(self) -> None:
        """Release the device (idempotent)."""

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()
