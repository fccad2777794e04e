"""``visclab robot check --robot frankapy`` against the fake Control PC."""

from __future__ import annotations

import signal
import sys

import pytest
from typer.testing import CliRunner

from visclab.cli import app, main


def test_robot_check_reports_and_never_moves_the_arm(fake_frankapy) -> None:
    previous = signal.getsignal(signal.SIGINT)
    result = CliRunner().invoke(app, ["robot", "check", "--robot", "frankapy"])
    assert result.exit_code == 0, result.output
    assert "connected" in result.output
    assert "distinct states" in result.output
    assert "gripper opened to 80.0 mm" in result.output
    assert "gripper closed to 50.0 mm (holds something)" in result.output
    arm = fake_frankapy.INSTANCES[-1]
    assert not any(name in ("goto_pose", "reset_joints") for name, _ in arm.calls)
    assert signal.getsignal(signal.SIGINT) is previous


def test_robot_check_names_the_missing_control_pc_piece(
    fake_frankapy, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    fake_frankapy.fake_control_pc.PC.config["gripper_node_up"] = False
    monkeypatch.setattr(sys, "argv", ["visclab", "robot", "check", "--timeout-s", "0.3"])
    with pytest.raises(SystemExit) as caught:
        main()
    assert caught.value.code != 0
    err = capsys.readouterr().err
    assert "franka_gripper node" in err and "old_gripper=0" in err
    assert "Traceback" not in err
