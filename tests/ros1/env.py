"""Put the ROS 1 stand-in, the generated messages and the vendored frankapy on the path."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENDOR = HERE.parents[2] / "shared" / "vendor"
FRANKAPY = VENDOR / "frankapy"
MESSAGE_PACKAGES = (
    VENDOR / "franka-interface-msgs",
    VENDOR / "franka_ros" / "franka_gripper",
    *sorted((HERE / "msg_defs").iterdir()),
)


def missing() -> str | None:
    """Why the real frankapy cannot run here, or None."""
    if not (FRANKAPY / "frankapy" / "franka_arm.py").is_file():
        return f"../shared/vendor is absent ({FRANKAPY} not found)"
    for module in ("autolab_core", "quaternion", "numba"):
        try:
            __import__(module)
        except ImportError as error:
            return f"frankapy's dependency {module} is not installed ({error}): make setup"
    return None


def activate() -> None:
    """Make ``import frankapy`` the vendored package over the stand-in transport."""
    for path in (str(HERE / "standin"), str(FRANKAPY), str(HERE)):
        if path not in sys.path:
            sys.path.insert(0, path)
    import msggen

    msggen.install(MESSAGE_PACKAGES)
