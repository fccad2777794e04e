"""A stand-in for roslib: ``load_manifest`` is a no-op for catkin packages (ros/ros
roslib ``launcher.py`` load_manifest returns at once outside rosbuild)."""


def load_manifest(package_name: str, bootstrap_version: str = "0.7") -> None:
    return None


def is_interactive() -> bool:
    return False
