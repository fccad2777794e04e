"""Browser check of the Rerun views: a saved episode and a live recording in the web viewer.

Drives Debian's chromium (software rendering: ANGLE on SwiftShader) with Playwright for
Python and writes 1600 x 1000 screenshots, as a new user would see the views:

    sudo apt-get install -y chromium                     # never `playwright install`
    .venv/bin/pip install -c constraints.txt -e '.[viewer-check]'
    .venv/bin/python tools/viewer_check.py --out docs/images            # both views
    .venv/bin/python tools/viewer_check.py --saved-only RRD_OR_MCAP     # one saved file
    .venv/bin/python tools/viewer_check.py --session SESSION_FOLDER     # `view SESSION --web`

Saved: the .rrd is served with ``rerun --serve-web --bind 127.0.0.1`` (the real binary)
and opened at ``http://127.0.0.1:W/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3AP%2Fproxy``.
Live: ``visclab record --live`` runs with no display, so it serves the web viewer itself
(ports 9876 / 9090); the page is opened while it records and shot mid-session.
Session: ``visclab view SESSION --web`` itself serves the web viewer (every episode's
recording and the session overview), and the page is shot as it shows them.
The page needs about a minute to load and draw on 2 cores (``--wait-s``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VISCLAB = str(Path(sys.executable).parent / "visclab")
CHROMIUM = "/usr/lib/chromium/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
]
VIEWPORT = {"width": 1600, "height": 1000}
SCREENSHOT_TIMEOUT_MS = 180_000


def _shoot(
    url: str, out: Path, wait_s: float, extra_shots: list[tuple[float, Path]] | None = None
) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(url, wait_until="load", timeout=120_000)
        started = time.monotonic()
        for at_s, path in sorted([(wait_s, out), *(extra_shots or [])]):
            time.sleep(max(0.0, started + at_s - time.monotonic()))
            # software rendering on a busy machine can take a minute to give one frame
            page.screenshot(path=str(path), timeout=SCREENSHOT_TIMEOUT_MS)
            print(f"wrote {path} ({at_s:.0f} s after loading)", flush=True)
        browser.close()


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)


def saved_view(source: Path, out: Path, wait_s: float, workdir: Path) -> None:
    from visclab.view.viewer import free_port, port_open, rerun_binary, web_url

    rrd = source
    if source.suffix == ".mcap":
        rrd = workdir / "saved.rrd"
        subprocess.run(
            [VISCLAB, "view", str(source), "--save", str(rrd)],
            check=True,
        )
    port, web_port = free_port(), free_port()
    server = subprocess.Popen(
        [
            rerun_binary(),
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--port",
            str(port),
            "--web-viewer-port",
            str(web_port),
            str(rrd),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env={**os.environ, "RERUN_TELEMETRY_ENABLED": "false"},
    )
    try:
        deadline = time.monotonic() + 30
        while not (port_open(port) and port_open(web_port)) and time.monotonic() < deadline:
            time.sleep(0.2)
        _shoot(web_url(web_port, port), out, wait_s)
    finally:
        _stop(server)


def live_view(out: Path, wait_s: float, workdir: Path, model: Path | None) -> None:
    from visclab.collection.live import VIEWER_PORT, WEB_VIEWER_PORT
    from visclab.view.viewer import port_open, web_url

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["RERUN_TELEMETRY_ENABLED"] = "false"
    command = [
        VISCLAB,
        "record",
        str(ROOT / "protocols" / "smoke.yaml"),
        "--live",
        "--yes",
        "--resolution",
        "640x480",
        "--repetitions",
        "6",
        "--out",
        str(workdir / "sessions"),
    ]
    if model is not None:
        command += ["--model", str(model)]
    log = (workdir / "record.log").open("w")
    recorder = subprocess.Popen(
        command, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 60
        while not (port_open(VIEWER_PORT) and port_open(WEB_VIEWER_PORT)):
            if time.monotonic() > deadline or recorder.poll() is not None:
                raise SystemExit(
                    f"the live web viewer did not come up; see {workdir / 'record.log'}"
                )
            time.sleep(0.2)
        # the live view moves on: a few shots some seconds apart (pick one to publish)
        extra = [(wait_s + 8.0 * k, out.with_name(f"{out.stem}-{k + 1}.png")) for k in (1, 2)]
        _shoot(web_url(WEB_VIEWER_PORT, VIEWER_PORT), out, wait_s, extra)
    finally:
        _stop(recorder)
        log.close()
        print((workdir / "record.log").read_text()[-3000:])


def session_view(session: Path, out: Path, wait_s: float, workdir: Path) -> None:
    """``visclab view SESSION --web`` (the real command, on free ports), shot in Chromium."""
    from visclab.view.viewer import free_port, port_open, web_url

    port, web_port = free_port(), free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["RERUN_TELEMETRY_ENABLED"] = "false"
    log = (workdir / "view.log").open("w")
    command = [VISCLAB, "view", str(session), "--web", "--port", str(port)]
    command += ["--web-port", str(web_port)]
    viewer = subprocess.Popen(
        command, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 900  # the overview reads every log first
        while "sent " not in (workdir / "view.log").read_text():
            if time.monotonic() > deadline or viewer.poll() is not None:
                raise SystemExit(f"`visclab view --web` did not come up; see {workdir}/view.log")
            time.sleep(0.5)
        if not (port_open(port) and port_open(web_port)):
            raise SystemExit("the session's web viewer is not listening")
        # the web viewer takes every episode's frames in before the overview's series:
        # later shots too (on 2 busy cores it needed minutes for 16 episodes)
        extra = [(wait_s * k, out.with_name(f"{out.stem}-{k}.png")) for k in (2, 3)]
        _shoot(web_url(web_port, port), out, wait_s, extra)
    finally:
        _stop(viewer)
        log.close()
        print((workdir / "view.log").read_text()[-2000:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--saved", type=Path, help="an .rrd or .mcap (default: record one)")
    parser.add_argument("--saved-only", action="store_true")
    parser.add_argument("--live-only", action="store_true")
    parser.add_argument("--model", type=Path, help="record --live --model RUN")
    parser.add_argument("--session", type=Path, help="only `view SESSION --web`")
    parser.add_argument("--wait-s", type=float, default=75.0)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        if args.session is not None:
            session_view(args.session, args.out / "rerun-session.png", args.wait_s, workdir)
            return
        if not args.live_only:
            source = args.saved
            if source is None:
                subprocess.run(
                    [
                        VISCLAB,
                        "record",
                        str(ROOT / "protocols" / "smoke.yaml"),
                        "--fast",
                        "--yes",
                        "--resolution",
                        "640x480",
                        "--only",
                        "dish_soap",
                        "--repetitions",
                        "1",
                        "--out",
                        str(workdir / "s"),
                        "--session-id",
                        "check",
                    ],
                    check=True,
                    stdout=subprocess.DEVNULL,
                )
                source = next((workdir / "s" / "check" / "episodes").glob("*.mcap"))
            saved_view(source, args.out / "rerun-saved-episode.png", args.wait_s, workdir)
        if not args.saved_only:
            live_view(args.out / "rerun-live-record.png", args.wait_s, workdir, args.model)


if __name__ == "__main__":
    main()
