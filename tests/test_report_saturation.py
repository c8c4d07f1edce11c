"""``python -m omniexp.report.saturation``: how deep the actor's outputs sit in its tanh and how
much critic gradient passes there."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_report_stalls import ANY_POSE
from test_trainer import run_tiny

from omniexp.report import saturation


def test_shares_count_outputs_beyond_the_tanh_knee_and_the_gradient_that_passes() -> None:
    u = np.array([[0.0, 4.0], [-5.0, 1.0], [0.5, -0.5], [3.5, -3.5]])
    dq_da = np.array([[1.0, 1.0], [2.0, -2.0], [1.0, 1.0], [1.0, 1.0]])
    s = saturation.summarize(u, dq_da)
    assert s.states == 4
    assert s.saturated_outputs == pytest.approx(4 / 8)  # 4, -5, 3.5, -3.5
    assert s.saturated_states == pytest.approx(3 / 4)
    assert s.median_u == pytest.approx([np.median([0, 5, 0.5, 3.5]), np.median([4, 1, 0.5, 3.5])])
    assert s.median_dq_da == pytest.approx([1.0, 1.0])
    slope = [1 - math.tanh(v) ** 2 for v in (0.0, 5.0, 0.5, 3.5)]
    passed = sorted(g * k for g, k in zip([1.0, 2.0, 1.0, 1.0], slope, strict=True))
    assert s.median_passed is not None
    assert s.median_passed[0] == pytest.approx((passed[1] + passed[2]) / 2)
    assert saturation.summarize(u, None).median_passed is None


def test_cli_measures_a_tiny_run_with_its_critic_and_refuses_a_bad_count(
    tmp_path: Path, capsys
) -> None:
    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE)
    assert saturation.main([str(run), "--episodes", "2", "--seed", "5"]) == 0
    (row,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith(f"| {run}")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert int(cells[1]) > 2  # states visited
    assert 0.0 <= float(cells[2].rstrip("%")) <= 100.0
    assert len(cells[4].split(",")) == 3 and cells[5] != "–" and cells[6] != "–"
    assert saturation.main([str(run), "--episodes", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --episodes:") and err.count("\n") == 1
