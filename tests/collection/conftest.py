"""Fixtures of the collection tests: protocols, a video file, the real frankapy over the
ROS 1 stand-in and the simulated Control PC (``tests/ros1/``)."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from visclab.collection import Protocol, parse_protocol

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
SMOKE = REPO / "protocols" / "smoke.yaml"
ROS1_DIR = HERE.parent / "ros1"
SMALL = (160, 120)


def smoke_variant(**changes: object) -> Protocol:
    """The smoke protocol with top-level or ``section.key`` changes."""
    data = yaml.safe_load(SMOKE.read_text())
    for key, value in changes.items():
        section, _, field = key.partition("__")
        if field:
            data[section][field] = value
        else:
            data[section] = value
    return parse_protocol(yaml.safe_dump(data, sort_keys=False), "smoke-variant")


def write_video(path: Path, frames: int, size: tuple[int, int] = SMALL, fps: float = 30.0) -> Path:
    """An MJPG .avi whose frames show their own index (a stand-in for a live camera)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert writer.isOpened()
    width, height = size
    ramp = np.linspace(0, 255, width, dtype=np.uint8)
    for index in range(frames):
        image = np.empty((height, width, 3), np.uint8)
        image[:] = ramp[None, :, None]
        cv2.putText(
            image, str(index), (5, height // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 255), 2
        )
        writer.write(image)
    writer.release()
    return path


def _ros1_env():
    if str(ROS1_DIR) not in sys.path:
        sys.path.insert(0, str(ROS1_DIR))
    import env

    return env


@pytest.fixture
def control_pc(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch):
    """The real ``frankapy`` from ``../shared/vendor`` over the ROS 1 stand-in, with a
    master up and a simulated Control PC started for robot 1 (``Scene`` from the test's
    ``scene`` marker keyword arguments); everything is torn down afterwards."""
    env = _ros1_env()
    reason = env.missing()
    if reason is not None:
        pytest.skip(reason)
    env.activate()
    import rospy
    from control_pc import LOADED_STALE_STATE_S, ControlPC, Scene

    rospy._standin_reset()
    rospy.MASTER.running = True
    from visclab.collection import frankapy_backend

    # The simulated Control PC is Python threads: on a loaded two-core machine its robot
    # time can stall longer than franka_interface's ever does. The staleness test sets
    # the real threshold back.
    monkeypatch.setattr(frankapy_backend, "STALE_STATE_S", LOADED_STALE_STATE_S)
    marker = request.node.get_closest_marker("scene")
    pc = ControlPC(scene=Scene(**(marker.kwargs if marker else {}))).start()
    yield pc
    pc.shutdown()
    rospy._standin_reset()


@pytest.fixture
def make_protocol():
    """``make_protocol(**changes)`` → the smoke protocol with changes (see smoke_variant)."""
    return smoke_variant


@pytest.fixture
def make_video():
    """``make_video(path, frames, size=(160, 120), fps=30)`` → an MJPG video file."""
    return write_video
