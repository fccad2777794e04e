"""The 3D scene of the Rerun view (issue 14): a simulated episode recorded with --live and
saved by ``view``, read back with Rerun's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from visclab.episode_log import EpisodeReader
from visclab.view import blueprint as vd
from visclab.view import scene as sv


def _column(path: Path, entity: str, name: str) -> list:
    values: list = []
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == entity and name in batch.schema.names:
            values.extend(batch.column(name).to_pylist())
    return values


def test_saved_view_shows_the_arm_at_the_logged_tcp_the_camera_and_the_bottle(
    live_and_saved, blueprint_views
) -> None:
    _, saved, log = live_and_saved
    reader = EpisodeReader(log)
    state = reader.robot_state()
    assert ("3D", vd.SCENE_3D) in blueprint_views(saved)
    tcp = np.array(_column(saved, sv.link_entity("panda_hand_tcp"), "Transform3D:translation"))
    assert tcp.shape == (len(state), 1, 3)
    assert np.max(np.linalg.norm(tcp[:, 0] - state.ee_position_m, axis=1)) < 1e-3
    assert _column(saved, sv.link_entity("panda_hand") + "/geometry/boxes", "Boxes3D:half_sizes")
    pinhole = _column(saved, sv.CAMERA_3D, "Pinhole:image_from_camera")
    assert len(pinhole) == 1
    calibration = reader.calibration()
    assert calibration is not None
    # Rerun stores the 3 × 3 column-major
    assert np.allclose(np.reshape(pinhole[0][0], (3, 3)).T, calibration.k)
    camera_at = _column(saved, sv.CAMERA_3D, "Transform3D:translation")
    assert np.allclose(camera_at[0][0], reader.camera_pose().translation_m)  # type: ignore[union-attr]
    scene = _column(saved, sv.SIM_SCENE, "Points3D:positions")
    assert len(scene) == reader.frame_count and len(scene[0]) > 100


def test_live_view_has_the_same_3d_scene(live_and_saved, blueprint_views) -> None:
    live, _, _ = live_and_saved
    assert ("3D", vd.SCENE_3D) in blueprint_views(live)
    for entity in (sv.link_entity("panda_link4"), sv.CAMERA_3D):
        assert _column(live, entity, "Transform3D:translation"), entity
    assert _column(live, sv.CAMERA_3D, "Pinhole:image_from_camera")
    assert _column(live, sv.SIM_SCENE, "Points3D:positions")


def test_raw_log_in_rerun_connects_every_frame_to_the_base(live_and_saved, tmp_path: Path) -> None:
    """Rerun's own MCAP loader: /tf becomes parent/child transforms, the calibration a
    pinhole from ``camera`` to its image plane, the URDF the arm's geometry; every frame
    an entity is in must reach ``panda_link0`` (no "not connected" errors in the view)."""
    import os
    import subprocess

    from visclab.view.viewer import rerun_binary

    _, _, log = live_and_saved
    rrd = tmp_path / "raw.rrd"
    subprocess.run(
        [rerun_binary(), "mcap", "convert", str(log), "-o", str(rrd)],
        check=True,
        capture_output=True,
        env={**os.environ, "RERUN_TELEMETRY_ENABLED": "false"},
        timeout=120,
    )
    parent_of: dict[str, str] = {}
    frames: set[str] = set()
    for chunk in RrdReader(rrd).stream().to_chunks():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        for archetype in ("Transform3D", "Pinhole"):
            if f"{archetype}:child_frame" in names:
                for child, parent in zip(
                    batch.column(f"{archetype}:child_frame").to_pylist(),
                    batch.column(f"{archetype}:parent_frame").to_pylist(),
                    strict=True,
                ):
                    parent_of[child[0]] = parent[0]
        if "CoordinateFrame:frame" in names:
            frames.update(v[0] for v in batch.column("CoordinateFrame:frame").to_pylist() if v)
    assert {"camera", "panda_hand_tcp", "panda_rightfinger"} <= set(parent_of)
    assert {"camera_image_plane", "panda_hand", "panda_link0"} <= frames  # image, URDF, base
    for frame in frames | set(parent_of):
        hops = 0
        while frame != "panda_link0":
            assert frame in parent_of, f"{frame} is not connected to panda_link0"
            frame, hops = parent_of[frame], hops + 1
            assert hops < 20
