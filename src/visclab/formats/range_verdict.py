"""A training-range verdict: whether one answer's input lay where its head's training
videos did, in words and as table cells. :mod:`visclab.models.feature_range` fits and
measures it; session records, prediction tables and reports store and show it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rich.markup import escape

NO_RANGE = "unknown (no range stored; retrain)"


@dataclass(frozen=True)
class RangeVerdict:
    """Whether one answer's input lies in its head's training range (``in_range`` None:
    unknown, ``reason`` says why)."""

    in_range: bool | None
    distance: float | None = None
    threshold: float | None = None
    reason: str | None = None

    @classmethod
    def unknown(cls, reason: str = NO_RANGE) -> RangeVerdict:
        return cls(None, reason=reason)

    @property
    def column(self) -> str:
        """The table's ``in_range`` cell: ``yes``, ``no`` or the unknown verdict."""
        if self.in_range is None:
            return self.reason or NO_RANGE
        return "yes" if self.in_range else "no"

    def text(self) -> str:
        """The verdict in words, e.g. "outside the training range: distance 7.3,
        threshold 2.1"."""
        if self.in_range is None:
            return f"training range {self.reason or NO_RANGE}"
        where = "within" if self.in_range else "outside"
        return (
            f"{where} the training range: distance {self.distance:.3g}, "
            f"threshold {self.threshold:.3g}"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "in_range": self.in_range,
            "distance": self.distance,
            "threshold": self.threshold,
            "verdict": self.text(),
        }

    @classmethod
    def from_columns(
        cls, in_range: str | None, distance: float | None, threshold: float | None
    ) -> RangeVerdict | None:
        """The verdict a table row (or session record) holds as its ``in_range``,
        ``ood_distance`` and ``ood_threshold`` (None: the row has none)."""
        if in_range is None:
            return None
        if in_range in ("yes", "no") and distance is not None and threshold is not None:
            return cls(in_range == "yes", distance, threshold)
        return cls.unknown(in_range)


def answer_markup(answer: str, verdict: RangeVerdict | None) -> str:
    """An answer as the console shows it (rich markup): bold only within the training
    range; outside it, marked as no sound answer."""
    if verdict is None or verdict.in_range:
        return f"[bold]{escape(answer)}[/]"
    if verdict.in_range is None:
        return f"{escape(answer)} (training range unknown)"
    return f"[yellow]{escape(answer)}, not a sound answer[/]"


def answer_cell(answer: str, in_range: str | None) -> str:
    """An answer as a table cell beside its verdict column (``in_range``): out of range,
    in parentheses (:data:`OUT_OF_RANGE_NOTE` says so under the table); unknown, marked
    ``?``."""
    if not answer or in_range in (None, "yes"):
        return answer
    return f"({answer})" if in_range == "no" else f"{answer}?"


OUT_OF_RANGE_NOTE = (
    "(value): outside the training range, not a sound answer; value?: training range "
    "unknown (no range stored; retrain)"
)
