"""``python -m omniexp.report.buffer``: the share of replay transitions whose target is behind
a sensed obstacle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from test_report_stalls import ANY_POSE
from test_trainer import run_tiny

from omniexp.env.states import GoalObstaclesState
from omniexp.report import buffer
from omniexp.sim.world import World


def test_a_target_behind_the_nearest_obstacle_is_blocked_and_one_beside_it_is_not() -> None:
    state = GoalObstaclesState(n_obstacles=2, sensing_range=2.0)
    world = World(10.0, 10.0, np.array([[5.0, 5.0, 1.0], [9.0, 9.0, 0.5]]), 0.125)
    state.sense(world)
    robot = (3.5, 5.0, 0.3)  # 0.375 m from the first obstacle's surface, facing +x rotated
    raw = np.stack(
        [
            state.raw(robot, (7.0, 5.0, 0.0)),  # straight through the obstacle
            state.raw(robot, (3.5, 8.0, 0.0)),  # up, clear of it
            state.raw(robot, (4.0, 5.0, 0.0)),  # in front of it
        ]
    )
    got = buffer.behind_sensed_obstacle(raw, state.names, 2.0, 0.125, radius=1.0)
    assert got.tolist() == [True, False, False]


def test_cli_reads_a_runs_buffer(tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE)
    n, share = buffer.buffer_blocked_share(run)
    assert n > 0 and 0.0 <= share <= 1.0
    assert buffer.main([str(run)]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if line.startswith(f"| {run}")]
    assert row and row[0].split("|")[2].strip() == str(n)
    assert buffer.main([str(run), "--radius", "0"]) == 2
    assert capsys.readouterr().err.startswith("error: --radius")


def test_a_run_without_obstacle_sensing_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    run = tmp_path / "paper"
    run_tiny(run, "trainer.total_steps=40", "trainer.eval_episodes=0", "trainer.test_episodes=0")
    assert buffer.main([str(run)]) == 2
    err = capsys.readouterr().err
    assert "senses no obstacles" in err and err.count("\n") == 1
