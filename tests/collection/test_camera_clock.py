"""A real camera beside the simulated robot: its frames arrive in real time, whatever the
simulation's progress, so their stamps keep the camera's own spacing."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from visclab.collection.clock import VirtualClock, WallClock
from visclab.collection.opencv_camera import OpenCVCamera

PERIOD_NS = 1e9 / 30


def _stalled_virtual_clock() -> VirtualClock:
    """A paced virtual clock whose simulation never gets to step: the lab as a loaded
    machine leaves it, behind real time."""
    return VirtualClock(time.time_ns(), lambda _time_ns: None, paced=True)


def test_a_paced_virtual_clock_stamps_arrivals_in_real_time() -> None:
    clock = _stalled_virtual_clock()
    first_arrival, first_now = clock.arrival_ns(), clock.now_ns()
    time.sleep(0.2)
    assert clock.now_ns() == first_now  # the simulation has not moved
    assert clock.arrival_ns() - first_arrival >= 0.19e9  # real time has
    unpaced = VirtualClock(time.time_ns(), lambda _time_ns: None, paced=False)
    assert unpaced.arrival_ns() == unpaced.now_ns()  # --fast: no real device beside it
    wall = WallClock()
    assert abs(wall.arrival_ns() - wall.now_ns()) < 0.05e9


def test_a_file_camera_on_a_lagging_simulated_clock_keeps_its_frame_spacing(
    tmp_path: Path, make_video
) -> None:
    video = make_video(tmp_path / "v.avi", frames=30)
    camera = OpenCVCamera(str(video), _stalled_virtual_clock(), fps=30, width_px=160, height_px=120)
    frames = []
    started = time.monotonic()
    with camera:
        while not camera.ended and time.monotonic() - started < 10:
            frames += camera.drain()
            time.sleep(0.02)
        frames += camera.drain()
    assert [f.frame_index for f in frames] == list(range(30))
    times = np.array([f.capture_time_ns for f in frames])
    arrival = np.array([f.timing.arrival_time_ns for f in frames])
    device = np.array([f.timing.device_time_ns for f in frames])
    # the file is replayed at its rate: its 30 frames arrive over about a second of real
    # time, though the simulation stood still all along
    assert arrival[-1] - arrival[0] >= 0.8e9
    # so the mapped stamps keep the file's spacing: the device's, shifted only where a
    # frame arrived sooner after its stamp than any before it
    np.testing.assert_allclose(times - device, np.minimum.accumulate(arrival - device), atol=2)
