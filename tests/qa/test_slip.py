"""grasp.slip on recorded simulated episodes: a bottle that slides down in a weak grasp
fails, a clean smoke episode passes."""

from __future__ import annotations

import pytest

from visclab.qa import QaReport, check_episode


@pytest.fixture(scope="module")
def slip_reports(smoke_episode) -> dict[str, QaReport]:
    weak = smoke_episode("weak", grasp_force_n=6.8, push_duration_s=0.5)
    return {"weak": check_episode(weak), "clean": check_episode(smoke_episode("clean"))}


def test_a_bottle_sliding_down_in_the_fingers_fails_the_slip_check(
    slip_reports: dict[str, QaReport],
) -> None:
    # 6.8 N cannot hold the bottle through a 0.5 s push: the simulated lab has it slide
    # ~1.4 cm down in the fingers, still held, while the push along x looks perfect.
    slip = slip_reports["weak"].check("grasp.slip")
    assert slip is not None
    assert slip.verdict == "fail", slip
    assert slip.value > 1.0
    assert "down" in slip.detail, slip.detail


def test_a_clean_smoke_episode_passes_the_slip_check(slip_reports: dict[str, QaReport]) -> None:
    report = slip_reports["clean"]
    slip = report.check("grasp.slip")
    assert slip is not None and slip.verdict == "pass", slip
    assert slip.value < 0.5
    assert report.verdict == "pass", report.short()
