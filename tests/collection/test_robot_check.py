"""``visclab robot check --robot frankapy`` against the real frankapy and the simulated
Control PC."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from visclab.cli import app, main

LAUNCHER = Path(__file__).resolve().parents[1] / "ros1" / "run_with_control_pc.py"


def _arm_skills(control_pc) -> list[str]:
    return [skill.description for skill in control_pc.skills]


def test_robot_check_reports_and_never_moves_the_arm(control_pc) -> None:
    previous = signal.getsignal(signal.SIGINT)
    result = CliRunner().invoke(app, ["robot", "check", "--robot", "frankapy"])
    assert result.exit_code == 0, result.output
    assert "connected" in result.output
    assert "distinct states" in result.output
    assert "gripper opened to 80.0 mm" in result.output
    assert "gripper closed to 60.0 mm (holds something)" in result.output
    assert "the arm was not moved" in result.output
    assert _arm_skills(control_pc) == []
    assert signal.getsignal(signal.SIGINT) is previous


def test_robot_check_move_test_moves_up_and_back(control_pc) -> None:
    result = CliRunner().invoke(app, ["robot", "check", "--robot", "frankapy", "--move-test"])
    assert result.exit_code == 0, result.output
    assert "moved up: +10" in result.output or "moved up: +9" in result.output
    assert "moved back: -" in result.output
    assert _arm_skills(control_pc) == ["GoToPose", "GoToPose"]


def test_robot_check_names_the_missing_control_pc_piece(
    control_pc, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    for server in control_pc.gripper_servers.values():
        server.stop()
    import rospy

    rospy.MASTER.drop_node("/franka_gripper_1")
    monkeypatch.setattr(sys, "argv", ["visclab", "robot", "check", "--timeout-s", "0.3"])
    with pytest.raises(SystemExit) as caught:
        main()
    assert caught.value.code != 0
    err = capsys.readouterr().err
    assert "franka_gripper node" in err and "old_gripper=0" in err
    assert "Traceback" not in err


def test_the_launcher_runs_the_cli_beside_the_control_pc(control_pc) -> None:
    done = subprocess.run(
        [sys.executable, str(LAUNCHER), "robot", "check", "--robot", "frankapy", "--move-test"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "moved back" in done.stdout
