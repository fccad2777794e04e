"""The simulated lab as a Robot and a Camera that share one ``SimLab`` and one clock.

One :class:`SimRig` per episode: a fresh ``SimLab`` (seeded from the protocol seed, the
sample and the repetition), a :class:`VirtualClock` whose waits advance the lab, and the
camera's frames rendered whenever virtual time crosses a frame boundary — so a frame's
capture time is exactly the simulated time it shows. The simulated lab never paces
itself: the clock does (real time by default, as fast as possible with ``--fast``).

Calibration: the sim camera is a pinhole model; its intrinsics come from
``SimLab.camera_intrinsics()`` and are logged on ``/camera/calibration``.

Further simulated cameras (a protocol's ``cameras:`` entries with ``backend: sim:wide``)
are views of the same lab (:meth:`SimLab.add_view`), each rendered at its own rate at its
own frame boundaries of virtual time; the sim faults touch the primary camera only.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from visclab.collection.camera import Camera, CapturedFrame
from visclab.collection.clock import VirtualClock
from visclab.collection.robot import Robot, RobotError
from visclab.errors import VisclabError
from visclab.formats.log_schema import RobotStateSample
from visclab.sim.faults import EpisodeFaults
from visclab.sim.lab import SimLab


@dataclass(frozen=True)
class SimView:
    """A further simulated camera: its name, view (``side``, ``wide``), rate and size."""

    name: str
    view: str
    fps: float
    width_px: int
    height_px: int


class _ViewFrames:
    """One further simulated camera's frame schedule and the frames not drained yet."""

    def __init__(self, view: SimView, start_ns: int) -> None:
        self.view = view
        self.start_ns = start_ns
        self.next_index = 0
        self.frames: deque[CapturedFrame] = deque()
        self.latest: CapturedFrame | None = None

    def next_time_ns(self) -> int:
        return self.start_ns + round(self.next_index * 1e9 / self.view.fps)


class SimRig:
    """One episode's simulated lab and its virtual clock.

    Args:
        config: a ``visclab.sim.SimConfig``.
        paced: run at real-time speed (False: ``--fast``).
        render_frames: render camera frames (False when a real camera films instead).
        views: further simulated cameras (rendered only with ``render_frames``).
    """

    def __init__(
        self,
        config: object,
        *,
        paced: bool,
        render_frames: bool = True,
        faults: list[object] | None = None,
        views: list[SimView] | None = None,
    ) -> None:

        self.faults = EpisodeFaults(list(faults or []))  # type: ignore[arg-type]
        self.lab = SimLab(config)  # type: ignore[arg-type]
        self.config = self.lab.config
        self.clock = VirtualClock(self.lab.time_ns, self.advance_to, paced=paced)
        self._start_ns = self.lab.time_ns
        self._fps = float(self.config.fps)
        self._render_frames = render_frames
        self._next_index = 0
        self.frames: deque[CapturedFrame] = deque()
        self.latest: CapturedFrame | None = None
        self.views: dict[str, _ViewFrames] = {}
        for view in (views or []) if render_frames else []:
            self.lab.add_view(view.name, view.view, view.width_px, view.height_px)
            self.views[view.name] = _ViewFrames(view, self._start_ns)
        if render_frames:
            self._capture()
            for frames in self.views.values():
                self._capture_view(frames)

    def _frame_time_ns(self, index: int) -> int:
        return self._start_ns + round(index * 1e9 / self._fps)

    def _capture(self) -> None:
        index, elapsed_s = self._next_index, self.lab.elapsed_s()
        self._next_index += 1
        if not self.faults.keep(index, elapsed_s):
            return
        frame = CapturedFrame(
            image=self.faults.image(self.lab.render(), elapsed_s),
            capture_time_ns=self.lab.time_ns + self.faults.stamp_offset_ns(index),
            frame_index=index,
            surface=self.lab.surface_profile(),
            scene=self.lab.scene_points(),
        )
        self.frames.append(frame)
        self.latest = frame

    def _capture_view(self, frames: _ViewFrames) -> None:
        index = frames.next_index
        frames.next_index += 1
        frame = CapturedFrame(
            image=self.lab.render_view(frames.view.name, index),
            capture_time_ns=self.lab.time_ns,
            frame_index=index,
            camera=frames.view.name,
        )
        frames.frames.append(frame)
        frames.latest = frame

    def skip_to(self, time_ns: int) -> None:
        """Step the lab to ``time_ns`` rendering nothing on the way, and drop the frames not
        drained yet: each camera's next frame is its first boundary from ``time_ns`` on.

        For a lab that follows a real robot: the time it took to build the lab and start
        the episode is not filmed (the hand has not moved yet), so the first frames do not
        come as one burst the recorder cannot encode in time."""
        self.lab.advance_to(time_ns)
        while self._frame_time_ns(self._next_index) < time_ns:
            self._next_index += 1
        self.frames.clear()
        for frames in self.views.values():
            while frames.next_time_ns() < time_ns:
                frames.next_index += 1
            frames.frames.clear()

    def advance_to(self, time_ns: int) -> None:
        """Step the lab to ``time_ns``, rendering every frame boundary on the way (each
        camera's, in time order)."""
        if not self._render_frames:
            self.lab.advance_to(time_ns)
            return
        if not self.views:  # one camera: the loop as it always was
            while self._frame_time_ns(self._next_index) <= time_ns:
                self.lab.advance_to(self._frame_time_ns(self._next_index))
                self._capture()
            self.lab.advance_to(time_ns)
            return
        while True:
            due = min(
                [self._frame_time_ns(self._next_index)]
                + [f.next_time_ns() for f in self.views.values()]
            )
            if due > time_ns:
                break
            self.lab.advance_to(due)
            if self._frame_time_ns(self._next_index) == due:
                self._capture()
            for frames in self.views.values():
                if frames.next_time_ns() == due:
                    self._capture_view(frames)
        self.lab.advance_to(time_ns)


class SimRobot(Robot):
    """The simulated hand: commands go to the rig's ``SimLab``; state is its measurement."""

    name = "sim"

    def __init__(self, rig: SimRig) -> None:
        self._rig = rig
        self._connected = False
        self._gripper_target_m: float | None = None
        self._last_width_m: float | None = None
        self._moves = 0

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def _lab_call(self, what: str, function: object, *args: object, **kwargs: object) -> None:
        try:
            function(*args, **kwargs)  # type: ignore[operator]
        except VisclabError as error:  # SimError: the sim refused the command
            raise RobotError(f"simulated {what} refused: {error}") from error

    def home(self) -> None:
        """The lab starts every episode at home: nothing to do."""

    def grasp(self, width_m: float, force_n: float, speed_m_s: float) -> None:
        self._lab_call(
            "grasp", self._rig.lab.command_gripper, width_m, force_n, speed_m_s, grasp=True
        )
        self._gripper_target_m, self._last_width_m = width_m, None

    def open_gripper(self, width_m: float, speed_m_s: float) -> None:
        self._lab_call(
            "gripper opening", self._rig.lab.command_gripper, width_m, 0.0, speed_m_s, grasp=False
        )
        self._gripper_target_m, self._last_width_m = width_m, None

    def move_linear(
        self,
        displacement_m: tuple[float, float, float],
        duration_s: float,
        profile: str = "minimum_jerk",
    ) -> None:
        if self._moves == 0:  # the push: the first move of a simulated episode
            fraction = self._rig.faults.push_fraction
            displacement_m = (
                displacement_m[0] * fraction,
                displacement_m[1] * fraction,
                displacement_m[2] * fraction,
            )
        self._moves += 1
        self._lab_call(
            "linear move", self._rig.lab.command_linear_move, displacement_m, duration_s, profile
        )

    def is_motion_done(self) -> bool:
        """Arm: the lab's move is over. Gripper: the fingers reached the commanded width,
        or stopped on the bottle (measured width unchanged since the last call)."""
        if not self._rig.lab.motion_done():
            return False
        if self._gripper_target_m is None:
            return True
        width_m = self._rig.lab.robot_state().gripper_width_m
        stopped = self._last_width_m is not None and abs(width_m - self._last_width_m) < 1e-7
        self._last_width_m = width_m
        if abs(width_m - self._gripper_target_m) < 1e-6 or stopped:
            self._gripper_target_m = None
            self._last_width_m = None
            return True
        return False

    def stop(self) -> None:
        self._rig.lab.stop()

    def read_state(self) -> RobotStateSample:
        return self._rig.lab.robot_state()


class SimCamera(Camera):
    """Frames rendered by the rig at each frame boundary of virtual time: the primary
    camera's, or with ``view`` a further simulated camera's (:class:`SimView` name)."""

    name = "sim"

    def __init__(self, rig: SimRig, view: str | None = None) -> None:
        self._rig = rig
        self._view = None if view is None else rig.views[view]
        if self._view is not None:
            self.name = f"sim:{self._view.view.view}"

    def connect(self) -> None:
        pass

    def disconnect(self) -> None:
        pass

    @property
    def fps(self) -> float:
        if self._view is not None:
            return float(self._view.view.fps)
        return float(self._rig.config.fps)

    @property
    def resolution(self) -> tuple[int, int]:
        if self._view is not None:
            return (self._view.view.width_px, self._view.view.height_px)
        return (int(self._rig.config.width_px), int(self._rig.config.height_px))

    def drain(self) -> list[CapturedFrame]:
        queue = self._rig.frames if self._view is None else self._view.frames
        frames = list(queue)
        queue.clear()
        return frames

    def latest(self) -> CapturedFrame | None:
        return self._rig.latest if self._view is None else self._view.latest

    def intrinsics(self) -> np.ndarray | None:
        if self._view is not None:
            return np.asarray(self._rig.lab.view_intrinsics(self._view.view.name), dtype=float)
        return np.asarray(self._rig.lab.camera_intrinsics(), dtype=float)

    def pose_in_base(
        self,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]] | None:
        if self._view is not None:
            return self._rig.lab.view_pose(self._view.view.name)
        return self._rig.lab.camera_pose()
