"""``trainer.final_policy``: report the last policy, or the best greedy evaluation's."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_trainer import compose_tiny, run_tiny

from omniexp.build import ConfigError, make_trainer
from omniexp.train.selection import selection_score


def _evaluations(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "evaluations.jsonl").read_text().splitlines()]


def test_best_reports_the_best_evaluated_policy_and_keeps_the_last(tmp_path: Path) -> None:
    metrics = run_tiny(tmp_path, "trainer.final_policy=best", "trainer.eval_interval=50")
    evals = _evaluations(tmp_path)
    assert [e["step"] for e in evals] == [50, 100, 150, 200, 250, 300]
    scores = [selection_score(e) for e in evals]
    chosen = evals[int(np.argmin(scores))]
    assert metrics["selected_step"] == chosen["step"]
    # the env and the policy are deterministic: re-running the stored actor repeats its episode
    assert metrics["final_position_error"] == chosen["final_position_error"]
    assert metrics["orientation_error_deg"] == chosen["orientation_error_deg"]
    assert metrics["last_final_position_error"] == evals[-1]["final_position_error"]
    path = np.load(tmp_path / "final_path.npy")
    target = compose_tiny().env.target
    assert math.hypot(path[-1, 0] - target[0], path[-1, 1] - target[1]) == pytest.approx(
        metrics["final_position_error"]
    )
    assert json.loads((tmp_path / "metrics.json").read_text())["selected_step"] == chosen["step"]


def test_last_is_the_default_and_adds_no_keys(tmp_path: Path) -> None:
    metrics = run_tiny(tmp_path)
    assert "selected_step" not in metrics and "last_final_position_error" not in metrics
    assert metrics["final_position_error"] == _evaluations(tmp_path)[-1]["final_position_error"]


def test_selection_score_prefers_safe_precise_episodes() -> None:
    base = {"collision": False, "out_of_map": False}
    near = selection_score({**base, "final_position_error": 0.01, "orientation_error_deg": 1.0})
    far = selection_score({**base, "final_position_error": 0.05, "orientation_error_deg": 0.0})
    crashed = selection_score(
        {**base, "collision": True, "final_position_error": 0.0, "orientation_error_deg": 0.0}
    )
    assert near < far < crashed == math.inf


def test_unknown_final_policy_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"trainer\.final_policy: must be one of last, best"):
        make_trainer(compose_tiny("trainer.final_policy=worst"), tmp_path)
