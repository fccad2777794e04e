"""The simulated lab in 3D: the camera's pose, and points of the bottle and fluid surface.

The sim's camera is an orthographic side view of the x–z plane; the log gives it the
equivalent pinhole (``Camera.intrinsics``: focal = pixels per metre × 1 m), so its pose
is that pinhole's: 1 m in front of the bottle's plane (at base y = −1 m), looking along
+y, image right = base +x, image down = base −z. Its optical frame (x right, y down,
z forward) is the base frame turned −90° about x.

The bottle (a cylinder along base x, tilted by its placement angle in the x–z plane) is
drawn as rings of points and the fluid as its free surface across the bottle's width.
"""

from __future__ import annotations

import math

import numpy as np

from visclab.sim.config import BOTTLE_INNER_RADIUS_M, BOTTLE_OUTER_DIAMETER_M, BOTTLE_OUTER_LENGTH_M

CAMERA_DISTANCE_M = 1.0
CAMERA_ORIENTATION_XYZW = (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
BOTTLE_RGBA = (150, 190, 230, 160)
RING_COUNT = 13
POINTS_PER_RING = 20
SURFACE_ACROSS = 7


def camera_pose(
    center_x_m: float, center_z_m: float, distance_m: float = CAMERA_DISTANCE_M
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """The camera's optical frame in the base frame: (position m, quaternion x y z w);
    ``distance_m`` in front of the bottle's plane (a further simulated camera's)."""
    position = (float(center_x_m), -float(distance_m), float(center_z_m))
    return position, CAMERA_ORIENTATION_XYZW


def _ring_offsets() -> np.ndarray:
    angles = np.linspace(0.0, 2 * math.pi, POINTS_PER_RING, endpoint=False)
    radius = BOTTLE_OUTER_DIAMETER_M / 2
    along = np.linspace(-BOTTLE_OUTER_LENGTH_M / 2, BOTTLE_OUTER_LENGTH_M / 2, RING_COUNT)
    a, t = np.meshgrid(along, angles, indexing="ij")
    # bottle-local: u along the axis, v across (base y), w up
    return np.stack([a.ravel(), radius * np.cos(t).ravel(), radius * np.sin(t).ravel()], axis=1)


_RING_OFFSETS = _ring_offsets()


def scene_points(
    bottle_xz_m: tuple[float, float],
    angle_rad: float,
    surface_x_m: np.ndarray,
    surface_height_m: np.ndarray,
    fluid_bgr: tuple[int, int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) m in the base frame and colours (N, 4) RGBA: the bottle's outline,
    then the free surface (``surface_height_m`` above the bottle's inner bottom at the
    base-frame ``surface_x_m``)."""
    cos_a, sin_a = math.cos(angle_rad), math.sin(angle_rad)
    bx, bz = bottle_xz_m
    u, v, w = _RING_OFFSETS.T
    bottle = np.stack([bx + u * cos_a - w * sin_a, v, bz + u * sin_a + w * cos_a], axis=1)
    heights = np.clip(np.asarray(surface_height_m, dtype=float), 0.0, 2 * BOTTLE_INNER_RADIUS_M)
    xs = np.asarray(surface_x_m, dtype=float)
    level = heights - BOTTLE_INNER_RADIUS_M  # relative to the axis
    half_width = np.sqrt(np.maximum(BOTTLE_INNER_RADIUS_M**2 - level**2, 0.0))
    across = np.linspace(-1.0, 1.0, SURFACE_ACROSS)
    y = (half_width[:, None] * across[None, :]).ravel()
    x = np.repeat(xs, SURFACE_ACROSS)
    local_u = (x - bx) / cos_a if abs(cos_a) > 1e-9 else x - bx
    z = bz + local_u * sin_a + np.repeat(level, SURFACE_ACROSS) * cos_a
    surface = np.stack([x, y, z], axis=1)
    b, g, r = fluid_bgr
    colors = np.vstack(
        [
            np.tile(np.array(BOTTLE_RGBA, dtype=np.uint8), (len(bottle), 1)),
            np.tile(np.array((r, g, b, 255), dtype=np.uint8), (len(surface), 1)),
        ]
    )
    return np.vstack([bottle, surface]), colors
