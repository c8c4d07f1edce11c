"""``python -m omniexp.inspect_run``: a trained run's greedy episode with Q values."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import TINY, run_cli

from omniexp.config import register_resolvers
from omniexp.inspect_run import inspect_run, main

#: End-to-end: every test runs the command line in a subprocess.
pytestmark = pytest.mark.slow


def test_inspect_rolls_out_the_checkpointed_policy(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = run_cli(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    register_resolvers()
    rows = inspect_run(run_dir, steps=6, every=2)
    assert rows[0]["q_action_spread_at_start"] >= 0  # type: ignore[operator]
    assert [r["step"] for r in rows[1:]] == [0, 2, 4]
    assert set(rows[1]["terms"]) == {  # type: ignore[arg-type]
        "collision",
        "out_of_map",
        "target_region",
        "orientation",
        "orientation_change",
        "distance",
    }
    assert main([str(tmp_path / "missing")]) == 2
