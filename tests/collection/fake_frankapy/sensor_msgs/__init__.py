"""Fake ``sensor_msgs`` (only ``msg.JointState``)."""
