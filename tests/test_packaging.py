"""A non-editable install, used from outside the checkout: stock protocols ship with it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_installed_package_runs_demo_help_and_a_smoke_recording_by_name(tmp_path: Path) -> None:
    target = tmp_path / "site"
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(REPO),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert build.returncode == 0, build.stderr
    assert (target / "visclab" / "protocols" / "smoke.yaml").is_file()
    assert (target / "visclab" / "robot_model" / "panda.urdf").is_file()
    assert not (target / "visclab" / "protocols").is_symlink()
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "COLUMNS": "120"}

    def visclab(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-c", "from visclab.cli import main; main()", *args],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=work,
            env=env,
        )

    where = subprocess.run(
        [sys.executable, "-c", "import visclab; print(visclab.__file__)"],
        capture_output=True,
        text=True,
        cwd=work,
        env=env,
    )
    assert where.stdout.startswith(str(target)), where.stdout
    assert visclab("demo", "--help").returncode == 0
    listed = visclab("protocols")
    assert listed.returncode == 0 and "smoke" in listed.stdout and str(target) in listed.stdout
    assert visclab("protocols", "smoke", "--out", ".").returncode == 0
    assert (work / "smoke.yaml").is_file()
    help_text = visclab("record", "--help")
    assert help_text.returncode == 0 and "docs/" not in help_text.stdout  # not in the wheel
    missing = visclab("record", "protocols/smoke.yaml", "--fast", "--yes")  # no checkout here
    message = " ".join(missing.stderr.split())  # the console wraps long lines
    assert missing.returncode == 1 and "Traceback" not in message
    assert "visclab record smoke" in message and "such as protocols/" not in message
    record = visclab(
        "record",
        "smoke",  # the stock protocol by name
        "--fast",
        "--yes",
        "--resolution",
        "160x120",
        "--only",
        "water",
        "--repetitions",
        "1",
        "--out",
        "s",
        "--session-id",
        "pkg",
    )
    assert record.returncode == 0, record.stdout + record.stderr
    assert (work / "s" / "pkg" / "episodes" / "water_000.mcap").is_file()
