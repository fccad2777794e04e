"""QA of one 1920 × 1440 episode on one core: target ≤ 1 s (issue 16).

    .venv/bin/python benchmarks/bench_qa.py [--rounds 3]

Records two simulated water episodes (smoke protocol, full camera resolution, ~8 s,
245 frames each) into ``benchmarks/out/bench_qa/`` once, then, with OpenCV on one thread,
times per log the CPU seconds (best of ``--rounds``; CPU rather than wall time, as the
machine may be shared):

* ``qa``: :func:`visclab.qa.check_episode` as shipped (frames decoded at 1/8: 240 px);
* ``read``: the log pass alone (decode + per-frame measures, no checks);
* ``qa at 1/4``: the same pass decoding at 1/4 (the dataset build's reduction), for
  comparison.

The QA at close runs the same pass on the ``.partial`` file once the episode's recording
has ended, so it cannot drop a frame of that episode; it delays the next episode by the
``qa`` figure.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2

import visclab.qa.inputs as qa_inputs
from visclab.collection.session import SessionOptions
from visclab.qa import check_episode

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out" / "bench_qa"


def episode_logs() -> list[Path]:
    from visclab.collection import record_session

    found = sorted(OUT.glob("*/episodes/*.mcap"))
    if len(found) >= 2:
        return found[:2]
    OUT.mkdir(parents=True, exist_ok=True)
    session = record_session(
        ROOT / "protocols" / "smoke.yaml",
        SessionOptions(
            out=OUT,
            only=["water"],
            fast=True,
            yes=True,
            resolution=(1920, 1440),
            session_id="bench-qa",
        ),
    )
    return sorted(session.episodes)


def best_of(rounds: int, run: object) -> float:
    """Best CPU seconds of ``rounds`` calls (CPU, not wall: the machine is shared)."""
    times = []
    for _ in range(rounds):
        started = time.process_time()
        run()  # type: ignore[operator]
        times.append(time.process_time() - started)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    logs = episode_logs()
    for path in logs:
        report = check_episode(path)
        frames = len(qa_inputs.read_qa_inputs(path).frames)
        qa_s = best_of(args.rounds, lambda p=path: check_episode(p))
        read_s = best_of(args.rounds, lambda p=path: qa_inputs.read_qa_inputs(p))
        shipped = qa_inputs.MIN_DECODE_WIDTH_PX
        qa_inputs.MIN_DECODE_WIDTH_PX = 480
        try:
            quarter_s = best_of(args.rounds, lambda p=path: check_episode(p))
        finally:
            qa_inputs.MIN_DECODE_WIDTH_PX = shipped
        print(
            f"{path.name}: {frames} frames, verdict {report.short()}: qa {qa_s:.3f} s "
            f"(read {read_s:.3f} s, checks {qa_s - read_s:.3f} s); qa at 1/4: {quarter_s:.3f} s"
            f" — target ≤ 1 s: {'met' if qa_s <= 1.0 else 'NOT met'}"
        )


if __name__ == "__main__":
    main()
