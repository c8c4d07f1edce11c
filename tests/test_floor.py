"""``python -m omniexp.floor``: the reference controller as a run the report can read."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

#: End-to-end: every test runs the command line in a subprocess.
pytestmark = pytest.mark.slow


def test_floor_writes_a_run_folder_that_reaches_the_pose(tmp_path: Path) -> None:
    run_dir = tmp_path / "floor"
    proc = subprocess.run(
        [sys.executable, "-m", "omniexp.floor", f"hydra.run.dir={run_dir}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["controller"] == "reference"
    assert metrics["final_position_error"] < 0.01
    assert metrics["orientation_error_deg"] < 1.0
    assert not metrics["collision"]
    assert json.loads((run_dir / "status.json").read_text())["status"] == "ok"
    assert (run_dir / "layout.json").exists() and (run_dir / "final_path.npy").exists()
    assert (run_dir / ".hydra" / "config.yaml").exists()


def test_floor_rejects_bad_input_with_one_line(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "omniexp.floor", "env.d0=-1", f"hydra.run.dir={tmp_path / 'x'}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("error: env.d0")
    assert not (tmp_path / "x" / "metrics.json").exists()
