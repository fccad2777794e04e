"""A stand-in for rosgraph's master client over the stand-in master (ros_comm@845f746:
tools/rosgraph/src/rosgraph/masterapi.py: ``Master(caller_id).getSystemState()`` returns
[publishers, subscribers, services] and raises a socket error when no master answers)."""

from __future__ import annotations

from typing import Any

import rospy


class Master:
    def __init__(self, caller_id: str, master_uri: str | None = None) -> None:
        self.caller_id = caller_id

    def getSystemState(self) -> list[list[Any]]:
        return rospy.MASTER.system_state()

    def is_online(self) -> bool:
        return rospy.MASTER.running
