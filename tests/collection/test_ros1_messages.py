"""The stand-in's message classes are what the vendored definitions say."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROS1 = Path(__file__).resolve().parents[1] / "ros1"


@pytest.fixture
def msggen():
    sys.path.insert(0, str(ROS1))
    import env

    if not env.VENDOR.is_dir():
        pytest.skip(f"../shared/vendor is absent ({env.VENDOR})")
    env.activate()
    import msggen

    return msggen


def test_comments_constants_and_arrays_parse_as_genmsg_reads_them(msggen) -> None:
    fields, constants = msggen._parse(
        "# a = b, a comment\nfloat64[3] x # y = z\nuint8[] data\nHeader header\n"
        "uint8 K=3 # three\nstring S=a # not a comment\n",
        "pkg",
    )
    assert fields == [
        ("float64", "x", 3),
        ("uint8", "data", -1),
        ("std_msgs/Header", "header", None),
    ]
    assert constants == {"K": 3, "S": "a # not a comment"}


def test_every_vendored_definition_generates_with_its_fields_in_order(msggen) -> None:
    import env
    from franka_interface_msgs.msg import ExecuteSkillGoal, RobotState

    text = (env.VENDOR / "franka-interface-msgs" / "msg" / "RobotState.msg").read_text()
    names = [
        line.split()[1]
        for line in (raw.split("#", 1)[0].strip() for raw in text.splitlines())
        if line and "=" not in line
    ]
    assert list(RobotState.__slots__) == names
    state = RobotState()
    assert len(state.O_T_EE) == 16 and state.robot_mode == 0 and state.ROBOT_MODE_REFLEX == 4
    assert ExecuteSkillGoal().trajectory_generator_param_data == []
    for package in env.MESSAGE_PACKAGES:
        for path in (package / "msg").glob("*.msg"):
            assert msggen.message_class(f"{package.name.replace('-', '_')}/{path.stem}")
