"""Benchmark: one 8 s simulated episode (30 fps frames, 100 Hz state) on one core.

Run: ``.venv/bin/python benchmarks/bench_sim.py`` (optionally ``--resolution 640x480``).
Targets (issue 3): ≥ 4× real time at 640 × 480, ≥ 1× at 1920 × 1440, physics included.
"""

from __future__ import annotations

import argparse
import os
import time

EPISODE_S = 8.0
STATE_HZ = 100.0


def run_episode(width: int, height: int) -> dict[str, float]:
    import cv2

    from visclab.sim import SimConfig, SimLab

    cv2.setNumThreads(1)
    lab = SimLab(SimConfig(width_px=width, height_px=height, start_time_ns=0, seed=1))
    fps = lab.config.fps
    start = time.perf_counter()
    lab.command_gripper(0.0, 60.0, 0.1, True)
    events = sorted(
        [(round(i * 1e9 / fps), "frame") for i in range(int(EPISODE_S * fps))]
        + [(round(i * 1e9 / STATE_HZ), "state") for i in range(int(EPISODE_S * STATE_HZ))]
    )
    render_s = 0.0
    pushed = False
    for time_ns, kind in events:
        if not pushed and time_ns >= 500_000_000:
            lab.advance_to(500_000_000)
            lab.command_linear_move((0.30, 0.0, 0.0), 1.0)
            pushed = True
        lab.advance_to(time_ns)
        if kind == "frame":
            t0 = time.perf_counter()
            lab.render()
            render_s += time.perf_counter() - t0
        else:
            lab.robot_state()
    wall_s = time.perf_counter() - start
    return {"wall_s": wall_s, "render_s": render_s, "realtime_factor": EPISODE_S / wall_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resolution", action="append", help="WxH (repeatable)")
    args = parser.parse_args()
    resolutions = args.resolution or ["640x480", "1920x1440"]
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    for text in resolutions:
        width, height = (int(v) for v in text.lower().split("x"))
        result = run_episode(width, height)
        print(
            f"{width}x{height}: 8 s episode in {result['wall_s']:.2f} s "
            f"({result['realtime_factor']:.1f}x real time; rendering {result['render_s']:.2f} s)"
        )


if __name__ == "__main__":
    main()
