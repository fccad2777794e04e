"""Synthetic Panda joint state for the 2-D simulated lab.

The sim moves the hand in Cartesian space; the log needs 7 joint angles, velocities and
efforts. They are **synthetic but plausible**: a fixed home configuration (hand pointing
down at the TCP home (0.31, 0, 0.20) m) plus a constant linear map of the TCP
displacement (a frozen pseudo-inverse of the Jacobian near home), and efforts from the
external wrench through a frozen Jacobian transpose. They move smoothly and in the right
joints when the hand pushes along x, but they are not the output of a Panda IK solver.
"""

from __future__ import annotations

import numpy as np

HOME_JOINTS_RAD = np.array([0.0, 0.28, 0.0, -2.45, 0.0, 2.73, 0.785])
"""A Panda configuration with the hand pointing down low over the table (synthetic)."""

# d q / d p (rad per m of TCP motion along base x, y, z), frozen near home.
JOINTS_PER_M = np.array(
    [
        [0.0, 3.2, 0.0],
        [1.35, 0.0, -0.9],
        [0.0, 0.4, 0.0],
        [2.1, 0.0, 1.8],
        [0.0, -0.3, 0.0],
        [0.75, 0.0, -2.7],
        [0.0, -3.2, 0.0],
    ]
)

# τ = Jᵀ F: N·m per N of external force along base x, y, z at the TCP, frozen near home.
JACOBIAN_TRANSPOSE_M = np.array(
    [
        [0.0, 0.31, 0.0],
        [0.52, 0.0, -0.31],
        [0.0, 0.05, 0.0],
        [-0.37, 0.0, 0.22],
        [0.0, 0.09, 0.0],
        [0.11, 0.0, -0.09],
        [0.0, 0.0, 0.0],
    ]
)

HAND_DOWN_XYZW = (1.0, 0.0, 0.0, 0.0)
"""TCP orientation: rotated π about base x, so the hand's z axis points down."""


def joint_positions_rad(displacement_m: np.ndarray) -> np.ndarray:
    return HOME_JOINTS_RAD + JOINTS_PER_M @ displacement_m


def joint_velocities_rad_s(velocity_m_s: np.ndarray) -> np.ndarray:
    return JOINTS_PER_M @ velocity_m_s


def joint_efforts_nm(force_n: np.ndarray) -> np.ndarray:
    return JACOBIAN_TRANSPOSE_M @ force_n
