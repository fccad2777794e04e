"""Rigid bodies of the simulated lab in pymunk: kinematic hand, dynamic bottle, table.

The pymunk plane is the camera's x–z plane (pymunk y = base z). The fingers pinch the
bottle from the sides (along base y), so the finger friction, not a contact normal in the
plane, carries the bottle: a :class:`pymunk.PivotJoint` between hand and bottle with
``max_bias = 0`` (no positional correction) and ``max_force = μ · 2 · F`` acts as Coulomb
friction — it holds the bottle while the load (weight, inertia, sloshing) is below the
capacity and lets it slide, at the capacity, when it is not. The bottle does not rotate
in the pinch (infinite moment: the two pads resist torque); once it has slid out of the
pads, or the gripper opens, it falls and lands on the table.
"""

from __future__ import annotations

import math

import pymunk

from visclab.sim.config import BOTTLE_OUTER_DIAMETER_M, BOTTLE_OUTER_LENGTH_M, GRAVITY_M_S2

TABLE_BELOW_HOME_M = 0.10
FINGER_PAD_REACH_M = 0.03
"""The slip (in the x–z plane) at which the pads lose the bottle."""


class GraspBodies:
    """The hand, the bottle and the table, and the friction grip between hand and bottle."""

    def __init__(
        self, bottle_mass_kg: float, bottle_position_m: tuple[float, float], table_z_m: float
    ) -> None:
        self.space = pymunk.Space()
        self.space.gravity = (0.0, -GRAVITY_M_S2)
        self.space.iterations = 30
        self.hand = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self.hand.position = bottle_position_m
        self.bottle = pymunk.Body(mass=bottle_mass_kg, moment=math.inf)
        self.bottle.position = bottle_position_m
        shape = pymunk.Poly.create_box(
            self.bottle, (BOTTLE_OUTER_LENGTH_M, BOTTLE_OUTER_DIAMETER_M), radius=0.002
        )
        shape.friction = 0.5
        table = pymunk.Segment(self.space.static_body, (-5.0, table_z_m), (5.0, table_z_m), 0.005)
        table.friction = 0.6
        self.space.add(self.hand, self.bottle, shape, table)
        # Until the first grasp the bottle sits in the lab's holder: a stiff joint with
        # unlimited force, removed when the fingers close.
        self._holder: pymunk.Constraint | None = pymunk.PivotJoint(
            self.space.static_body, self.bottle, bottle_position_m
        )
        self.space.add(self._holder)
        self._grip: pymunk.PivotJoint | None = None
        self.grip_offset_m = (0.0, 0.0)

    @property
    def gripping(self) -> bool:
        return self._grip is not None

    def close_grip(self, capacity_n: float) -> None:
        """Start holding the bottle by friction with capacity ``capacity_n``."""
        if self._grip is None:
            self._grip = pymunk.PivotJoint(self.hand, self.bottle, self.bottle.position)
            self._grip.max_bias = 0.0
            self._grip.error_bias = 1.0  # no positional correction: slip stays
            self.space.add(self._grip)
            hand = self.hand.position
            bottle = self.bottle.position
            self.grip_offset_m = (bottle.x - hand.x, bottle.y - hand.y)
        self._grip.max_force = capacity_n
        if self._holder is not None:
            self.space.remove(self._holder)
            self._holder = None

    def open_grip(self) -> None:
        if self._grip is not None:
            self.space.remove(self._grip)
            self._grip = None

    def slip_m(self) -> tuple[float, float]:
        """Bottle displacement relative to the hand since the grip closed (x, z)."""
        hand = self.hand.position
        bottle = self.bottle.position
        return (
            bottle.x - hand.x - self.grip_offset_m[0],
            bottle.y - hand.y - self.grip_offset_m[1],
        )
