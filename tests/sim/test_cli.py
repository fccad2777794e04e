"""`visclab sim preview` and `visclab sim calibrate`."""

from __future__ import annotations

import re
import subprocess
import sys

import cv2

from visclab.sim.class_overlap import OVERLAP_ZONES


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
    assert "where the classification classes meet" in result.stdout
    for zone in OVERLAP_ZONES[:2]:  # dish soap's row wraps its fluid name
        row = (
            rf"{zone.fluid}\s*│\s*{zone.low_cp:g}–{zone.high_cp:g}\s*│\s*"
            rf"{zone.share_of_draws:.0%}"
        )
        found = re.search(row + r".*│\s*(\d+\.\d\d)\s*│", result.stdout)
        assert found and 0.5 < float(found.group(1)) < 4.0, row  # d′ measured at the edge


def test_calibrate_refuses_a_missing_folder(tmp_path):
    result = _visclab("sim", "calibrate", str(tmp_path / "absent"))
    assert result.returncode == 1 and "not found" in result.stderr


def test_preview_refuses_out_of_range_inputs_as_usage_errors(tmp_path):
    out = tmp_path / "p.png"
    for option, value in (
        ("--seed", "-1"),
        ("--seed", str(2**32)),
        ("--repetition", "-5"),
        ("--push-duration", "1e300"),
        ("--push-duration", "nan"),
        ("--push-duration", "0"),
    ):
        result = _visclab("sim", "preview", "--out", str(out), option, value)
        assert result.returncode == 2, (option, value, result.stderr)
        assert "Traceback" not in result.stderr and not out.exists()


def test_preview_refuses_a_name_that_is_not_an_image_before_rendering(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("keep me")
    for out, message in (
        (readme, "use a .png or .jpg file name"),
        (tmp_path / "x.md", "use a .png or .jpg file name"),
        (tmp_path, "use a .png or .jpg file name"),
    ):
        result = _visclab("sim", "preview", "--out", str(out))
        assert result.returncode == 1 and message in result.stderr, result.stderr
        assert "Traceback" not in result.stderr
    (tmp_path / "dir.png").mkdir()
    result = _visclab("sim", "preview", "--out", str(tmp_path / "dir.png"))
    assert result.returncode == 1 and "is a folder" in result.stderr
    assert readme.read_text() == "keep me" and not (tmp_path / "x.md").exists()


def test_preview_on_a_full_disk_keeps_the_old_file_and_says_disk_full(small_disk, fill_disk):
    disk = small_disk(1 << 20)
    old = disk / "p.png"
    old.write_text("important")
    fill_disk(disk)
    result = _visclab("sim", "preview", "--out", str(old), "--resolution", "160x120", "--force")
    assert result.returncode == 1, result.stderr
    assert "disk full" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert old.read_text() == "important"
    assert sorted(p.name for p in disk.iterdir()) == ["filler", "p.png"]


def test_preview_to_a_read_only_folder_says_read_only(small_disk, read_only):
    disk = read_only(small_disk(1 << 20))
    result = _visclab("sim", "preview", "--out", str(disk / "p.png"), "--resolution", "160x120")
    assert result.returncode == 1 and "read-only" in result.stderr, result.stderr
    assert ".png or .jpg" not in result.stderr


def test_preview_refuses_a_glycerol_percent_that_is_not_a_number_verbatim(tmp_path):
    result = _visclab("sim", "preview", "--fluid", "glycerol:abc", "--out", str(tmp_path / "g.png"))
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert "glycerol:abc: 'abc' is not a percent" in result.stderr  # no emoji for ":abc:"


def test_preview_never_writes_over_an_existing_image_without_force(tmp_path):
    """Issue 38 item 4: ``sim preview --out existing.png`` replaced the user's file."""
    out = tmp_path / "mine.png"
    out.write_bytes(b"the user's own picture")
    refused = _visclab("sim", "preview", "--out", str(out), "--resolution", "160x120")
    assert refused.returncode == 1, refused.stderr
    assert f"{out} already exists; pass --force" in refused.stderr
    assert "Traceback" not in refused.stderr
    assert out.read_bytes() == b"the user's own picture"
    forced = _visclab("sim", "preview", "--out", str(out), "--resolution", "160x120", "--force")
    assert forced.returncode == 0, forced.stderr
    assert cv2.imread(str(out)).shape == (3 * 120, 2 * 160, 3)
