"""A device's own frame timestamps mapped onto the episode clock, estimated online.

A camera stamps each frame on its own clock (the V4L2 buffer time, a RealSense's hardware
counter, a stream's presentation time). Each frame also has an arrival time on the
episode clock, later than the capture by a transport latency that varies but is never
negative. The mapping ``episode = device + offset`` is estimated frame by frame:

* the **drift** (ppm) is the least-squares slope of ``arrival - device`` over the frames
  so far, once they span :data:`MIN_DRIFT_SPAN_S` (before that a slope is mostly jitter),
  bounded by :data:`MAX_DRIFT_PPM` (crystal oscillators are within ~100 ppm);
* the **offset** is the lower envelope of ``arrival - device`` (with that drift) over the
  last ``window`` frames: the frame that arrived fastest sets it, so the mapped capture
  time is never later than a frame's arrival.

Each frame's residual (arrival minus mapped capture time: the latency above the smallest
seen) is logged with it, so the quality of the mapping can be judged afterwards.
"""

from __future__ import annotations

from collections import deque

from visclab.formats.log_schema import CLOCK_ARRIVAL, CameraTiming

MIN_DRIFT_SPAN_S = 5.0
MAX_DRIFT_PPM = 500.0
DEFAULT_WINDOW = 300


class DeviceClockMapping:
    """Args:
    clock: the name of the device clock (written with every frame's timing).
    window: frames the offset's lower envelope looks back over.
    """

    def __init__(self, clock: str, *, window: int = DEFAULT_WINDOW) -> None:
        self.clock = clock
        self._samples: deque[tuple[float, float]] = deque(maxlen=window)
        self._origin: tuple[int, int] | None = None  # (device ns, arrival ns) of frame 0
        self._n = 0
        self._sx = self._sy = self._sxx = self._sxy = 0.0
        self._span_s = 0.0
        self.drift_ppm = 0.0

    def map(self, device_ns: int, arrival_ns: int) -> tuple[int, CameraTiming]:
        """(capture time on the episode clock, its timing) for one frame."""
        if self._origin is None:
            self._origin = (int(device_ns), int(arrival_ns))
        device0, arrival0 = self._origin
        x_s = (int(device_ns) - device0) * 1e-9
        # arrival - device relative to frame 0, ns (small numbers: exact in a float)
        y_ns = float((int(arrival_ns) - arrival0) - (int(device_ns) - device0))
        self._n += 1
        self._sx += x_s
        self._sy += y_ns
        self._sxx += x_s * x_s
        self._sxy += x_s * y_ns
        self._span_s = max(self._span_s, abs(x_s))
        if self._span_s >= MIN_DRIFT_SPAN_S:
            variance = self._n * self._sxx - self._sx * self._sx
            if variance > 0:
                slope_ns_per_s = (self._n * self._sxy - self._sx * self._sy) / variance
                self.drift_ppm = max(-MAX_DRIFT_PPM, min(MAX_DRIFT_PPM, slope_ns_per_s * 1e-3))
        self._samples.append((x_s, y_ns))
        drift_ns_per_s = self.drift_ppm * 1e3
        envelope_ns = min(y - drift_ns_per_s * x for x, y in self._samples)
        relative_ns = envelope_ns + drift_ns_per_s * x_s
        capture_ns = int(device_ns) + (arrival0 - device0) + round(relative_ns)
        capture_ns = min(capture_ns, int(arrival_ns))
        timing = CameraTiming(
            clock=self.clock,
            arrival_time_ns=int(arrival_ns),
            device_time_ns=int(device_ns),
            offset_ns=capture_ns - int(device_ns),
            drift_ppm=self.drift_ppm,
            residual_ns=int(arrival_ns) - capture_ns,
        )
        return capture_ns, timing


def arrival_timing(arrival_ns: int) -> CameraTiming:
    """The timing of a frame whose device gave no timestamp: its arrival time."""
    return CameraTiming(clock=CLOCK_ARRIVAL, arrival_time_ns=int(arrival_ns))
