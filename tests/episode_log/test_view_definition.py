"""One view for live and saved episodes: real recordings (.rrd) read back with Rerun."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from visclab.episode_log import EpisodeReader
from visclab.view import blueprint as vd


def _components(path: Path) -> dict[str, set[str]]:
    """Entity -> component columns of the recording (not the blueprint) in ``path``."""
    found: dict[str, set[str]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        names = {n for n in chunk.to_record_batch().schema.names if ":" in n}
        found.setdefault(chunk.entity_path, set()).update(names)
    return found


def _column(path: Path, entity: str, name: str) -> list:
    values: list = []
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and name in batch.schema.names:
            values.extend(batch.column(name).to_pylist())
    return values


def _timeline(path: Path, entity: str, timeline: str) -> np.ndarray:
    values: list[int] = []
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and timeline in batch.schema.names:
            values.extend(batch.column(timeline).cast(pa.int64()).to_pylist())
    return np.sort(np.asarray(values, dtype=np.int64))


def test_live_and_saved_share_entities_components_and_blueprint(
    live_and_saved, blueprint_views
) -> None:
    live, saved, _ = live_and_saved
    live_components, saved_components = _components(live), _components(saved)
    shown = {
        vd.CAMERA,
        vd.EVENTS,
        vd.LABELS,
        vd.JOINT_POSITIONS,
        vd.EE_POSITION,
        vd.WRENCH_FORCE,
        vd.WRENCH_TORQUE,
        vd.GRIPPER_WIDTH,
        vd.GRIPPER_FORCE,
        vd.PHASE,
        vd.SURFACE,
    }
    assert shown <= set(live_components)
    # the same entities (the simulated lab's true surface included); each live component
    # is in the saved view too
    assert set(saved_components) == set(live_components)
    for entity in live_components:
        assert live_components[entity] <= saved_components[entity], entity
    assert blueprint_views(live) == blueprint_views(saved)
    assert ("TimeSeries", vd.PHASE) in blueprint_views(saved)
    for path in (live, saved):
        assert [r.recording_id for r in RrdReader(path).recordings()] == ["s1/water_000"]
        assert _column(path, "/__properties", "RecordingInfo:name") == [["s1/water_000"]]


def test_phase_is_a_staircase_on_the_episode_timeline(live_and_saved) -> None:
    live, saved, log = live_and_saved
    reader = EpisodeReader(log)
    events = reader.events()
    start_ns = events[0].time_ns
    phases = [e for e in events if e.name in vd.PHASE_ORDER]
    expected_s = [(e.time_ns - start_ns) * 1e-9 for e in phases]
    for path in (live, saved):
        values = [v[0] for v in _column(path, vd.PHASE, "Scalars:scalars")]
        assert values == [float(vd.PHASE_ORDER[e.name]) for e in phases]
        assert values == sorted(values)  # a staircase going up, one step per marker
        step = rr.components.InterpolationMode.StepAfter.value
        off = rr.components.AggregationPolicy.Off.value
        assert _column(path, vd.PHASE, "SeriesLines:interpolation_mode") == [[step]]
        assert _column(path, vd.PHASE, "SeriesLines:aggregation_policy") == [[off]]
        times_s = _timeline(path, vd.PHASE, vd.EPISODE_TIMELINE) * 1e-9
        np.testing.assert_allclose(times_s, expected_s, atol=1e-9)
        # the recording starts when the episode was recorded, not when it was converted
        assert _column(path, "/__properties", "RecordingInfo:start_time")[-1] == [start_ns]


def test_saved_view_has_both_timelines_from_record_start(live_and_saved) -> None:
    _, saved, log = live_and_saved
    reader = EpisodeReader(log)
    start_ns = reader.events()[0].time_ns
    frames = reader.frame_times_ns()
    np.testing.assert_array_equal(_timeline(saved, vd.CAMERA, vd.WALL_TIMELINE), frames)
    np.testing.assert_array_equal(
        _timeline(saved, vd.CAMERA, vd.EPISODE_TIMELINE), frames - start_ns
    )
    state_ns = reader.robot_state().time_ns
    np.testing.assert_array_equal(
        _timeline(saved, vd.WRENCH_FORCE, vd.EPISODE_TIMELINE), state_ns - start_ns
    )


def test_every_plot_gets_a_readable_range() -> None:
    lo, hi = vd.padded_range(0.05, 0.05, 0.02)  # a constant gripper width
    assert hi - lo >= 0.02 and lo < 0.05 < hi
    ranges = vd.plot_ranges(None)
    assert ranges[vd.PHASE][0] < 0 and ranges[vd.PHASE][1] > len(vd.PHASE_ORDER) - 1
    colors = vd.STATE_SERIES[vd.WRENCH_FORCE].colors
    assert len(set(colors)) == 3  # fx, fy, fz distinct


CHILD = """
import sys, time
from visclab.view.viewer import start_viewer
viewer = start_viewer(web=True)
print(viewer.process.pid, viewer.port, viewer.web_port, flush=True)
time.sleep(600)
"""


@pytest.mark.skipif(sys.platform != "linux", reason="PR_SET_PDEATHSIG is Linux's")
def test_a_viewer_visclab_starts_dies_with_it_even_on_sigkill(process_alive) -> None:
    from visclab.view.viewer import port_open

    env = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}
    parent = subprocess.Popen(
        [sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        pid, port, web_port = (int(v) for v in parent.stdout.readline().split())
        assert process_alive(pid) and port_open(port) and port_open(web_port)
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10
        while process_alive(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not process_alive(pid), "the viewer outlived the process that started it"
    finally:
        parent.kill()


def _wait_closed(ports: list[int], timeout_s: float = 10.0) -> bool:
    from visclab.view.viewer import port_open

    deadline = time.monotonic() + timeout_s
    while any(port_open(p) for p in ports) and time.monotonic() < deadline:
        time.sleep(0.1)
    return not any(port_open(p) for p in ports)


def test_view_web_serves_on_localhost_and_ends_with_the_command(
    live_and_saved, tmp_path: Path
) -> None:
    """``visclab view LOG --web``: URL and ssh line printed, viewer gone after SIGTERM."""
    from urllib.parse import unquote, urlparse

    from visclab.view.viewer import free_port, port_open

    _, _, log = live_and_saved
    port, web_port = free_port(), free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["RERUN_TELEMETRY_ENABLED"] = "false"
    command = [str(Path(sys.executable).parent / "visclab"), "view", str(log), "--web"]
    command += ["--port", str(port), "--web-port", str(web_port)]
    viewer = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env)
    try:
        lines = []
        while not any(line.startswith("sent 1 episode") for line in lines):
            line = viewer.stdout.readline()
            assert line, f"view --web ended early: {lines}"
            lines.append(line)
        url = next(line.split(": ", 1)[1].strip() for line in lines if "web viewer:" in line)
        parsed = urlparse(url)
        assert (parsed.hostname, parsed.port) == ("127.0.0.1", web_port)
        assert unquote(parsed.query) == f"url=rerun+http://127.0.0.1:{port}/proxy"
        assert any(f"ssh -N -L {web_port}:127.0.0.1:{web_port}" in line for line in lines)
        assert port_open(port) and port_open(web_port)
        viewer.send_signal(signal.SIGTERM)
        assert viewer.wait(timeout=15) == 0
        assert _wait_closed([port, web_port]), "the web viewer outlived `visclab view`"
    finally:
        viewer.kill()


def test_live_view_without_display_serves_the_web_viewer(monkeypatch) -> None:
    from visclab.collection.live import LiveView
    from visclab.view.viewer import free_port, port_open

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    port, web_port = free_port(), free_port()
    said: list[str] = []
    live = LiveView(True, warn=said.append, info=said.append, port=port, web_port=web_port)
    live.start()
    try:
        assert port_open(port) and port_open(web_port)
        assert any(f"http://127.0.0.1:{web_port}/?url=" in line for line in said)
        assert any("ssh -N -L" in line for line in said)
    finally:
        live.close()
    assert _wait_closed([port, web_port]), "the live viewer outlived the session"
