"""Where the clip starts: the end of the push, from the measured robot state.

The push has ended when the measured end-effector speed, having risen above
``push_speed_threshold_m_s`` after ``push_start``, falls below it and stays below for
``push_still_s``. Without usable state the ``push_end`` event is used; with neither the
log cannot be trimmed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visclab.formats.build_config import ProcessingConfig
from visclab.formats.log_schema import EVENT_PUSH_END, EVENT_PUSH_START, RobotStateArrays
from visclab.processing.errors import ProcessingError


@dataclass(frozen=True)
class PushEnd:
    time_ns: int
    method: str  # "robot_state" or "event"


def push_end_from_state(
    state: RobotStateArrays, push_start_ns: int | None, config: ProcessingConfig
) -> int | None:
    """Time the ee speed falls and stays below the threshold after moving, or None."""
    if len(state) < 3:
        return None
    times = state.time_ns
    speed = state.ee_speed_m_s()
    fast = speed > config.push_speed_threshold_m_s
    start = 0 if push_start_ns is None else int(np.searchsorted(times, push_start_ns))
    moving = np.flatnonzero(fast[start:])
    if moving.size == 0:
        return None
    still_ns = int(config.push_still_s * 1e9)
    # Candidate ends: each sample where the speed drops below the threshold after moving.
    first_moving = start + int(moving[0])
    slow_after = np.flatnonzero(~fast[first_moving:]) + first_moving
    fast_positions = np.flatnonzero(fast)
    for index in slow_after:
        if index > 0 and not fast[index - 1]:
            continue  # not the sample where the speed fell
        later_fast = fast_positions[np.searchsorted(fast_positions, index) :]
        until_ns = times[later_fast[0]] if later_fast.size else None
        if until_ns is None:
            if times[-1] - times[index] >= still_ns:
                return int(times[index])
            return None
        if until_ns - times[index] >= still_ns:
            return int(times[index])
    return None


def motion_resumes_ns(
    state: RobotStateArrays, after_ns: int, config: ProcessingConfig
) -> int | None:
    """First time after ``after_ns`` the measured ee speed exceeds the threshold again."""
    if len(state) < 3:
        return None
    times = state.time_ns
    fast = state.ee_speed_m_s() > config.push_speed_threshold_m_s
    later = np.flatnonzero(fast & (times > after_ns))
    return int(times[later[0]]) if later.size else None


def find_push_end(
    state: RobotStateArrays, events: dict[str, int], config: ProcessingConfig, source: str
) -> PushEnd:
    """The push end from state (preferred) or the ``push_end`` event.

    Raises:
        ProcessingError: neither the state nor the events show where the push ended.
    """
    from_state = push_end_from_state(state, events.get(EVENT_PUSH_START), config)
    if from_state is not None:
        return PushEnd(from_state, "robot_state")
    if EVENT_PUSH_END in events:
        return PushEnd(events[EVENT_PUSH_END], "event")
    raise ProcessingError(
        f"{source}: no push found (the end-effector speed never rose above "
        f"{config.push_speed_threshold_m_s} m/s and settled for {config.push_still_s} s, "
        "and there is no push_end event); was the push recorded?"
    )
