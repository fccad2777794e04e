"""Faults the simulated lab can inject, so users (and tests) can rehearse what QA catches.

A protocol's ``sim_faults:`` list (or ``visclab record --inject KIND[@SAMPLE[:REP]]``)
names each fault, the episodes it hits (a sample and optionally repetitions; all when
left out) and its size. Each fault imitates one thing that goes wrong in a real lab:

* ``weak_grasp``: fingertip friction × ``value`` (default 0.004): the bottle slips out
  of the fingers.
* ``short_push``: the push covers ``value`` (default 0.9) of its commanded displacement.
* ``dropped_frames``: every ``every``-th frame (default 5) from ``start_s`` (0 s) for
  ``duration_s`` (0.6 s) is lost (three frames, before the push: the clip keeps 150).
* ``late_frames``: every ``every``-th frame (default 10) is stamped ``value`` ms late (12).
* ``dark_frames``: frames from ``start_s`` (2.5 s) for ``duration_s`` (0.3 s) are dimmed
  to ``value`` (0.5) of their brightness: the light goes out.
* ``occluder``: a grey board passes in front of the bottle from ``start_s`` (3 s) for
  ``duration_s`` (1 s).
* ``clock_offset``: the camera's timestamps run ``value`` ms (100) ahead of the robot's.
* ``wrong_fill``: the bottle holds ``value`` (0.3) of the protocol's fill: the outlier
  check (``outlier.sloshing``) warns against the sample's other repetitions (docs/qa.md,
  "Faults to rehearse with", says which fills it catches).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from visclab.formats.base import FrozenRecord

FaultKind = Literal[
    "weak_grasp",
    "short_push",
    "dropped_frames",
    "late_frames",
    "dark_frames",
    "occluder",
    "clock_offset",
    "wrong_fill",
]
FAULT_KINDS: tuple[str, ...] = FaultKind.__args__  # type: ignore[attr-defined]
DEFAULT_VALUES: dict[str, float] = {
    "weak_grasp": 0.004,
    "short_push": 0.9,
    "dropped_frames": 0.0,
    "late_frames": 12.0,
    "dark_frames": 0.5,
    "occluder": 0.0,
    "clock_offset": 100.0,
    "wrong_fill": 0.3,
}
DEFAULT_START_S = {"dropped_frames": 0.0, "dark_frames": 2.5, "occluder": 3.0}
DEFAULT_DURATION_S = {"dropped_frames": 0.6, "dark_frames": 0.3, "occluder": 1.0}
DEFAULT_EVERY = {"dropped_frames": 5, "late_frames": 10}


class SimFault(FrozenRecord):
    """One injected fault and the episodes it hits."""

    kind: FaultKind
    sample: str | None = None
    """The sample whose episodes get the fault; None: every sample."""
    repetitions: list[int] | None = None
    """0-based repetitions hit; None: all."""
    value: float | None = Field(None, ge=-1e4, le=1e4)
    start_s: float | None = Field(None, ge=0.0, le=600.0)
    duration_s: float | None = Field(None, gt=0.0, le=600.0)
    every: int | None = Field(None, ge=2, le=10_000)

    def hits(self, sample: str, repetition: int) -> bool:
        return (self.sample is None or self.sample == sample) and (
            self.repetitions is None or repetition in self.repetitions
        )

    @property
    def size(self) -> float:
        return self.value if self.value is not None else DEFAULT_VALUES[self.kind]

    @property
    def start(self) -> float:
        return self.start_s if self.start_s is not None else DEFAULT_START_S.get(self.kind, 0.0)

    @property
    def duration(self) -> float:
        if self.duration_s is not None:
            return self.duration_s
        return DEFAULT_DURATION_S.get(self.kind, 0.3)

    def active(self, elapsed_s: float) -> bool:
        return self.start <= elapsed_s < self.start + self.duration

    @property
    def period(self) -> int:
        return self.every if self.every is not None else DEFAULT_EVERY.get(self.kind, 10)


def parse_inject(spec: str) -> SimFault:
    """``KIND``, ``KIND@SAMPLE`` or ``KIND@SAMPLE:REP`` (``--inject``) → a fault.

    Raises:
        ValueError: an unknown kind or a repetition that is not a number.
    """
    kind, _, target = spec.partition("@")
    if kind not in FAULT_KINDS:
        raise ValueError(f"unknown fault {kind!r} (known: {', '.join(FAULT_KINDS)})")
    sample, _, repetition = target.partition(":")
    if repetition and not repetition.isdigit():
        raise ValueError(f"--inject {spec}: the repetition after ':' must be a number")
    return SimFault(
        kind=kind,  # type: ignore[arg-type]
        sample=sample or None,
        repetitions=[int(repetition)] if repetition else None,
    )
