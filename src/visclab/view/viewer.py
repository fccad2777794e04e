"""Rerun viewer processes that visclab starts: native window or web viewer, on 127.0.0.1.

The real ``rerun`` binary (``rerun_cli/rerun`` in the installed package) is started
directly, never through the ``.venv/bin/rerun`` Python wrapper (killing the wrapper would
leave the binary running, holding its ports). It runs in its own process group, is told
to die with visclab (Linux ``PR_SET_PDEATHSIG``, so even a ``kill -9`` of visclab ends
it), and :meth:`ViewerProcess.stop` ends the whole group.

``web=True`` serves Rerun's web viewer (``--serve-web``): the viewer page on
``web_port`` and the gRPC server the SDK streams to (and the page reads from) on
``grpc_port``, both bound to 127.0.0.1. :func:`ssh_hint` prints the port forwarding for
viewing from another machine.

The viewer's stderr is read by a thread as it comes (never a blocking read after the
fact): a line starting ``Error:`` is the binary's fatal error (no X server, no GPU), and
the viewer counts as failed even while its process lingers with its ports open. A native
viewer opens its gRPC port before its window, so it is only called started once it has
also lived :data:`NATIVE_SETTLE_S` without such an error.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import rerun_cli

from visclab.episode_log.errors import LogError

QUIET_ENV = {"RERUN_TELEMETRY_ENABLED": "false"}
NATIVE_SETTLE_S = 1.5
FATAL_PREFIX = "Error:"


def rerun_binary() -> str:
    """The real viewer binary (not the Python wrapper), or the wrapper as a last resort."""
    with contextlib.suppress(ImportError):
        real = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
        if real.is_file():
            return str(real)
    candidate = Path(sys.executable).parent / "rerun"
    if candidate.exists():
        return str(candidate)
    found = shutil.which("rerun")
    if found is None:
        raise LogError("the `rerun` viewer binary is not installed; run `make setup`")
    return found


def has_display() -> bool:
    if sys.platform != "linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.2)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def grpc_url(port: int) -> str:
    return f"rerun+http://127.0.0.1:{port}/proxy"


def web_url(web_port: int, port: int) -> str:
    """The page that opens the web viewer on the gRPC server at ``port``."""
    return f"http://127.0.0.1:{web_port}/?url={quote(grpc_url(port), safe='')}"


def ssh_hint(web_port: int, port: int) -> str:
    return (
        f"from another machine: ssh -N -L {web_port}:127.0.0.1:{web_port} "
        f"-L {port}:127.0.0.1:{port} USER@THIS_HOST, then open the same URL there"
    )


def _die_with_parent() -> None:  # runs in the child between fork and exec
    os.setsid()
    if sys.platform == "linux":
        with contextlib.suppress(Exception):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;?]*[ -/]*[@-~]")
"""A terminal colour or cursor code (rerun colours its log lines): quoted without it."""


class _StderrLines:
    """The last lines a process wrote to its stderr pipe, read by a daemon thread."""

    def __init__(self, stream) -> None:
        self.lines: deque[str] = deque(maxlen=50)
        self.fatal: str | None = None
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        with contextlib.suppress(OSError, ValueError):
            for raw in iter(stream.readline, b""):
                line = ANSI_ESCAPE.sub("", raw.decode(errors="replace")).strip()
                if not line:
                    continue
                self.lines.append(line)
                if line.startswith(FATAL_PREFIX) and self.fatal is None:
                    self.fatal = line

    def last(self, wait_s: float = 0.5) -> str:
        """The fatal line, else the last line (after the reader had ``wait_s`` to finish)."""
        self._thread.join(timeout=wait_s)
        return self.fatal or (self.lines[-1] if self.lines else "no output")


@dataclass
class ViewerProcess:
    """A viewer visclab started; :meth:`stop` ends it (and its process group)."""

    process: subprocess.Popen[bytes]
    stderr: _StderrLines = field(repr=False)
    port: int
    web_port: int | None = None

    @property
    def grpc_url(self) -> str:
        return grpc_url(self.port)

    @property
    def web_url(self) -> str | None:
        return None if self.web_port is None else web_url(self.web_port, self.port)

    def running(self) -> bool:
        """Alive and not failed (a viewer that printed its fatal error is not running)."""
        return self.process.poll() is None and not self.failed()

    def failed(self) -> bool:
        return self.stderr.fatal is not None

    def stop(self, timeout_s: float = 3.0) -> None:
        if self.process.poll() is not None:
            return
        for sig in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.process.pid, sig)
            try:
                self.process.wait(timeout=timeout_s)
                return
            except subprocess.TimeoutExpired:
                continue


def start_viewer(
    *,
    web: bool,
    port: int | None = None,
    web_port: int | None = None,
    timeout_s: float = 15.0,
    memory_limit: str = "2GiB",
) -> ViewerProcess:
    """Start a viewer bound to 127.0.0.1 and wait until its ports accept connections.

    Raises:
        LogError: native viewer without a display, or the viewer did not start.
    """
    if not web and not has_display():
        raise LogError(
            "no display to open the Rerun viewer on (DISPLAY/WAYLAND_DISPLAY unset); "
            "use `--web` (Rerun's web viewer on 127.0.0.1, see the URL it prints) or "
            "`visclab view LOG --save out.rrd` and open the file elsewhere"
        )
    port = port or free_port()
    command = [rerun_binary(), "--bind", "127.0.0.1", "--port", str(port)]
    if web:
        web_port = web_port or free_port()
        command += [
            "--serve-web",
            "--web-viewer-port",
            str(web_port),
            "--server-memory-limit",
            memory_limit,
        ]
    process = subprocess.Popen(
        command,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, **QUIET_ENV},
        preexec_fn=_die_with_parent,
    )
    viewer = ViewerProcess(process, _StderrLines(process.stderr), port, web_port if web else None)
    deadline = time.monotonic() + timeout_s
    ports = [port] + ([web_port] if web and web_port else [])
    settled_at: float | None = None
    while time.monotonic() < deadline:
        if not viewer.running():
            viewer.stop()
            hint = (
                "is the port in use?"
                if web
                else "on a headless machine use `--web` or `visclab view LOG --save out.rrd`"
            )
            raise LogError(f"the Rerun viewer could not start ({viewer.stderr.last()}); {hint}")
        if settled_at is None and all(port_open(p) for p in ports):
            settled_at = time.monotonic() + (0.0 if web else NATIVE_SETTLE_S)
        if settled_at is not None and time.monotonic() >= settled_at:
            return viewer
        time.sleep(0.1)
    viewer.stop()
    raise LogError(
        f"the Rerun viewer did not open port(s) {ports} within {timeout_s:g} s; "
        "use `visclab view LOG --save out.rrd` instead"
    )
