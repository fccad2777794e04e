"""``visclab view`` of several episodes: one .rrd with every episode and the session
overview (issue 43 item 2), read back with Rerun's own reader."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from visclab.view import session as session_view
from visclab.view.recordings import rrd_row_counts

QUIET = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}


def _episodes(synth, folder: Path, n: int = 3) -> list:
    folder.mkdir(parents=True)
    written = []
    for k in range(n):
        meta = synth.metadata(episode_id=f"s1/ep-{k}")
        meta.sample = "water" if k < 2 else "glycerol_50wt"
        meta.viscosity_cp = 1.0 if k < 2 else 6.0
        meta.repetition = k
        written.append(
            synth.write_episode(folder / f"ep-{k}.mcap", n_frames=20 + k, n_states=70, meta=meta)
        )
    return written


def test_a_session_saves_as_one_rrd_with_every_episode_and_the_overview(
    synth, run_cli, tmp_path: Path
) -> None:
    _episodes(synth, tmp_path / "s1" / "episodes")
    out = tmp_path / "session.rrd"
    result = run_cli("view", tmp_path / "s1", "--save", out, env=QUIET)
    assert result.returncode == 0, result.stderr
    assert "3 episode recordings and the overview sess-test/overview" in result.stdout
    reader = RrdReader(out)
    recordings = {(r.application_id, r.recording_id) for r in reader.recordings()}
    assert recordings == {
        ("visclab", "s1/ep-0"),
        ("visclab", "s1/ep-1"),
        ("visclab", "s1/ep-2"),
        ("visclab-session", "sess-test/overview"),
    }
    assert {b.application_id for b in reader.blueprints()} == {"visclab", "visclab-session"}
    for k in range(3):
        counts = rrd_row_counts(out, f"s1/ep-{k}")
        assert counts[("/camera/color", "EncodedImage:blob")] == 20 + k
        assert counts[("/robot/joint_states/position", "Scalars:scalars")] == 70
    overview = rrd_row_counts(out, "sess-test/overview")
    assert overview[(session_view.TABLE, "TextDocument:text")] == 1
    assert not list(tmp_path.glob(".session.rrd*")) and not list(tmp_path.glob("*.partial"))


def _overview() -> session_view.SessionOverview:
    rows = [
        session_view.EpisodeRow("s/w_000", "water", 0, "recorded", "pass", viscosity_cp=1.0),
        session_view.EpisodeRow(
            "s/w_001",
            "water",
            1,
            "recorded",
            "warn (outlier.sloshing)",
            outlier=True,
            outlier_detail="decay_ratio 3 (other repetitions 1–1.2)",
            duration_s=9.1,
            dropped_frames=0,
            viscosity_cp=1.0,
        ),
        session_view.EpisodeRow(
            "s/g_000", "glycerol_90wt", 0, "recorded", "fail (grasp.slip)", viscosity_cp=234.6
        ),
        session_view.EpisodeRow("s/g_001", "glycerol_90wt", 1, "failed", note="grasp slipped"),
    ]
    t = np.linspace(0, 5, 50)
    curves = {r.episode_id: (t, np.sin(t + k)) for k, r in enumerate(rows[:3])}
    return session_view.SessionOverview("s/overview", "session s", rows, curves)


def test_the_table_names_status_qa_outliers_duration_and_drops() -> None:
    text = session_view.table_markdown(_overview())
    lines = text.splitlines()
    assert "1 failed, 3 recorded" in lines[0] and "1 outlier(s)" in lines[0]
    assert lines[2] == "| sample | rep | status | QA | outlier | duration | dropped | episode |"
    outlier = next(line for line in lines if "s/w_001" in line)
    assert "**OUTLIER** decay_ratio 3" in outlier and "9.1 s" in outlier and "| 0 |" in outlier
    assert "**fail (grasp.slip)**" in text
    assert "s/g_001 (grasp slipped)" in text


def test_the_plot_colours_by_sample_and_marks_the_outliers(tmp_path: Path) -> None:
    overview = _overview()
    colors = overview.colors()
    assert colors["water"] != colors["glycerol_90wt"]
    path = tmp_path / "overview.rrd"
    rec = session_view.new_overview_recording(overview)
    rec.save(path, default_blueprint=session_view.overview_blueprint(overview))
    session_view.log_overview(rec, overview)
    rec.flush()
    rec.disconnect()
    counts = rrd_row_counts(path)
    for episode in ("s_w_000", "s_w_001", "s_g_000"):
        assert counts[(f"/overview/surface/{episode}", "Scalars:scalars")] == 50
    assert counts[("/overview/outliers/s_w_001", "Scalars:scalars")] == 9  # every 6th
    assert ("/overview/outliers/s_w_000", "Scalars:scalars") not in counts
    styles = {}
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        if "SeriesLines:names" in batch.schema.names:
            styles[chunk.entity_path] = (
                batch.column("SeriesLines:names").to_pylist()[0],
                batch.column("SeriesLines:colors").to_pylist()[0],
                batch.column("SeriesLines:widths").to_pylist()[0],
            )
    names, color_w0, width_w0 = styles["/overview/surface/s_w_000"]
    assert names == ["water #0"] and width_w0 == [session_view.NORMAL_WIDTH]
    names, color_w1, width_w1 = styles["/overview/surface/s_w_001"]
    assert names == ["water #1 OUTLIER"] and width_w1 == [session_view.OUTLIER_WIDTH]
    assert color_w0 == color_w1 != styles["/overview/surface/s_g_000"][1]
