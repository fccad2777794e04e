"""The 3D scene of the Rerun view: the arm from its joints, the camera frustum, and in
simulated episodes the bottle and the fluid surface.

Entities (all under :data:`WORLD`, base frame ``panda_link0``, z up):

* ``/world/arm/<link>``: the link's pose (``Transform3D`` columns, one row per state
  sample) and, below it, ``geometry`` (static cylinders and boxes of
  :data:`visclab.robot_model.geometry.VISUALS`);
* ``/world/camera``: its pose and a ``Pinhole`` (the frustum; image plane 0.25 m away);
* ``/world/sim/scene``: the bottle and fluid-surface points of each frame.

Both the saved view (:mod:`visclab.view.recordings`) and the live view log through
here, like the rest of :mod:`visclab.view.blueprint`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from visclab.robot_model.geometry import VISUALS
from visclab.robot_model.kinematics import joint_transforms, matrix_to_quaternion, pose_matrix
from visclab.robot_model.panda import BASE_LINK
from visclab.view import blueprint as vd

WORLD = "/world"
ARM = "/world/arm"
CAMERA_3D = "/world/camera"
SIM_SCENE = "/world/sim/scene"
IMAGE_PLANE_M = 0.25
POINT_RADIUS_M = 0.002

LINKS = (BASE_LINK, *(child for _, child, _, _ in joint_transforms((0.0,) * 7, (0.0, 0.0))))


def link_entity(link: str) -> str:
    return f"{ARM}/{link}"


def log_robot_model(rec: Any) -> None:
    """The world's axes and every link's static geometry (once per recording)."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for link in LINKS:
        cylinders = [v for v in VISUALS if v.link == link and v.shape == "cylinder"]
        boxes = [v for v in VISUALS if v.link == link and v.shape == "box"]
        if cylinders:
            rec.log(
                f"{link_entity(link)}/geometry/cylinders",
                rr.Cylinders3D(
                    lengths=[v.size_m[1] for v in cylinders],
                    radii=[v.size_m[0] for v in cylinders],
                    centers=[v.center_m for v in cylinders],
                    quaternions=[v.quaternion_xyzw for v in cylinders],
                    colors=[v.color_rgb for v in cylinders],
                    fill_mode="Solid",
                ),
                static=True,
            )
        if boxes:
            rec.log(
                f"{link_entity(link)}/geometry/boxes",
                rr.Boxes3D(
                    sizes=[v.size_m for v in boxes],
                    centers=[v.center_m for v in boxes],
                    quaternions=[v.quaternion_xyzw for v in boxes],
                    colors=[v.color_rgb for v in boxes],
                    fill_mode="Solid",
                ),
                static=True,
            )


def link_pose_columns(
    joint_positions_rad: np.ndarray, finger_positions_m: np.ndarray
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every link's pose in the base frame per sample: link -> (N × 3 m, N × 4 xyzw)."""
    n = len(joint_positions_rad)
    translations = {link: np.zeros((n, 3)) for link in LINKS}
    quaternions = {link: np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) for link in LINKS}
    for i in range(n):
        poses = {BASE_LINK: np.eye(4)}
        for parent, child, t, r in joint_transforms(joint_positions_rad[i], finger_positions_m[i]):
            pose = poses[child] = poses[parent] @ pose_matrix(t, r)
            translations[child][i] = pose[:3, 3]
            quaternions[child][i] = matrix_to_quaternion(pose[:3, :3])
    return {link: (translations[link], quaternions[link]) for link in LINKS}


def log_arm(
    rec: Any,
    times_ns: np.ndarray,
    joint_positions_rad: np.ndarray,
    finger_positions_m: np.ndarray,
    start_ns: int,
) -> None:
    """The links' poses over time, as columns on both timelines."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    if not len(times_ns):
        return
    finite = np.all(np.isfinite(joint_positions_rad), axis=1) & np.all(
        np.isfinite(finger_positions_m), axis=1
    )
    times = np.asarray(times_ns, dtype=np.int64)[finite]
    if not times.size:
        return
    columns = link_pose_columns(
        np.asarray(joint_positions_rad)[finite], np.asarray(finger_positions_m)[finite]
    )
    index = vd.time_columns(times, start_ns)
    for link, (translation, quaternion) in columns.items():
        rec.send_columns(
            link_entity(link),
            indexes=index,
            columns=rr.Transform3D.columns(translation=translation, quaternion=quaternion),
        )


def log_camera(
    rec: Any,
    position_m: Sequence[float],
    orientation_xyzw: Sequence[float],
    k: np.ndarray | None,
    resolution: tuple[int, int] | None,
    entity: str = CAMERA_3D,
) -> None:
    """The camera's pose and, with its intrinsics, its frustum (static); ``entity``: a
    further camera's (:func:`camera_3d_entity`)."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    rec.log(
        entity,
        rr.Transform3D(translation=list(position_m), quaternion=list(orientation_xyzw)),
        static=True,
    )
    if k is not None and resolution is not None:
        rec.log(
            entity,
            rr.Pinhole(
                image_from_camera=np.asarray(k, dtype=float),
                resolution=list(resolution),
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=IMAGE_PLANE_M,
            ),
            static=True,
        )


def camera_3d_entity(name: str | None = None) -> str:
    """The 3D entity of a camera: :data:`CAMERA_3D` for the primary (None), else
    ``/world/camera_<name>`` (its ``/tf`` frame)."""
    return CAMERA_3D if name is None else f"/world/camera_{name}"


def log_scene_points(
    rec: Any, time_ns: int, points_m: np.ndarray, colors_rgba: np.ndarray, start_ns: int
) -> None:
    """One frame's bottle and fluid-surface points."""
    # Lazy: rerun loads only where something is drawn (not to record).
    import rerun as rr

    vd.set_time(rec, time_ns, start_ns)
    rec.log(SIM_SCENE, rr.Points3D(points_m, colors=colors_rgba, radii=POINT_RADIUS_M))
