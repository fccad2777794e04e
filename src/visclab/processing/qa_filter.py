"""``build-dataset --qa strict``: episodes failing QA are left out, with the checks why;
``--qa warn`` keeps them with the failure among the video's warnings.

QA is judged by the worker that processes each log (so it runs in parallel, on the
engine, where a URL's object was staged), with the limits of the processing config
(``qa_limits``, part of its hash) or else the log's own protocol ``qa:`` block. With the
protocol's limits, the QA written at close is used when it is still true of the log
(:func:`visclab.qa.run.still_true_report`: the same visclab code, the bytes it judged and the
record unchanged); otherwise QA is recomputed from the log (decoding and segmenting every
frame, ~0.6 s an episode at 640 × 480). Either way the outlier check is not applied: it
needs the session's other repetitions. A log QA cannot read (or a truncated one) is left
to the processing, which says what is wrong with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from visclab.formats.build_config import ProcessingConfig
from visclab.processing.errors import ProcessingError
from visclab.processing.store import SkippedInput
from visclab.qa.errors import QaError
from visclab.qa.inputs import read_qa_inputs
from visclab.qa.outliers import OUTLIER_CHECK
from visclab.qa.run import check_inputs, still_true_report


def _failed_checks(source: Path, config: ProcessingConfig) -> list | None:
    """The failed checks of ``source`` (empty: it passes), None when QA does not judge it."""

    if source.name.endswith(".partial"):
        return None
    stored = still_true_report(source) if config.qa_limits is None else None
    if stored is not None:
        return [c for c in stored.failed("fail") if c.name != OUTLIER_CHECK]
    try:
        inputs = read_qa_inputs(source)
    except QaError:
        return None
    if inputs.truncated:  # processing refuses it, saying how to recover it
        return None
    report, _ = check_inputs(inputs, config.qa_limits)
    return report.failed("fail")


def _reason(failed: list) -> str:
    return "QA failed: " + "; ".join(f"{c.name} {c.value:.4g} (limit {c.limit})" for c in failed)


class QaExcluded(ProcessingError):
    """``--qa strict``: the log failed QA (a reason to leave it out, not a bad log)."""

    def __init__(self, reason: str, checks: Sequence[str]) -> None:
        super().__init__(reason)
        self.checks = list(checks)

    def __reduce__(self):  # pickled back from pool and Ray workers
        return (QaExcluded, (str(self), self.checks))

    def skipped(self, source: str) -> SkippedInput:
        return SkippedInput(source=source, reason=str(self), qa_checks=self.checks)


def apply_qa(source: Path, config: ProcessingConfig) -> str | None:
    """QA of one log as its worker processes it: ``strict`` raises :class:`QaExcluded` on
    a fail; ``warn`` returns the warning the kept video carries; ``off`` does nothing."""
    if config.qa == "off":
        return None
    failed = _failed_checks(source, config)
    if not failed:
        return None
    if config.qa == "strict":
        raise QaExcluded(_reason(failed), [c.name for c in failed])
    return _reason(failed)
