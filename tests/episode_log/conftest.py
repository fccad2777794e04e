"""Synthetic episodes for the logging tests: real JPEGs, real MCAP files, no robot."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from visclab.episode_log.writer import EpisodeWriter
from visclab.formats.log_schema import (
    CameraFrame,
    EpisodeEvent,
    EpisodeMetadata,
    RobotStateSample,
)

T0_NS = 1_765_000_000_000_000_000
FRAME_PERIOD_NS = 33_333_333  # 30 fps
STATE_PERIOD_NS = 10_000_000  # 100 Hz
WIDTH, HEIGHT = 64, 48
PROTOCOL_YAML = "name: test-protocol\npush:\n  displacement_m: 0.3\n"


def metadata(episode_id: str = "ep-0001", **extra: str) -> EpisodeMetadata:
    return EpisodeMetadata(
        episode_id=episode_id,
        session_id="sess-test",
        sample="glycerol_50wt",
        repetition=2,
        fluid_class="glycerol",
        viscosity_cp=6.05,
        viscosity_provenance="Cheng 2008, 50 wt %, 20 °C",
        density_kg_m3=1126.0,
        concentration_percent=50.0,
        concentration_basis="wt",
        temperature_c=20.0,
        protocol_name="test-protocol",
        protocol_sha256="ab" * 32,
        robot_backend="fake",
        camera_backend="fake",
        software_version="0.1.0",
        extra=dict(extra),
    )


def jpeg(i: int) -> bytes:
    """A small, distinct JPEG per frame (a moving bar on a gradient)."""
    image = np.tile(np.linspace(0, 255, WIDTH, dtype=np.uint8)[None, :, None], (HEIGHT, 1, 3))
    x = (i * 3) % WIDTH
    image[:, x : x + 4] = (30, 200, (i * 7) % 256)
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return data.tobytes()


def state(i: int, time_ns: int) -> RobotStateSample:
    """A sample whose every field depends on ``i`` (so mix-ups are visible)."""
    a = i * 1e-3
    return RobotStateSample(
        time_ns=time_ns,
        joint_positions_rad=tuple(a + k * 0.1 for k in range(7)),
        joint_velocities_rad_s=tuple(-a + k * 0.01 for k in range(7)),
        joint_efforts_nm=tuple(a * k for k in range(7)),
        finger_positions_m=(0.02 + a * 1e-3, 0.02 - a * 1e-3),
        ee_position_m=(0.4 + a * 0.3, 0.0, 0.2),
        ee_orientation_xyzw=(1.0, 0.0, 0.0, 0.0),
        ee_force_n=(1.0 + a, -2.0, 60.0 - a),
        ee_torque_nm=(0.1, 0.2 + a, 0.3),
        gripper_width_m=0.05 - a * 1e-3,
        grasp_force_n=60.0 if i >= 10 else 0.0,
        grasped=i >= 10,
    )


@dataclass
class Written:
    path: Path
    frames: list[CameraFrame]
    states: list[RobotStateSample]
    events: list[EpisodeEvent]


def write_episode(
    path: Path,
    *,
    n_frames: int = 300,
    n_states: int = 1000,
    frame_indices: Sequence[int] | None = None,
    frame_times_ns: Sequence[int] | None = None,
    meta: EpisodeMetadata | None = None,
    with_surface: bool = False,
) -> Written:
    """Write an episode with frames and state interleaved in time order, like a recorder."""
    indices = list(frame_indices) if frame_indices is not None else list(range(n_frames))
    times = (
        list(frame_times_ns)
        if frame_times_ns is not None
        else [T0_NS + k * FRAME_PERIOD_NS for k in indices]
    )
    frames = [
        CameraFrame(jpeg(k), t, k, WIDTH, HEIGHT) for k, t in zip(indices, times, strict=True)
    ]
    states = [state(i, T0_NS + i * STATE_PERIOD_NS) for i in range(n_states)]
    end_ns = max(times[-1] if times else T0_NS, states[-1].time_ns if states else T0_NS)
    events = [
        EpisodeEvent(T0_NS, "record_start"),
        EpisodeEvent(T0_NS + 100 * STATE_PERIOD_NS, "grasp_closed", "force 60 N"),
        EpisodeEvent(T0_NS + 200 * STATE_PERIOD_NS, "push_start"),
        EpisodeEvent(T0_NS + 500 * STATE_PERIOD_NS, "push_end", "displacement 0.300 m"),
        EpisodeEvent(end_ns, "record_end"),
    ]
    items: list[tuple[int, int, object]] = [(f.capture_time_ns, 1, f) for f in frames]
    items += [(s.time_ns, 0, s) for s in states]
    items += [(e.time_ns, 2, e) for e in events]
    items.sort(key=lambda item: (item[0], item[1]))
    with EpisodeWriter(path, meta or metadata(), protocol_yaml=PROTOCOL_YAML) as writer:
        writer.write_calibration(
            T0_NS, WIDTH, HEIGHT, np.array([[50, 0, 32], [0, 50, 24], [0, 0, 1.0]])
        )
        for _, _, item in items:
            if isinstance(item, CameraFrame):
                writer.write_frame(item)
                if with_surface:
                    x = np.linspace(-0.025, 0.025, 8)
                    writer.write_fluid_surface(
                        item.capture_time_ns,
                        item.frame_index,
                        x,
                        0.1 + 0.001 * np.sin(x + item.frame_index),
                    )
            elif isinstance(item, RobotStateSample):
                writer.write_state(item)
            else:
                writer.write_event(item)  # type: ignore[arg-type]
    return Written(path, frames, states, events)


@pytest.fixture(scope="session")
def episode(tmp_path_factory: pytest.TempPathFactory) -> Written:
    """One standard episode (300 frames, 1000 state samples, 5 events), written once."""
    folder = tmp_path_factory.mktemp("episode")
    return write_episode(folder / "ep-0001.mcap", with_surface=True)


@pytest.fixture
def run_cli() -> Callable[..., subprocess.CompletedProcess[str]]:
    """Run the real ``visclab`` entry point in a subprocess (exit codes, stderr as a user sees)."""

    def run(
        *args: str | Path, env: dict[str, str] | None = None
    ) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-c", "from visclab.cli import main; main()", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=120,
            env=env,
        )

    return run


def _edited_log_module():
    spec = importlib.util.spec_from_file_location(
        "edited_log", Path(__file__).with_name("edited_log.py")
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Synth:
    """The helpers above, handed to tests as a fixture (test modules cannot import conftest
    under ``--import-mode=importlib``)."""

    write_episode = staticmethod(write_episode)
    metadata = staticmethod(metadata)
    state = staticmethod(state)
    jpeg = staticmethod(jpeg)
    edit_metadata = staticmethod(_edited_log_module().edit_episode_metadata)
    rewrite_messages = staticmethod(_edited_log_module().rewrite_messages)
    t0_ns = T0_NS
    frame_period_ns = FRAME_PERIOD_NS
    state_period_ns = STATE_PERIOD_NS
    protocol_yaml = PROTOCOL_YAML
    width, height = WIDTH, HEIGHT


@pytest.fixture(scope="session")
def synth() -> Synth:
    return Synth()


def _blueprint_views(path: Path) -> set[tuple[str, str]]:
    """(view class, origin) of every view in the last blueprint stored in the .rrd ``path``."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    blueprints = reader.blueprints()
    assert blueprints, f"{path} holds no blueprint"
    views = set()
    for chunk in reader.stream(store=blueprints[-1]).to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "ViewBlueprint:class_identifier" in names and "ViewBlueprint:space_origin" in names:
            for kind, origin in zip(
                batch.column("ViewBlueprint:class_identifier").to_pylist(),
                batch.column("ViewBlueprint:space_origin").to_pylist(),
                strict=True,
            ):
                views.add((kind[0], origin[0]))
    return views


@pytest.fixture
def blueprint_views() -> Callable[[Path], set[tuple[str, str]]]:
    """The views of an .rrd file's last blueprint (what a viewer lays out)."""
    return _blueprint_views


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by init) counts as gone
    with open(f"/proc/{pid}/stat") as stat:
        return stat.read().split(")")[-1].split()[0] != "Z"


@pytest.fixture
def process_alive() -> Callable[[int], bool]:
    """Whether a process id is a live process (Linux /proc; a zombie is not)."""
    return _process_alive


@pytest.fixture(scope="session")
def live_and_saved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """One simulated episode recorded with ``--live`` (to .rrd), then saved by ``view``."""
    from visclab.collection import SessionOptions, record_session
    from visclab.view.recordings import save_recordings

    root = tmp_path_factory.mktemp("views")
    result = record_session(
        Path(__file__).resolve().parents[2] / "protocols" / "smoke.yaml",
        SessionOptions(
            out=root / "sessions",
            fast=True,
            yes=True,
            resolution=(160, 120),
            only=["water"],
            repetitions=1,
            live=root / "live",
            session_id="s1",
        ),
    )
    assert result.complete
    live = root / "live" / "s1_water_000.rrd"
    saved = save_recordings(result.episodes, root / "saved.rrd")[0].path
    return live, saved, result.episodes[0]
