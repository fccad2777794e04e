"""The QA result of one episode as a typed record, and its MCAP metadata form.

The ``visclab.episode.qa`` metadata record holds, per check, ``<name>.value``,
``<name>.limit``, ``<name>.verdict`` and ``<name>.detail``, plus the overall ``verdict``
and the episode's sloshing metrics (``sloshing.<metric>``) that the outlier check
compares across a session; written at close, also what it covers (``covers.bytes``,
``covers.sha256``, ``covers.qa_code``: :mod:`visclab.qa.provenance`). MCAP metadata
values are strings; :meth:`QaReport.to_metadata` and :meth:`QaReport.from_metadata` are
the only code converting.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from visclab.formats.errors import FormatError
from visclab.formats.log_schema import QA_METADATA_NAME
from visclab.formats.qa_limits import CHECK_NAMES

QA_FORMAT_VERSION = 1
Verdict = Literal["pass", "warn", "fail"]
_ORDER: dict[str, int] = {"pass": 0, "warn": 1, "fail": 2}


class QaCheck(BaseModel):
    """One check: what was measured, against what, and the verdict.

    ``value`` is NaN when the log did not allow measuring (the verdict then says so:
    fail for a check whose input is missing, pass for one that does not apply).
    """

    model_config = ConfigDict(frozen=True)

    name: str
    value: float
    limit: str
    """The limit as written for people, e.g. ``≤ 0.01 m`` or ``≥ 150``."""
    verdict: Verdict
    detail: str = ""


class QaReport(BaseModel):
    """Every check of one episode; ``verdict`` is the worst of them."""

    model_config = ConfigDict(frozen=True)

    episode_id: str
    sample: str
    source: str = ""
    checks: list[QaCheck]
    sloshing: dict[str, float] = {}
    format_version: int = QA_FORMAT_VERSION
    covered_bytes: int = Field(0, ge=0)
    """How many of the log's first bytes this report judged (0: not stated)."""
    covered_sha256: str = Field("", pattern=r"^([0-9a-f]{64})?$")
    """SHA-256 of those bytes and of this record's other fields (:mod:`visclab.qa.provenance`)."""
    qa_code: str = Field("", pattern=r"^([0-9a-f]{32})?$")
    """The digest of the code that judged them (:func:`visclab.qa.provenance.qa_code_digest`)."""

    @property
    def verdict(self) -> Verdict:
        return worst(c.verdict for c in self.checks)

    def failed(self, at_least: Verdict = "fail") -> list[QaCheck]:
        return [c for c in self.checks if _ORDER[c.verdict] >= _ORDER[at_least]]

    def check(self, name: str) -> QaCheck | None:
        return next((c for c in self.checks if c.name == name), None)

    def with_check(self, check: QaCheck) -> QaReport:
        """This report with ``check`` replacing the one of the same name (or added)."""
        checks = [c for c in self.checks if c.name != check.name] + [check]
        return self.model_copy(update={"checks": checks})

    def short(self) -> str:
        """``pass``, or the verdict and the checks behind it: ``fail (grasp.slip)``."""
        bad = self.failed("warn")
        if not bad:
            return "pass"
        worst_verdict = self.verdict
        names = ", ".join(c.name for c in bad if c.verdict == worst_verdict)
        return f"{worst_verdict} ({names})"

    def markdown(self) -> str:
        """A compact table for the viewer's QA panel: the failures and warnings first."""
        rank = {"fail": 0, "warn": 1, "pass": 2}
        rows = [f"**QA: {self.short()}**", "", "| check | value | limit | |", "|---|---|---|---|"]
        for check in sorted(self.checks, key=lambda c: rank[c.verdict]):
            rows.append(f"| {check.name} | {check.value:.4g} | {check.limit} | {check.verdict} |")
        return "\n".join(rows)

    def to_metadata(self) -> dict[str, str]:
        record = {
            "format_version": str(self.format_version),
            "episode_id": self.episode_id,
            "sample": self.sample,
            "verdict": self.verdict,
        }
        for check in self.checks:
            record[f"{check.name}.value"] = repr(float(check.value))
            record[f"{check.name}.limit"] = check.limit
            record[f"{check.name}.verdict"] = check.verdict
            record[f"{check.name}.detail"] = check.detail
        for metric, value in self.sloshing.items():
            record[f"sloshing.{metric}"] = repr(float(value))
        if self.covered_bytes:
            record["covers.bytes"] = str(self.covered_bytes)
            record["covers.sha256"] = self.covered_sha256
            record["covers.qa_code"] = self.qa_code
        return record

    @classmethod
    def from_metadata(cls, record: dict[str, str], source: str = "") -> QaReport:
        """Parse a ``visclab.episode.qa`` record.

        Raises:
            FormatError: the record is malformed (hand-edited or damaged).
        """
        try:
            names = sorted(
                {k.rsplit(".", 1)[0] for k in record if k.endswith(".verdict")},
                key=_report_order,
            )
            checks = [
                QaCheck(
                    name=name,
                    value=float(record[f"{name}.value"]),
                    limit=record[f"{name}.limit"],
                    verdict=record[f"{name}.verdict"],  # type: ignore[arg-type]
                    detail=record.get(f"{name}.detail", ""),
                )
                for name in names
            ]
            sloshing = {
                k.removeprefix("sloshing."): float(v)
                for k, v in record.items()
                if k.startswith("sloshing.")
            }
            return cls(
                episode_id=record["episode_id"],
                sample=record["sample"],
                source=source,
                checks=checks,
                sloshing=sloshing,
                format_version=int(record.get("format_version", "0")),
                covered_bytes=int(record.get("covers.bytes", "0")),
                covered_sha256=record.get("covers.sha256", ""),
                qa_code=record.get("covers.qa_code", ""),
            )
        except (KeyError, ValueError, ValidationError) as error:
            raise FormatError(
                f"{source or 'the log'}: its '{QA_METADATA_NAME}' record is malformed "
                f"({type(error).__name__}: {error}); recompute it with `visclab qa`"
            ) from None


def worst(verdicts: object) -> Verdict:
    result: Verdict = "pass"
    for verdict in verdicts:  # type: ignore[attr-defined]
        if _ORDER[verdict] > _ORDER[result]:
            result = verdict
    return result


def finite_or_nan(value: float) -> float:
    return float(value) if math.isfinite(value) else math.nan


def _report_order(name: str) -> tuple[int, str]:
    return (CHECK_NAMES.index(name) if name in CHECK_NAMES else len(CHECK_NAMES), name)


def qa_short(record: dict[str, str] | None, path: object) -> str | None:
    """``pass`` / ``fail (checks…)`` from a stored QA record; None when there is none."""
    if record is None:
        return None
    try:
        return QaReport.from_metadata(record, str(path)).short()
    except FormatError:
        return "unreadable QA record"
