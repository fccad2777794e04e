"""Fake ``sensor_msgs.msg.JointState`` with a ``header.stamp`` (rospy.Time-like)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Stamp:
    secs: int = 0
    nsecs: int = 0

    def set(self, seconds: float) -> None:
        self.secs = int(seconds)
        self.nsecs = round((seconds - self.secs) * 1e9)

    def to_nsec(self) -> int:
        return self.secs * 1_000_000_000 + self.nsecs

    def to_sec(self) -> float:
        return self.to_nsec() * 1e-9


@dataclass
class Header:
    seq: int = 0
    stamp: Stamp = field(default_factory=Stamp)
    frame_id: str = ""


@dataclass
class JointState:
    header: Header = field(default_factory=Header)
    name: list[str] = field(default_factory=list)
    position: list[float] = field(default_factory=list)
    velocity: list[float] = field(default_factory=list)
    effort: list[float] = field(default_factory=list)
