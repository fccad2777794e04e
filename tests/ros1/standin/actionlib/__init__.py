"""A stand-in for actionlib's simple client and server over the stand-in master.

Rules cite ros/actionlib at ``3558eb3``: ``actionlib/src/actionlib/simple_action_client.py``
and ``simple_action_server.py``. A server advertises ``<ns>/status`` (and goal, cancel,
result, feedback), which is what ``rosgraph`` shows of it; a client's zero timeout waits
forever (simple_action_client.py:61-66, 121-123).
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from typing import Any

import rospy

PENDING, ACTIVE, PREEMPTED, SUCCEEDED, ABORTED, REJECTED, PREEMPTING, RECALLING, RECALLED, LOST = (
    range(10)
)
_TOPICS = ("status", "goal", "cancel", "result", "feedback")
_ids = itertools.count(1)


class SimpleGoalState:
    PENDING, ACTIVE, DONE = 0, 1, 2


class _Goal:
    """One goal as both ends see it (the goal handle)."""

    def __init__(self, goal: Any, feedback_cb: Callable[[Any], None] | None) -> None:
        self.id = next(_ids)
        self.goal = goal
        self.feedback_cb = feedback_cb
        self.status = PENDING
        self.result: Any = None
        self.preempt_requested = threading.Event()
        self.done = threading.Event()

    def finish(self, status: int, result: Any) -> None:
        self.status, self.result = status, result
        self.done.set()


class _Servers:
    def __init__(self) -> None:
        self.by_ns: dict[str, SimpleActionServer] = {}
        self.lock = threading.Lock()


_SERVERS = _Servers()


def _server(ns: str) -> SimpleActionServer | None:
    with _SERVERS.lock:
        server = _SERVERS.by_ns.get(ns)
    if server is None or f"{ns}/status" not in rospy.MASTER.publishers:
        return None
    if not rospy.MASTER.publishers[f"{ns}/status"]:
        return None
    return server


class SimpleActionClient:
    def __init__(self, ns: str, action_spec: type) -> None:
        self.ns = ns
        self.action_spec = action_spec
        self._goal: _Goal | None = None
        self._node = rospy._require_node()

    def wait_for_server(self, timeout: Any = None) -> bool:
        """True once the server is up; a zero timeout waits forever (:61-66)."""
        seconds = 0.0 if timeout is None else timeout.to_sec()
        deadline = time.monotonic() + seconds
        while _server(self.ns) is None:
            if rospy.is_shutdown():
                return False
            if seconds > 0 and time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def send_goal(
        self,
        goal: Any,
        done_cb: Callable[..., None] | None = None,
        active_cb: Callable[[], None] | None = None,
        feedback_cb: Callable[[Any], None] | None = None,
    ) -> None:
        """Sends the goal; a goal sent to no server is simply lost (status LOST)."""
        handle = _Goal(goal, feedback_cb)
        self._goal = handle
        server = _server(self.ns)
        if server is None:
            handle.status = LOST
            return
        server._accept(handle)

    def wait_for_result(self, timeout: Any = None) -> bool:
        """True once the goal is done; a zero timeout waits forever (:121-144)."""
        goal = self._goal
        if goal is None:
            return False  # "Called wait_for_result when no goal exists"
        seconds = 0.0 if timeout is None else timeout.to_sec()
        if seconds > 0:
            return goal.done.wait(seconds)
        while not goal.done.wait(0.01):
            if rospy.is_shutdown():
                return False
        return True

    def get_result(self) -> Any:
        return None if self._goal is None else self._goal.result

    def get_state(self) -> int:
        if self._goal is None:
            return LOST
        return self._goal.status

    def cancel_goal(self) -> None:
        if self._goal is not None:
            self._goal.preempt_requested.set()

    def cancel_all_goals(self) -> None:
        self.cancel_goal()


class SimpleActionServer:
    """``execute_cb`` runs each goal on the server's own thread; a new goal preempts the
    running one (simple_action_server.py: the "next goal" pre-empts the current)."""

    def __init__(
        self,
        ns: str,
        action_spec: type,
        execute_cb: Callable[[Any], None],
        auto_start: bool = True,
        node: str | None = None,
    ) -> None:
        self.ns = ns
        self.action_spec = action_spec
        self._execute_cb = execute_cb
        self._node = node if node is not None else rospy._require_node()
        self._current: _Goal | None = None
        self._lock = threading.Lock()
        self._pending: list[_Goal] = []
        self._wake = threading.Event()
        self._stopped = threading.Event()
        if auto_start:
            self.start()

    def start(self) -> None:
        with _SERVERS.lock:
            _SERVERS.by_ns[self.ns] = self
        for topic in _TOPICS:
            rospy.MASTER.advertise(f"{self.ns}/{topic}", self._node)
        threading.Thread(target=self._run, daemon=True, name=f"action{self.ns}").start()

    def stop(self) -> None:
        with _SERVERS.lock:
            if _SERVERS.by_ns.get(self.ns) is self:
                del _SERVERS.by_ns[self.ns]
        self._stopped.set()
        self._wake.set()
        for topic in _TOPICS:
            rospy.MASTER.unadvertise(f"{self.ns}/{topic}", self._node)

    def _accept(self, goal: _Goal) -> None:
        with self._lock:
            if self._current is not None:
                self._current.preempt_requested.set()
            self._pending.append(goal)
        self._wake.set()

    def _run(self) -> None:
        while not self._stopped.is_set():
            self._wake.wait(0.05)
            with self._lock:
                self._wake.clear()
                if not self._pending:
                    continue
                goal = self._pending.pop(0)
                self._current = goal
            goal.status = ACTIVE
            try:
                self._execute_cb(goal.goal)
            finally:
                if not goal.done.is_set():  # the callback set no terminal state
                    goal.finish(ABORTED, None)
                with self._lock:
                    self._current = None

    # -- what execute_cb calls ----------------------------------------------------------

    def is_preempt_requested(self) -> bool:
        goal = self._current
        return goal is not None and goal.preempt_requested.is_set()

    def is_active(self) -> bool:
        return self._current is not None

    def publish_feedback(self, feedback: Any) -> None:
        goal = self._current
        if goal is not None and goal.feedback_cb is not None:
            goal.feedback_cb(feedback)

    def set_succeeded(self, result: Any = None, text: str = "") -> None:
        self._finish(SUCCEEDED, result)

    def set_preempted(self, result: Any = None, text: str = "") -> None:
        self._finish(PREEMPTED, result)

    def set_aborted(self, result: Any = None, text: str = "") -> None:
        self._finish(ABORTED, result)

    def _finish(self, status: int, result: Any) -> None:
        goal = self._current
        if goal is not None:
            goal.finish(status, result)


class GoalStatus:
    PENDING, ACTIVE, PREEMPTED, SUCCEEDED, ABORTED = PENDING, ACTIVE, PREEMPTED, SUCCEEDED, ABORTED
    REJECTED, PREEMPTING, RECALLING, RECALLED, LOST = (
        REJECTED,
        PREEMPTING,
        RECALLING,
        RECALLED,
        LOST,
    )
