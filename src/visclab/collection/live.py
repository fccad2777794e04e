"""``--live``: decimated frames and plots streamed to a Rerun viewer, never slowing the recorder.

The recorder hands items to a small bounded queue and never waits: when the viewer
thread is behind, items are dropped (and counted; the log itself is unaffected). The
viewer is a local ``rerun`` process bound to 127.0.0.1 (``rr.spawn`` would listen on all
interfaces); if none can be started — no display, no binary — a warning is printed once
and recording goes on. For tests and headless runs the stream can go to an ``.rrd``
file instead (``live=Path``).
"""

from __future__ import annotations

import contextlib
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from visclab.collection.camera import CapturedFrame
from visclab.logging.schema import RobotStateSample

LIVE_FRAME_RATE_HZ = 10.0
LIVE_STATE_RATE_HZ = 25.0
LIVE_IMAGE_WIDTH_PX = 480
VIEWER_PORT = 9876
VIEWER_START_TIMEOUT_S = 2.0


def _rerun_executable() -> str | None:
    beside_python = Path(sys.executable).with_name("rerun")
    if beside_python.exists():
        return str(beside_python)
    return shutil.which("rerun")


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.2)
        return probe.connect_ex(("127.0.0.1", port)) == 0


class LiveView:
    """Args:
    target: True for a local viewer on 127.0.0.1, or a path to save an ``.rrd`` to.
    warn: called once with a message if the viewer cannot be reached.
    """

    def __init__(self, target: bool | Path, warn: Any = print, *, port: int = VIEWER_PORT) -> None:
        self.target = target
        self._warn = warn
        self._port = port
        self._queue: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=32)
        self.dropped = 0
        self.logged = 0
        self._recording: Any = None
        self._viewer: subprocess.Popen[bytes] | None = None
        self._thread: threading.Thread | None = None
        self._failed = False
        self._last_frame_ns: int | None = None
        self._last_state_ns: int | None = None

    # -- lifecycle --------------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="rerun-live", daemon=True)
        self._thread.start()

    def _connect(self) -> Any:
        import rerun as rr

        recording = rr.RecordingStream("visclab_record")
        if isinstance(self.target, Path):
            recording.save(self.target)
            return recording
        url = f"rerun+http://127.0.0.1:{self._port}/proxy"
        if _port_open(self._port):  # a viewer from an earlier session is still open: reuse it
            recording.connect_grpc(url)
            return recording
        executable = _rerun_executable()
        if executable is None:
            raise RuntimeError("the `rerun` viewer executable was not found")
        self._viewer = subprocess.Popen(
            [executable, "--bind", "127.0.0.1", "--port", str(self._port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + VIEWER_START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self._viewer.poll() is not None:
                raise RuntimeError(
                    f"the Rerun viewer exited at once (code {self._viewer.returncode}; no display?)"
                )
            time.sleep(0.1)
        recording.connect_grpc(url)
        return recording

    def _run(self) -> None:
        try:
            self._recording = self._connect()
        except Exception as error:
            self._failed = True
            self._warn(f"warning: live view disabled ({error}); recording goes on")
            return
        while True:
            kind, item = self._queue.get()
            if kind == "stop":
                break
            try:
                self._log(kind, item)
                self.logged += 1
            except Exception as error:  # the live view must never stop a recording
                self._failed = True
                self._warn(f"warning: live view stopped ({error}); recording goes on")
                return
        with contextlib.suppress(Exception):
            self._recording.flush()

    def close(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            with contextlib.suppress(queue.Full):
                self._queue.put(("stop", None), timeout=2.0)
            self._thread.join(timeout=5.0)
        if self._recording is not None:
            with contextlib.suppress(Exception):
                self._recording.disconnect()
        # The viewer process is the operator's window: it stays open after the session.

    # -- producer side (recorder thread; never blocks) --------------------------------------

    def _offer(self, kind: str, item: Any) -> None:
        if self._failed:
            return
        try:
            self._queue.put_nowait((kind, item))
        except queue.Full:
            self.dropped += 1

    def frame(self, frame: CapturedFrame) -> None:
        t = frame.capture_time_ns
        if self._last_frame_ns is not None and t - self._last_frame_ns < 1e9 / LIVE_FRAME_RATE_HZ:
            return
        self._last_frame_ns = t
        self._offer("frame", frame)

    def state(self, sample: RobotStateSample) -> None:
        t = sample.time_ns
        if self._last_state_ns is not None and t - self._last_state_ns < 1e9 / LIVE_STATE_RATE_HZ:
            return
        self._last_state_ns = t
        self._offer("state", sample)

    def event(self, time_ns: int, name: str, detail: str) -> None:
        self._offer("event", (time_ns, name, detail))

    def episode(self, stem: str) -> None:
        self._offer("episode", stem)

    # -- consumer side ----------------------------------------------------------------------

    def _log(self, kind: str, item: Any) -> None:
        import cv2
        import rerun as rr

        rec = self._recording
        if kind == "episode":
            rec.log("episode", rr.TextLog(f"episode {item}"))
            return
        if kind == "frame":
            image = item.image
            height, width = image.shape[:2]
            if width > LIVE_IMAGE_WIDTH_PX:
                scale = LIVE_IMAGE_WIDTH_PX / width
                image = cv2.resize(
                    image,
                    (LIVE_IMAGE_WIDTH_PX, max(1, round(height * scale))),
                    interpolation=cv2.INTER_AREA,
                )
            rec.set_time("capture_time", timestamp=item.capture_time_ns * 1e-9)
            rec.log("camera", rr.Image(image, color_model="BGR"))
            return
        if kind == "state":
            s: RobotStateSample = item
            rec.set_time("capture_time", timestamp=s.time_ns * 1e-9)
            rec.log("robot/ee_x_m", rr.Scalars(np.array([s.ee_position_m[0]])))
            rec.log("robot/ee_force_x_n", rr.Scalars(np.array([s.ee_force_n[0]])))
            rec.log("robot/gripper_width_m", rr.Scalars(np.array([s.gripper_width_m])))
            return
        time_ns, name, detail = item
        rec.set_time("capture_time", timestamp=time_ns * 1e-9)
        level = "WARN" if name in ("fault", "aborted", "frame_dropped") else "INFO"
        rec.log("events", rr.TextLog(f"{name} {detail}".strip(), level=level))
