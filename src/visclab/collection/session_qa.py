"""The QA reports already in a session, for the outlier check of a new episode."""

from __future__ import annotations

from visclab.formats.qa_record import QaReport
from visclab.formats.session_record import EpisodeStatus, SessionManifest
from visclab.qa.errors import QaError
from visclab.qa.run import stored_report


def stored_reports_of_sample(manifest: SessionManifest, sample: str) -> list[QaReport]:
    """The stored QA of every recorded episode of ``sample`` (unreadable ones left out)."""
    reports = []
    for entry in manifest.entries:
        if entry.sample != sample or entry.status != EpisodeStatus.RECORDED:
            continue
        try:
            report = stored_report(manifest.episode_path(entry.stem))
        except QaError:
            continue
        if report is not None:
            reports.append(report)
    return reports
