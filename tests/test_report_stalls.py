"""``python -m omniexp.report.stalls``: where a policy stalls, how wide the passage there is,
whether it chatters, and what its critic says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_trainer import run_tiny

from omniexp.report import stalls

ANY_POSE = [
    "state=goal_obstacles",
    "reward=shaped",
    "termination=pose_reached",
    "env.task.start=random",
    "env.task.target=random",
    "env.task.layout=random",
    "env.max_episode_steps=120",
]


def test_stuck_from_is_where_the_robot_stops_moving() -> None:
    moving = np.stack([np.linspace(0, 6, 101), np.zeros(101), np.zeros(101)], axis=1)
    still = np.repeat(moving[-1:], 80, axis=0)
    assert stalls.stuck_from(np.vstack([moving, still])) == 100
    assert stalls.stuck_from(moving) == 100  # never stops: the last step


def test_passage_is_the_gap_between_the_two_nearest_obstacle_surfaces() -> None:
    obstacles = np.array([[2.0, 5.0, 1.0], [4.5, 5.0, 1.0], [9.0, 9.0, 0.5]])
    assert stalls.passage_width(obstacles, np.array([3.25, 4.5])) == pytest.approx(0.5)
    assert stalls.passage_width(obstacles[:1], np.array([3.0, 3.0])) == float("inf")


def test_flips_count_steps_where_a_wheel_reverses() -> None:
    chatter = np.array([[1.0, -1.0, 1.0], [-1.0, 1.0, -1.0]] * 60)
    steady = np.ones((120, 3))
    assert stalls.flip_rate(chatter) == 1.0 and stalls.flip_rate(steady) == 0.0


def test_cli_lists_a_tiny_runs_stalls_with_its_critic(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(stalls, "MAP_POINTS", 5)
    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE)
    draw = tmp_path / "maps"
    assert stalls.main([str(run), "--episodes", "2", "--seed", "5", "--draw", str(draw)]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [line for line in lines if line.startswith(f"| {run} |")]
    assert rows, "a barely trained policy stalls"
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert all(c not in ("–", "nan") for c in cells[-3:])  # the critic's columns
        assert float(cells[4]) > 0.02  # away from the target
    assert len(list((draw / run.name).glob("stall_*.png"))) == len(rows)
    assert lines[-1].startswith(f"{len(rows)} stalls in 1 runs")


def test_training_stalls_count_the_episodes_the_step_limit_ended_away(
    tmp_path: Path, capsys
) -> None:
    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE, "trainer.total_steps=600", "trainer.eval_interval=0")
    parts = stalls.training_stalls(run, 2)
    assert [(p.start, p.end) for p in parts] == [(0, 300), (300, 600)]
    total = sum(p.episodes for p in parts)
    assert total >= 600 // 120 and sum(p.steps for p in parts) <= 600
    stalled = sum(p.stalled for p in parts)
    assert 0 < stalled <= total  # a barely trained policy stalls
    assert all(p.stalled_steps == 120 * p.stalled for p in parts)  # each ran to the limit
    assert stalls.main([str(run), "--training", "--parts", "2"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(f"| {run}")]
    assert len(rows) == 2 and rows[0].split("|")[2].strip() == "0-300"
    assert stalls.main([str(run), "--training", "--parts", "0"]) == 2


def test_a_folder_without_a_run_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    assert stalls.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1
