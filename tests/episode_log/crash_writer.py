"""Child process for the SIGKILL test: records a fake episode in real time, forever.

Usage: python crash_writer.py OUT.mcap — prints ``state <time_ns>`` / ``frame <index>
<time_ns>`` after each write returns, so the parent knows what was handed to the writer
before it killed us.
"""

from __future__ import annotations

import sys
import time

import cv2
import numpy as np

from visclab.episode_log.writer import EpisodeWriter
from visclab.formats.log_schema import CameraFrame, EpisodeEvent, EpisodeMetadata, RobotStateSample


def main(path: str) -> None:
    meta = EpisodeMetadata(
        episode_id="crash-1",
        session_id="crash",
        sample="water",
        repetition=0,
        fluid_class="water",
        viscosity_cp=1.0,
        viscosity_provenance="catalog",
    )
    image = np.zeros((48, 64, 3), np.uint8)
    with EpisodeWriter(path, meta, clock=time.time_ns) as writer:
        start_ns = time.time_ns()
        writer.write_event(EpisodeEvent(start_ns, "record_start"))
        next_state_ns, next_frame_ns, frame_index = start_ns, start_ns, 0
        while True:
            now_ns = time.time_ns()
            if now_ns >= next_state_ns:
                writer.write_state(
                    RobotStateSample(
                        now_ns,
                        (0.0,) * 7,
                        (0.0,) * 7,
                        (0.0,) * 7,
                        (0.02, 0.02),
                        (0.4, 0.0, 0.2),
                        (1.0, 0.0, 0.0, 0.0),
                        (0.0, 0.0, 60.0),
                        (0.0, 0.0, 0.0),
                        0.04,
                        60.0,
                        True,
                    )
                )
                print(f"state {now_ns}", flush=True)
                next_state_ns += 10_000_000
            if now_ns >= next_frame_ns:
                image[:] = frame_index % 256
                jpeg = cv2.imencode(".jpg", image)[1].tobytes()
                writer.write_frame(CameraFrame(jpeg, now_ns, frame_index, 64, 48))
                print(f"frame {frame_index} {now_ns}", flush=True)
                frame_index += 1
                next_frame_ns += 33_333_333
            time.sleep(max(0.0, (min(next_state_ns, next_frame_ns) - time.time_ns()) * 1e-9))


if __name__ == "__main__":
    main(sys.argv[1])
