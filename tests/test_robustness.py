"""``python -m omniexp.robustness``: a trained policy driven from random start poses."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import TINY, run_cli

from omniexp.config import register_resolvers
from omniexp.robustness import main, robustness

#: End-to-end: every test runs the command line in a subprocess.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny run that keeps its best evaluated policy (trainer.final_policy=best)."""
    tmp = tmp_path_factory.mktemp("robust")
    run_dir = tmp / "run"
    proc = run_cli(*TINY, "trainer.final_policy=best", f"hydra.run.dir={run_dir}", cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-2000:]
    register_resolvers()
    return run_dir


def test_episodes_start_from_seeded_random_poses(trained: Path) -> None:
    summary = robustness(trained, starts=3, which="best", seed=7)
    starts = [tuple(e["start"]) for e in summary["episodes"]]
    assert len(set(starts)) == 3 and (2.0, 2.0, 0.0) not in starts  # not env.start
    assert robustness(trained, starts=3, which="best", seed=7) == summary  # seeded: the same
    assert robustness(trained, starts=3, which="best", seed=8)["episodes"][0]["start"] != list(
        starts[0]
    )
    for key in ("pose_reached", "within_goal", "collision_or_out"):
        assert 0.0 <= summary[key] <= 1.0


def test_cli_writes_robustness_json_per_run(trained: Path, capsys: pytest.CaptureFixture) -> None:
    assert main([str(trained), "--starts", "2", "--policy", "last"]) == 0
    written = json.loads((trained / "robustness.json").read_text())
    assert written["policy"] == "last" and len(written["episodes"]) == 2
    assert "mean over 1 runs" in capsys.readouterr().out


def test_bad_input_is_one_line_and_exit_2(
    trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert main([str(trained), "--starts", "0"]) == 2
    assert "--starts" in capsys.readouterr().err
    assert main([str(trained), "--policy", "worst"]) == 2
    assert "best|last" in capsys.readouterr().err
    assert main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1


def test_best_needs_a_best_policy_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run_dir = tmp_path / "run"
    proc = run_cli(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    register_resolvers()
    assert main([str(run_dir)]) == 2
    assert "--policy last" in capsys.readouterr().err
    assert not (run_dir / "robustness.json").exists()
