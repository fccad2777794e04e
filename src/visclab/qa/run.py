"""QA's entry points: one log (:func:`check_episode`), many (:func:`check_logs`), and the
hook the recorder runs at close (:func:`qa_at_close`)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

from visclab.episode_log import EpisodeReader
from visclab.episode_log.errors import LogError
from visclab.formats.errors import FormatError
from visclab.formats.protocol import MotionConfig, parse_protocol
from visclab.formats.qa_limits import QaLimits
from visclab.formats.qa_record import QA_METADATA_NAME, QaCheck, QaReport
from visclab.qa.checks import CHECKS, Measure, further_camera_checks
from visclab.qa.episode import Episode
from visclab.qa.errors import QaError
from visclab.qa.inputs import QaInputs, read_qa_inputs
from visclab.qa.outliers import OUTLIER_CHECK, outlier_check, sloshing_metrics
from visclab.qa.provenance import covered_sha256, qa_code_digest

DEFAULT_FPS = 30.0


def limits_for(inputs: QaInputs, override: QaLimits | None = None) -> tuple[Episode, QaLimits]:
    """The episode with its protocol's motion, camera pose and ``qa:`` limits
    (``override`` wins)."""
    motion, limits, camera_pose = MotionConfig(), QaLimits(), None
    if inputs.protocol_yaml is not None:
        try:
            protocol = parse_protocol(inputs.protocol_yaml, f"attached to {inputs.path}")
        except FormatError as error:
            raise QaError(f"{inputs.path}: {error}") from None
        motion, limits, camera_pose = protocol.motion, protocol.qa, protocol.camera.pose
    limits = override or limits
    fps = inputs.metadata.camera_fps or DEFAULT_FPS
    return Episode(inputs, motion, limits, fps, camera_pose), limits


def check_inputs(inputs: QaInputs, override: QaLimits | None = None) -> tuple[QaReport, QaLimits]:
    """The report of one episode (outliers not judged yet) and the limits it used."""
    episode, limits = limits_for(inputs, override)
    checks = []
    for name, check in CHECKS.items():
        severity = limits.severity_of(name)
        if severity == "off":
            continue
        try:
            measure = check(episode)
        except (ValueError, IndexError, ZeroDivisionError) as error:  # too little data
            measure = Measure(math.nan, "", False, f"cannot measure: {error}")
        checks.append(
            QaCheck(
                name=name,
                value=measure.value,
                limit=measure.limit,
                verdict="pass" if measure.ok else severity,
                detail=measure.detail,
            )
        )
    checks += _further_camera_checks(episode, limits)
    meta = inputs.metadata
    report = QaReport(
        episode_id=meta.episode_id,
        sample=meta.sample,
        source=str(inputs.path),
        checks=checks,
        sloshing=sloshing_metrics(episode),
    )
    return with_outliers(report, [], limits), limits


def _further_camera_checks(episode: Episode, limits: QaLimits) -> list[QaCheck]:
    """Each further camera's timing checks (``camera.<name>.frames_dropped``…), with the
    severity of the primary camera's check of the same kind."""
    checks = []
    for name, shared, measure in further_camera_checks(episode):
        severity = limits.severity_of(shared)
        if severity == "off":
            continue
        verdict = "pass" if measure.ok else severity
        checks.append(QaCheck(name=name, value=measure.value, limit=measure.limit,
                              verdict=verdict, detail=measure.detail))  # fmt: skip
    return checks


def check_episode(path: str | os.PathLike[str], limits: QaLimits | None = None) -> QaReport:
    """QA of one log from its records alone (outliers not judged: see :func:`check_logs`).

    Raises:
        QaError: the log cannot be read, or its attached protocol is invalid.
    """
    return check_inputs(read_qa_inputs(path), limits)[0]


def check_logs(
    paths: Sequence[Path],
    limits: QaLimits | None = None,
    on_report: Callable[[QaReport], None] | None = None,
) -> list[QaReport | QaError]:
    """QA of every log, then each one's outlier check against its sample's repetitions
    among ``paths``. A log that cannot be checked gives its :class:`QaError` in place."""
    results: list[tuple[QaReport, QaLimits] | QaError] = []
    for path in paths:
        try:
            results.append(check_inputs(read_qa_inputs(path), limits))
        except QaError as error:
            results.append(error)
    reports = [r[0] for r in results if isinstance(r, tuple)]
    final: list[QaReport | QaError] = []
    for result in results:
        if isinstance(result, tuple):
            report = with_outliers(result[0], reports, result[1])
            if on_report is not None:
                on_report(report)
            final.append(report)
        else:
            final.append(result)
    return final


def with_outliers(report: QaReport, siblings: Sequence[QaReport], limits: QaLimits) -> QaReport:
    if limits.severity_of(OUTLIER_CHECK) == "off":
        return report
    return report.with_check(outlier_check(report, siblings, limits))


def stored_report(path: str | os.PathLike[str]) -> QaReport | None:
    """The ``visclab.episode.qa`` record written at close, or None when there is none.

    Raises:
        QaError: the log cannot be read, or the record is there but malformed.
    """
    stored = _stored_record(path)
    return stored[1] if stored is not None else None


def still_true_report(path: str | os.PathLike[str]) -> QaReport | None:
    """The QA written at close when recomputing it would give the same checks: the same
    visclab code judged it, and the log's bytes it covers and the record itself are unchanged
    (None otherwise: no record, an older or hand-made one, a log or record edited or
    damaged since). Its outlier check is the one judged at close, against the
    repetitions recorded before it."""
    try:
        stored = _stored_record(path)
    except QaError:
        return None
    if stored is None:
        return None
    record, report = stored
    if not report.covered_bytes or report.qa_code != qa_code_digest():
        return None
    if covered_sha256(path, report.covered_bytes, record) != report.covered_sha256:
        return None
    return report


def _stored_record(path: str | os.PathLike[str]) -> tuple[dict[str, str], QaReport] | None:

    try:
        record = EpisodeReader(path).metadata_record(QA_METADATA_NAME)
    except LogError as error:
        raise QaError(str(error)) from None
    if record is None:
        return None
    try:
        return record, QaReport.from_metadata(record, str(path))
    except FormatError as error:
        raise QaError(str(error)) from None


def qa_at_close(
    siblings: Callable[[str], list[QaReport]] | None = None,
) -> Callable[[Path], tuple[str, dict[str, str]] | None]:
    """The hook :class:`~visclab.collection.sink.EpisodeSink` runs before finalising a
    log: QA of the ``.partial`` file (every chunk flushed), compared with ``siblings``
    (the session's earlier reports of the same sample). None when QA cannot run: the log
    is still finalised, and ``visclab qa`` says why."""

    def hook(partial: Path) -> tuple[str, dict[str, str]] | None:
        try:
            covered_bytes = partial.stat().st_size
            report, limits = check_inputs(read_qa_inputs(partial))
        except (QaError, OSError):
            return None
        if siblings is not None:
            report = with_outliers(report, siblings(report.sample), limits)
        metadata = report.to_metadata()
        sha256 = covered_sha256(partial, covered_bytes, metadata)
        if sha256 is not None:
            covers = {"covered_bytes": covered_bytes, "covered_sha256": sha256}
            stated = report.model_copy(update={**covers, "qa_code": qa_code_digest()})
            metadata = stated.to_metadata()
        return QA_METADATA_NAME, metadata

    return hook
