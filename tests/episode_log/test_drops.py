"""Dropped frames: index gaps and time gaps, each missing frame counted once."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from visclab.episode_log import inspect_log
from visclab.episode_log.summary import frame_gaps


def test_info_json_reports_the_exact_number_of_dropped_frames(
    tmp_path: Path, synth, run_cli
) -> None:
    # 120 frames captured at 30 fps; frames 50-54 (5) and 90-91 (2) never reached the log.
    indices = [k for k in range(120) if not (50 <= k <= 54 or 90 <= k <= 91)]
    path = synth.write_episode(tmp_path / "gap.mcap", frame_indices=indices, n_states=400).path
    result = run_cli("info", "--json", path)
    assert result.returncode == 0, result.stderr
    (summary,) = json.loads(result.stdout)
    assert summary["dropped_frames"] == 7
    assert summary["frames"] == 113
    assert [(g["after_index"], g["missing"]) for g in summary["frame_gaps"]] == [(49, 5), (89, 2)]
    assert abs(summary["largest_frame_gap_s"] - 6 / 30) < 1e-6
    assert {
        "path",
        "episode_id",
        "sample",
        "fps",
        "duration_s",
        "truncated",
        "events",
        "labels",
    } <= set(summary)
    assert summary["labels"]["viscosity_cp"] == 6.05
    assert [e["name"] for e in summary["events"]][:2] == ["record_start", "grasp_closed"]


def test_a_time_gap_without_an_index_gap_counts_too(tmp_path: Path, synth) -> None:
    # A camera that renumbers after a stall: indices contiguous, but 4 periods pass.
    period = synth.frame_period_ns
    times = [synth.t0_ns + k * period for k in range(60)]
    times = times[:30] + [t + 3 * period for t in times[30:]]
    path = synth.write_episode(
        tmp_path / "stall.mcap", frame_indices=range(60), frame_times_ns=times, n_states=300
    ).path
    summary = inspect_log(path)
    assert summary.dropped_frames == 3
    assert summary.fps < 30


def test_index_and_time_gap_of_the_same_drop_count_once() -> None:
    period = 33_333_333
    indices = np.array([0, 1, 2, 6, 7])
    times = indices * period  # the time gap (4 periods) and the index gap agree: 3 missing
    (gap,) = frame_gaps(indices, times)
    assert gap.missing == 3 and (gap.after_index, gap.before_index) == (2, 6)
    assert frame_gaps(np.arange(10), np.arange(10) * period) == []
    # capture jitter (here up to 14 ms between neighbours) is not a drop
    jittered = np.arange(10) * period + np.array([0, 7, -7, 6, 0, -6, 5, 0, 7, 0]) * 1_000_000
    assert frame_gaps(np.arange(10), jittered) == []


def test_nominal_fps_from_metadata_is_used(tmp_path: Path, synth) -> None:
    # Frames every 2 periods of a 30 fps camera: with the nominal rate known, every
    # other frame is missing; without it the median interval would hide that.
    times = [synth.t0_ns + 2 * k * synth.frame_period_ns for k in range(40)]
    meta = synth.metadata()
    meta.camera_fps = 30.0
    path = synth.write_episode(
        tmp_path / "half.mcap",
        frame_indices=range(40),
        frame_times_ns=times,
        meta=meta,
        n_states=300,
    ).path
    assert inspect_log(path).dropped_frames == 39
