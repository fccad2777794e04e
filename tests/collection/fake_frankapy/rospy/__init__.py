"""Fake ``rospy``: the calls frankapy and visclab's backend make, over the fake Control PC.

* ``init_node`` may be called once per process (rospy raises on a second call with
  another name); frankapy calls it with ``disable_signals=True`` when ``init_node`` is true
  (``FrankaArm.__init__``, just before the SIGINT handler of ``franka_arm.py:115``).
* ``wait_for_service`` blocks with no timeout while the service is absent, as rospy does
  when none is given (``franka_arm.py:117``); here it gives up after 3 s so that a test
  that would hang fails instead.
* ``Subscriber`` callbacks run on the fake publisher's thread, as rospy's run on its own.
"""

from __future__ import annotations

import time
from typing import Any

import fake_control_pc

INFO = 2
NODE: dict[str, Any] = {"name": None, "init_calls": []}


class ROSException(Exception):
    pass


def init_node(
    name: str, anonymous: bool = False, log_level: int = INFO, disable_signals: bool = False
) -> None:
    NODE["init_calls"].append({"name": name, "disable_signals": disable_signals})
    if NODE["name"] is not None and NODE["name"] != name:
        raise ROSException(
            f"rospy.init_node() has already been called with different arguments: {NODE['name']}"
        )
    NODE["name"] = name


def is_shutdown() -> bool:
    return False


def _services() -> list[str]:
    pc = fake_control_pc.PC
    return pc.graph()[1] if pc.config["master_up"] else []


def wait_for_service(service: str, timeout: float | None = None) -> None:
    deadline = time.monotonic() + (3.0 if timeout is None else timeout)
    while service not in _services():
        if time.monotonic() > deadline:
            if timeout is None:
                raise RuntimeError(f"fake rospy: wait_for_service({service!r}) would block forever")
            raise ROSException(f"timeout exceeded while waiting for service {service}")
        time.sleep(0.01)


class Subscriber:
    def __init__(
        self, name: str, data_class: type, callback: Any = None, queue_size: int | None = None
    ) -> None:
        self.name = name
        self.callback = callback
        fake_control_pc.PC.subscribers.setdefault(name, []).append(callback)
        fake_control_pc.PC.start_publishing()

    def unregister(self) -> None:
        callbacks = fake_control_pc.PC.subscribers.get(self.name, [])
        if self.callback in callbacks:
            callbacks.remove(self.callback)


class Duration:
    def __init__(self, secs: float = 0.0) -> None:
        self.secs = secs

    @classmethod
    def from_sec(cls, secs: float) -> Duration:
        return cls(secs)


class Time:
    @staticmethod
    def now() -> float:
        return time.time()
