"""Run a ``visclab`` command in this process beside the simulated Control PC.

Usage: ``python tests/ros1/run_with_control_pc.py robot check --robot frankapy --move-test``
(from a checkout with ``../shared/vendor`` beside it). The ROS master, the Control PC and
the real frankapy all live in this process: the stand-in transport has no network.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import env


def main() -> None:
    reason = env.missing()
    if reason is not None:
        sys.exit(f"cannot run the simulated Control PC: {reason}")
    env.activate()
    import rospy
    from control_pc import LOADED_STALE_STATE_S, ControlPC

    rospy.MASTER.running = True
    from visclab.collection import frankapy_backend

    # This Control PC is Python threads beside the command (control_pc.LOADED_STALE_STATE_S).
    frankapy_backend.STALE_STATE_S = LOADED_STALE_STATE_S
    pc = ControlPC().start()
    sys.argv = ["visclab", *sys.argv[1:]]
    from visclab.cli import main as visclab_main

    try:
        visclab_main()
    finally:
        pc.shutdown()


if __name__ == "__main__":
    main()
