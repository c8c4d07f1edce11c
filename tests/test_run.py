"""End-to-end: ``python -m omniexp.run`` writes every file a run promises."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import TINY, run_cli

#: End-to-end: every test runs the command line in a subprocess.
pytestmark = pytest.mark.slow

METRIC_KEYS = {
    "final_position_error",
    "min_distance",
    "orientation_error_deg",
    "success",
    "collision",
    "out_of_map",
    "episode_length",
    "path_length",
    "wheel_speed_change",
    "return",
    "wall_time_s",
    "steps_per_second",
    "code_version",
}


def test_single_run_writes_all_outputs(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = run_cli(*TINY, "trainer.eval_images=true", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics.keys() >= METRIC_KEYS
    assert metrics["env_steps"] == 300
    assert json.loads((run_dir / "status.json").read_text())["status"] == "ok"
    layout = json.loads((run_dir / "layout.json").read_text())
    assert len(layout["obstacles"]) == 4
    assert (run_dir / ".hydra" / "config.yaml").exists()
    assert "${" not in (run_dir / "resolved_config.yaml").read_text()  # every value resolved
    assert (run_dir / "checkpoints" / "last.pt").exists()
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    assert len((run_dir / "evaluations.jsonl").read_text().splitlines()) == 2
    assert not list(tmp_path.glob("outputs"))  # nothing written to the cwd
