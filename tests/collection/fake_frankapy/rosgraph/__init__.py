"""Fake ``rosgraph``: ``Master(caller_id).getSystemState()`` over the fake Control PC.

The real call is an XML-RPC request to ``ROS_MASTER_URI``; with no master it raises a
``socket.error`` (``ConnectionRefusedError``).
"""

from __future__ import annotations

from typing import Any

import fake_control_pc


class Master:
    def __init__(self, caller_id: str) -> None:
        self.caller_id = caller_id

    def getSystemState(self) -> list[list[list[Any]]]:
        pc = fake_control_pc.PC
        if not pc.config["master_up"]:
            raise ConnectionRefusedError(111, "Connection refused")
        topics, services = pc.graph()
        return [
            [[t, ["/control_pc"]] for t in topics],
            [],
            [[s, ["/control_pc"]] for s in services],
        ]

    def getUri(self) -> str:
        self.getSystemState()
        return "http://control-pc:11311/"
