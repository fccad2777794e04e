"""`visclab sim preview` and `visclab sim calibrate`."""

from __future__ import annotations

import subprocess
import sys

import cv2


def _visclab(*args: str) -> subprocess.CompletedProcess[str]:
    code = "import sys; from visclab.cli import main; sys.argv = ['visclab', *sys.argv[1:]]; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120
    )


def test_preview_writes_a_contact_sheet(tmp_path):
    out = tmp_path / "sheet.png"
    result = _visclab(
        "sim",
        "preview",
        "--out",
        str(out),
        "--fluid",
        "glycerol:70",
        "--resolution",
        "160x120",
        "--mask",
    )
    assert result.returncode == 0, result.stderr
    sheet = cv2.imread(str(out))
    assert sheet.shape == (3 * 120, 2 * 2 * 160, 3)
    assert "grasped True" in result.stdout


def test_preview_reports_a_dropped_bottle_and_bad_arguments(tmp_path):
    weak = _visclab(
        "sim",
        "preview",
        "--out",
        str(tmp_path / "w.png"),
        "--resolution",
        "160x120",
        "--grasp-force",
        "5",
    )
    assert weak.returncode == 0, weak.stderr
    assert "grasped False" in weak.stdout
    bad = _visclab("sim", "preview", "--resolution", "big")
    assert bad.returncode == 1 and "WIDTHxHEIGHT" in bad.stderr
    assert "Traceback" not in bad.stderr
    missing = _visclab("sim", "preview", "--out", str(tmp_path / "no" / "x.png"))
    assert missing.returncode == 1 and "does not exist" in missing.stderr


def test_calibrate_prints_the_comparison(mask_videos_dir):
    result = _visclab("sim", "calibrate", str(mask_videos_dir))
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("pass") == 5 and "FAIL" not in result.stdout
    assert result.stdout.count(" ok ") == 5 and "OFF" not in result.stdout
    assert "glycerol" in result.stdout


def test_calibrate_refuses_a_missing_folder(tmp_path):
    result = _visclab("sim", "calibrate", str(tmp_path / "absent"))
    assert result.returncode == 1 and "not found" in result.stderr
