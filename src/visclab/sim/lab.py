"""The simulated lab: one episode's hand, bottle, fluid and camera on a virtual clock.

:class:`SimLab` never sleeps. ``advance_to(time_ns)`` steps the physics at a fixed
internal step (``SimConfig.physics_dt_s``) up to that time; the caller (the collection
layer's sim backends) reads the robot state at 100 Hz and renders frames at the camera
rate at the times it chooses, paced to real time or not.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from visclab.formats.log_schema import RobotStateSample
from visclab.sim import robot_state as joints
from visclab.sim import scene
from visclab.sim.bodies import FINGER_PAD_REACH_M, TABLE_BELOW_HOME_M, GraspBodies
from visclab.sim.config import (
    BOTTLE_EMPTY_MASS_KG,
    BOTTLE_INNER_LENGTH_M,
    BOTTLE_INNER_RADIUS_M,
    BOTTLE_OUTER_DIAMETER_M,
    GRAVITY_M_S2,
    Nuisances,
    SimConfig,
)
from visclab.sim.errors import SimError
from visclab.sim.render import SETTLED_SPEED_M_S, VIEW_DISTANCE_M, SceneRenderer
from visclab.sim.sloshing import DampingLaw, SloshModel, TankGeometry
from visclab.sim.trajectory import BrakingMove, LinearMove, MeasuredSegment

GRIPPER_MAX_WIDTH_M = 0.08
GRIPPER_MAX_FORCE_N = 70.0
GRIPPER_MAX_SPEED_M_S = 0.2
WRENCH_NOISE_N = 0.03  # a low-pass-filtered external-force estimate


class SimLab:
    """One simulated episode. See docs/architecture.md and docs/sim.md."""

    def __init__(self, config: SimConfig | None = None, *, damping: DampingLaw | None = None):
        self.config = config or SimConfig()
        cfg = self.config
        self.nuisances = Nuisances.draw(cfg)
        volume_m3 = cfg.fill_ml * 1e-6 * self.nuisances.fill_factor
        self.geometry = TankGeometry(BOTTLE_INNER_LENGTH_M, BOTTLE_INNER_RADIUS_M, volume_m3)
        self.slosh = SloshModel(
            self.geometry,
            cfg.kinematic_viscosity_m2_s,
            cfg.density_kg_m3,
            n_modes=cfg.n_modes,
            damping=damping,
        )
        self.fluid_mass_kg = self.slosh.fluid_mass_kg
        self.total_mass_kg = BOTTLE_EMPTY_MASS_KG + self.fluid_mass_kg
        self._home = np.array(cfg.home_position_m, dtype=float)
        self._hand_m = self._home.copy()
        self._hand_velocity_m_s = np.zeros(3)
        self._joints = joints.ArmJoints(self._home)
        bottle_xz = (
            self._home[0] + self.nuisances.placement_dx_m,
            self._home[2] + self.nuisances.placement_dz_m,
        )
        self.bodies = GraspBodies(self.total_mass_kg, bottle_xz, self._home[2] - TABLE_BELOW_HOME_M)
        seed_words = [cfg.seed, cfg.repetition]
        self.renderer = SceneRenderer(
            cfg, self.nuisances, self.geometry.fill_depth_m, seed=hash_seed(seed_words)
        )
        self._rng = np.random.default_rng(np.random.SeedSequence([*seed_words, 5]))
        self._time_ns = cfg.start_time_ns
        self._steps = 0
        self._move: LinearMove | BrakingMove | MeasuredSegment | None = None
        self._width_m = GRIPPER_MAX_WIDTH_M
        self._target_width_m = GRIPPER_MAX_WIDTH_M
        self._gripper_speed_m_s = 0.1
        self._grasp_force_n = 0.0
        self._grasp_commanded = False
        self._grasped = False
        self._lost_grasp = False
        self._bottle_accel = np.zeros(2)
        self._moved_s = -math.inf  # physics time the bottle last moved (never yet)
        self._slosh_force_n = 0.0
        self._cache: tuple[tuple[int, int], np.ndarray, np.ndarray] | None = None
        self._views: dict[str, SceneRenderer] = {}
        self._seed_words = seed_words

    # ---- further cameras -----------------------------------------------------------
    def add_view(self, name: str, view: str, width_px: int, height_px: int) -> None:
        """A further simulated camera ``name``: ``view`` (``side`` or ``wide``,
        :data:`visclab.sim.render.VIEW_DISTANCE_M`) at its own resolution. It sees the
        same lab (lighting, noise level, bottle); its frames carry no faults and no
        ground truth (those are the primary camera's)."""
        if view not in VIEW_DISTANCE_M:
            raise SimError(
                f"unknown simulated camera view {view!r} (views: {', '.join(VIEW_DISTANCE_M)})"
            )
        config = dataclasses.replace(self.config, width_px=width_px, height_px=height_px)
        self._views[name] = SceneRenderer(
            config,
            self.nuisances,
            self.geometry.fill_depth_m,
            seed=hash_seed([*self._seed_words, len(self._views) + 1]),
            view=view,
        )

    @property
    def view_names(self) -> list[str]:
        return list(self._views)

    def render_view(self, name: str, frame_index: int) -> np.ndarray:
        """Camera ``name``'s image at :attr:`time_ns`, (H, W, 3) BGR uint8."""
        renderer = self._views[name]
        bottle = self.bodies.bottle.position
        eta = self.slosh.elevation_m(renderer.surface_x_local_m)
        image, _ = renderer.render(
            self.elapsed_s(),
            frame_index,
            (bottle.x, bottle.y),
            (float(self._hand_m[0]), float(self._hand_m[2])),
            eta,
            still_for_s=self.still_for_s(),
        )
        return image

    def view_intrinsics(self, name: str) -> np.ndarray:
        return self._views[name].camera.intrinsics()

    def view_pose(
        self, name: str
    ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """Camera ``name``'s optical frame in the base frame (position m, quaternion)."""
        camera = self._views[name].camera
        return scene.camera_pose(camera.center_x_m, camera.center_z_m, camera.distance_m)

    # ---- clock ---------------------------------------------------------------------
    @property
    def time_ns(self) -> int:
        return self._time_ns

    @property
    def home_pose_m(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self._home)  # type: ignore[return-value]

    def _physics_time_s(self, steps: int | None = None) -> float:
        return (self._steps if steps is None else steps) * self.config.physics_dt_s

    def elapsed_s(self) -> float:
        """Virtual time since the episode started."""
        return (self._time_ns - self.config.start_time_ns) * 1e-9

    def still_for_s(self) -> float:
        """Seconds since the bottle last moved (its speed above ``SETTLED_SPEED_M_S``)."""
        return self._physics_time_s() - self._moved_s

    def advance_to(self, time_ns: int) -> None:
        """Step the physics at the fixed internal step up to ``time_ns`` (never backwards)."""
        time_ns = int(time_ns)
        if time_ns < self._time_ns:
            raise SimError(
                f"advance_to({time_ns}) is {self._time_ns - time_ns} ns before the sim's "
                "clock: the virtual clock never goes backwards, pass a later time"
            )
        target_s = (time_ns - self.config.start_time_ns) * 1e-9
        dt = self.config.physics_dt_s
        while (self._steps + 1) * dt <= target_s + 1e-12:
            self._step(dt)
        self._time_ns = time_ns

    # ---- commands ------------------------------------------------------------------
    def command_gripper(
        self, width_m: float, force_n: float, speed_m_s: float = 0.1, grasp: bool = True
    ) -> None:
        """Move the fingers to ``width_m``; with ``grasp``, hold what they meet at ``force_n``."""
        if not (0.0 <= width_m <= GRIPPER_MAX_WIDTH_M):
            raise SimError(f"gripper width {width_m} m outside 0–{GRIPPER_MAX_WIDTH_M} m")
        if not (0.0 <= force_n <= GRIPPER_MAX_FORCE_N):
            raise SimError(
                f"grasp force {force_n} N outside 0–{GRIPPER_MAX_FORCE_N:g} N (Franka Hand)"
            )
        if not (0.0 < speed_m_s <= GRIPPER_MAX_SPEED_M_S):
            raise SimError(f"gripper speed {speed_m_s} m/s outside 0–{GRIPPER_MAX_SPEED_M_S}")
        self._target_width_m = width_m
        self._gripper_speed_m_s = speed_m_s
        self._grasp_commanded = grasp
        self._grasp_force_n = force_n if grasp else 0.0
        if self._grasped:
            if grasp and width_m < BOTTLE_OUTER_DIAMETER_M:
                self.bodies.close_grip(self._capacity_n())
            else:
                self._release()

    def command_linear_move(
        self,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str = "minimum_jerk",
    ) -> None:
        """Start a straight move of the hand by ``displacement_m`` (base frame)."""
        if self._move is not None and not self.motion_done():
            raise SimError(
                "a move is still in progress: wait for motion_done() (or stop() and wait "
                "for it) before the next move"
            )
        self._move = LinearMove.plan(
            self._physics_time_s(), self._hand_m, displacement_m, duration_s, profile
        )

    def follow_hand(self, time_ns: int, position_m: tuple[float, float, float]) -> None:
        """Drive the hand along a measured path: from where it is now to ``position_m`` at
        ``time_ns`` (the next :meth:`advance_to` steps it there). Replaces any move."""
        end_s = (int(time_ns) - self.config.start_time_ns) * 1e-9
        self._move = MeasuredSegment(
            self._physics_time_s(), self._hand_m.copy(), end_s, np.asarray(position_m, float)
        )

    def motion_done(self) -> bool:
        return self._move is None or self._physics_time_s() >= self._move.end_time_s - 1e-12

    def stop(self) -> None:
        """The hand halts where it is: it brakes at the Panda's 13 m/s² limit (≤ 12 mm)."""
        speed = float(np.linalg.norm(self._hand_velocity_m_s))
        if speed < 1e-9:
            self._move = None
            return
        self._move = BrakingMove(
            self._physics_time_s(), self._hand_m.copy(), self._hand_velocity_m_s.copy()
        )

    # ---- physics -------------------------------------------------------------------
    def _capacity_n(self) -> float:
        return self.config.friction_coefficient * 2.0 * self._grasp_force_n

    def _release(self) -> None:
        self.bodies.open_grip()
        self._grasped = False

    def _hand_at(self, t_s: float) -> np.ndarray:
        if self._move is None:
            return self._hand_m
        return self._move.position_m(t_s)

    def _step(self, dt: float) -> None:
        t_next = self._physics_time_s(self._steps + 1)
        next_hand = self._hand_at(t_next)
        velocity = (next_hand - self._hand_m) / dt
        hand = self.bodies.hand
        hand.velocity = (float(velocity[0]), float(velocity[2]))
        bottle = self.bodies.bottle
        v_before = bottle.velocity
        if self._slosh_force_n:
            bottle.apply_force_at_local_point((self._slosh_force_n, 0.0), (0.0, 0.0))
        self.bodies.space.step(dt)
        hand.position = (float(next_hand[0]), float(next_hand[2]))
        v_after = bottle.velocity
        if math.hypot(v_after.x, v_after.y) > SETTLED_SPEED_M_S:
            self._moved_s = t_next
        self._bottle_accel = np.array(
            [(v_after.x - v_before.x) / dt, (v_after.y - v_before.y) / dt]
        )
        self.slosh.step(float(self._bottle_accel[0]), dt)
        self._slosh_force_n = self.slosh.reaction_force_x_n()
        self._hand_m = next_hand
        self._hand_velocity_m_s = velocity
        self._steps += 1
        if self._grasped:
            self._check_slip()
        self._step_gripper(dt)

    def _step_gripper(self, dt: float) -> None:
        if self._width_m == self._target_width_m:
            return
        direction = math.copysign(1.0, self._target_width_m - self._width_m)
        width = self._width_m + direction * self._gripper_speed_m_s * dt
        if (direction > 0) == (width > self._target_width_m):
            width = self._target_width_m
        holding_possible = not self._lost_grasp and not self._grasped
        if (
            direction < 0
            and self._grasp_commanded
            and holding_possible
            and width <= BOTTLE_OUTER_DIAMETER_M
        ):
            width = BOTTLE_OUTER_DIAMETER_M
            self._target_width_m = width
            self._grasped = True
            self.bodies.close_grip(self._capacity_n())
        elif self._grasped and width > BOTTLE_OUTER_DIAMETER_M:
            self._release()
        self._width_m = width

    def _check_slip(self) -> None:
        if self._grasped and math.hypot(*self.bodies.slip_m()) > FINGER_PAD_REACH_M:
            # The bottle has slid out of the pads: the fingers close on nothing.
            self._release()
            self._lost_grasp = True
            self._target_width_m = 0.0

    def slip_m(self) -> float:
        """How far the bottle has slid in the hand since the grasp closed (m, x–z plane)."""
        return (
            float(math.hypot(*self.bodies.slip_m()))
            if self.bodies.gripping or (self._lost_grasp)
            else 0.0
        )

    # ---- measurements --------------------------------------------------------------
    def _force_on_hand_n(self) -> np.ndarray:
        """Force the held bottle exerts on the hand (base frame): weight, inertia, slosh."""
        if not self._grasped:
            return np.zeros(3)
        m = self.total_mass_kg
        fx = -m * self._bottle_accel[0] + self._slosh_force_n
        fz = -m * self._bottle_accel[1] - m * GRAVITY_M_S2
        return np.array([fx, 0.0, fz])

    def robot_state(self) -> RobotStateSample:
        """The measured state at :attr:`time_ns` (joints: IK of the hand, robot_state.py)."""
        force = self._force_on_hand_n()
        force_measured = force + self._rng.normal(0.0, WRENCH_NOISE_N, size=3) * (
            1.0 if self._grasped else 0.5
        )
        torque = np.zeros(3)
        if self._grasped:
            bottle = self.bodies.bottle.position
            cm_shift = (
                self.slosh.center_of_mass_shift_m() * self.fluid_mass_kg / (self.total_mass_kg)
            )
            r_x = bottle.x - self._hand_m[0] + cm_shift
            r_z = bottle.y - self._hand_m[2]
            torque[1] = r_z * force[0] - r_x * force[2]
        q, rates, torques = self._joints.state(
            self._hand_m, self._hand_velocity_m_s, force_measured
        )
        grasp_force = self._grasp_force_n if self._grasp_commanded else 0.0
        return RobotStateSample(
            time_ns=self._time_ns,
            joint_positions_rad=tuple(q.tolist()),
            joint_velocities_rad_s=tuple(rates.tolist()),
            joint_efforts_nm=tuple(torques.tolist()),
            finger_positions_m=(self._width_m / 2, self._width_m / 2),
            ee_position_m=tuple(float(v) for v in self._hand_m),  # type: ignore[arg-type]
            ee_orientation_xyzw=joints.HAND_DOWN_XYZW,
            ee_force_n=tuple(float(v) for v in force_measured),  # type: ignore[arg-type]
            ee_torque_nm=tuple(float(v) for v in torque),  # type: ignore[arg-type]
            gripper_width_m=float(self._width_m),
            grasp_force_n=float(grasp_force),
            grasped=self._grasped,
        )

    def frame_index(self) -> int:
        """The camera frame number of :attr:`time_ns` (frame 0 at the episode start)."""
        return round((self._time_ns - self.config.start_time_ns) / self.config.frame_period_ns)

    def _render(self) -> tuple[np.ndarray, np.ndarray]:
        key = (self._steps, self.frame_index())
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1], self._cache[2]
        bottle = self.bodies.bottle.position
        eta = self.slosh.elevation_m(self.renderer.surface_x_local_m)
        image, mask = self.renderer.render(
            self.elapsed_s(),
            self.frame_index(),
            (bottle.x, bottle.y),
            (float(self._hand_m[0]), float(self._hand_m[2])),
            eta,
            still_for_s=self.still_for_s(),
        )
        self._cache = (key, image, mask)
        return image, mask

    def render(self) -> np.ndarray:
        """The camera image at :attr:`time_ns`, (H, W, 3) BGR uint8."""
        return self._render()[0].copy()

    def true_fluid_mask(self) -> np.ndarray:
        """Ground truth for the image at :attr:`time_ns`: visible fluid pixels (H, W) bool."""
        return self._render()[1].copy()

    def surface_profile(self) -> tuple[np.ndarray, np.ndarray]:
        """The true free surface: base-frame x (m) and fluid height above the bottle's
        inner bottom (m) at 64 points along the bottle."""
        x_local = self.renderer.surface_x_local_m
        eta = self.slosh.elevation_m(x_local)
        angle = self.nuisances.placement_angle_rad
        height = self.geometry.fill_depth_m - x_local * math.tan(angle) + eta
        height = np.clip(height, 0.0, 2 * BOTTLE_INNER_RADIUS_M)
        x_m = self.bodies.bottle.position.x + x_local * math.cos(angle)
        return x_m, height

    def camera_intrinsics(self) -> np.ndarray:
        return self.renderer.camera.intrinsics()

    def camera_pose(self) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """The camera's optical frame in the base frame (position m, quaternion x y z w)."""
        camera = self.renderer.camera
        return scene.camera_pose(camera.center_x_m, camera.center_z_m)

    def scene_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The bottle and the fluid surface now, as points and RGBA colours (base frame)."""
        bottle = self.bodies.bottle.position
        x_m, height_m = self.surface_profile()
        return scene.scene_points(
            (bottle.x, bottle.y),
            self.nuisances.placement_angle_rad,
            x_m,
            height_m,
            self.config.dye_bgr,
        )


def hash_seed(words: list[int]) -> int:
    """A stable 32-bit seed from integers (Python's hash() is salted per process)."""
    return int(np.random.SeedSequence(words).generate_state(1)[0])
