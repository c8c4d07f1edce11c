"""``python -m omniexp.report.foresight``: whether the critic foresees the actor's collisions and
exits, and whether following it averts them."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_report_stalls import ANY_POSE
from test_trainer import run_tiny

from omniexp.agents.search import CriticSearch, QFunction
from omniexp.report import foresight
from omniexp.report.draw import run_draw
from omniexp.train.protocol import Tolerance


def prefers(best: np.ndarray) -> QFunction:
    """A critic that rates an action by minus its squared distance to ``best``."""
    return lambda obs, actions: -((actions - best) ** 2).sum(axis=1)


def test_a_critic_that_prefers_standing_still_rescues_a_policy_that_drives_off(
    tmp_path: Path,
) -> None:
    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE)
    _, env, tasks = run_draw(run, 6, 3)
    drive = np.array([1.0, -1.0, 0.0], dtype=np.float32)  # full-speed translation

    def policy(obs: np.ndarray) -> np.ndarray:
        return drive

    search = CriticSearch(prefers(np.zeros(3, dtype=np.float32)), 3, samples=256)
    search.uniform[0] = 0.0  # standing still is among the candidates
    f = foresight.measure(env, policy, search, tasks, Tolerance(), steps=5)
    assert f.episodes == 6 and f.unsafe >= 3, "driving straight ends in a wall or an obstacle"
    assert f.gap_before_end == pytest.approx(2.0)  # |drive|^2 against standing still
    assert math.isnan(f.control_gap)  # no episode ends within goal: no control
    assert f.rescued_safe == 1.0  # standing still from 5 steps before the end: never unsafe
    assert f.rescued_within_goal == 0.0
    # the critic's rating of the action that ended each unsafe episode, by kind
    assert f.collisions + f.exits == f.unsafe
    for count, last_q in ((f.collisions, f.last_q_collision), (f.exits, f.last_q_exit)):
        assert last_q == pytest.approx(-2.0) if count else math.isnan(last_q)
    # a critic that wants what the actor does sees nothing coming and rescues nothing
    same = CriticSearch(prefers(drive), 3, samples=256)
    g = foresight.measure(env, policy, same, tasks, Tolerance(), steps=5)
    assert g.unsafe == f.unsafe and g.gap_before_end == 0.0 and g.rescued_safe == 0.0
    assert 0.0 in (g.last_q_collision, g.last_q_exit)  # it rates the fatal action its best
    # without the search: the same outcomes and last ratings, nothing searched
    n = foresight.measure(env, policy, search, tasks, Tolerance(), steps=5, searched=False)
    assert (n.unsafe, n.collisions, n.exits) == (f.unsafe, f.collisions, f.exits)
    assert (n.last_q_collision, n.last_q_exit) == pytest.approx(
        (f.last_q_collision, f.last_q_exit), nan_ok=True
    )
    for value in (n.gap_before_end, n.control_gap, n.above_control, n.rescued_safe):
        assert math.isnan(value)


def test_cli_measures_a_tiny_run_and_refuses_bad_counts(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE)
    out = tmp_path / "f.json"
    args = [str(run), "--episodes", "3", "--seed", "5", "6", "--samples", "16", "--out", str(out)]
    assert foresight.main(args) == 0
    (row,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith(f"| {run}")]
    assert row.split("|")[2].strip() == "6"  # two draws of 3, pooled
    assert json.loads(out.read_text())[str(run)]["episodes"] == 6
    quick = tmp_path / "quick.json"
    cheap_args = [str(run), "--episodes", "3", "--seed", "5", "6", "--out", str(quick)]
    assert foresight.main([*cheap_args, "--no-search"]) == 0
    capsys.readouterr()
    full, cheap = (json.loads(p.read_text())[str(run)] for p in (out, quick))
    assert cheap["unsafe"] == full["unsafe"]
    last = ("last_q_collision", "last_q_exit")
    assert [cheap[k] for k in last] == pytest.approx([full[k] for k in last], nan_ok=True)
    assert math.isnan(cheap["gap_before_end"]) and math.isnan(cheap["rescued_safe"])
    bad_args = (["--samples", "1"], ["--steps", "0"], ["--episodes", "0"])
    for bad in (*bad_args, ["--samples", "16", "--no-search"], ["--steps", "5", "--no-search"]):
        assert foresight.main([str(run), *bad]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {bad[0]}:") and err.count("\n") == 1
    # a collected summary (actors.pt with the critic, no checkpoint) gives the same figures
    summary = tmp_path / "summary"
    collect = Path(__file__).parents[1] / "results" / "collect.sh"
    env = {**os.environ, "PYTHON": sys.executable}
    subprocess.run(["bash", str(collect), str(run), str(summary)], check=True, env=env)
    again = tmp_path / "g.json"
    assert foresight.main([str(summary), *args[1:-1], str(again)]) == 0
    capsys.readouterr()
    assert json.loads(again.read_text())[str(summary)] == json.loads(out.read_text())[str(run)]
    (summary / "actors.pt").unlink()
    assert foresight.main([str(summary)]) == 2
    err = capsys.readouterr().err
    assert "actors.pt: file not found" in err and err.count("\n") == 1
