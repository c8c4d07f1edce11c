"""``python -m omniexp.report.unsafe``: where a policy's episodes end in a collision or off
the map, and how wide the passage there is."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_report_stalls import ANY_POSE
from test_trainer import run_tiny

from omniexp.evaluate import main as evaluate
from omniexp.report import unsafe

SIZE = (10.0, 10.0)


def test_an_exit_passage_is_the_gap_between_the_nearest_obstacle_and_the_edge_left() -> None:
    obstacles = np.array([[3.0, 1.0, 0.6], [8.0, 8.0, 1.0]])
    bottom = unsafe.EDGES.index("bottom")
    # the robot left by the bottom edge under the first obstacle: 1.0 - 0.6 = 0.4 m
    xy = np.array([3.0, 0.1])
    assert unsafe.exit_passage(obstacles, xy, bottom, SIZE) == pytest.approx(0.4)
    top = unsafe.EDGES.index("top")
    assert unsafe.exit_passage(obstacles, np.array([8.0, 9.9]), top, SIZE) == pytest.approx(1.0)
    assert unsafe.exit_passage(np.zeros((0, 3)), xy, bottom, SIZE) == float("inf")


def test_a_collision_passage_is_the_gap_from_the_obstacle_hit_to_the_nearest_surface() -> None:
    obstacles = np.array([[2.0, 5.0, 1.0], [4.2, 5.0, 1.0], [9.0, 9.0, 0.5]])
    # hit the first obstacle from the right: the second is 0.2 m away, the left edge 1.0 m
    gap, between = unsafe.collision_passage(obstacles, np.array([3.05, 5.0]), SIZE)
    assert gap == pytest.approx(0.2) and between == "obstacle"
    gap, between = unsafe.collision_passage(obstacles[:1], np.array([3.05, 5.0]), SIZE)
    assert gap == pytest.approx(1.0) and between == "edge"


def test_a_squeeze_is_beside_an_obstacle_in_a_narrow_passage() -> None:
    end = unsafe.UnsafeEnd(None, 0, 1, "exit", "left", 10, 0.3, 0.4, 0.25, widest=0.31)
    assert end.squeeze
    assert not unsafe.UnsafeEnd(None, 0, 1, "exit", "left", 10, 0.8, 0.4, 0.25).squeeze
    assert not unsafe.UnsafeEnd(None, 0, 1, "exit", "left", 10, 0.3, 1.5, 0.25).squeeze
    line = unsafe.summary([end], 1, 20)
    assert line.startswith("1 unsafe ends in 20 episodes of 1 runs: 0 collisions")
    assert "1 exits (1 squeezes, 0 of them narrower than the robot, 1 bounded by the edge)" in line
    assert line.endswith("; the tasks' widest paths keep >= 0.31 m")
    unknown = unsafe.UnsafeEnd(None, 0, 1, "exit", "left", 10, 0.3, 0.4, 0.25)
    assert unsafe.summary([unknown], 1, 20).endswith("median 0.40 m")  # no widest path given
    assert unsafe.summary([], 2, 40) == "no unsafe ends in 40 episodes of 2 runs"


def test_cli_finds_the_unsafe_ends_omniexp_evaluate_counts(tmp_path: Path, capsys) -> None:
    """The episodes the table lists, draw by draw, are the ones the run's evaluation on the
    same draws ends in a collision or off the map, with their kinds."""
    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE)
    expected = {}
    for seed in (2, 7):
        out = tmp_path / f"evaluation_{seed}.json"
        args = ["--policy", "last_target", "--episodes", "30", "--seed", str(seed)]
        assert evaluate([str(run), *args, "--out", str(out)]) == 0
        for i, e in enumerate(json.loads(out.read_text())["episodes"]):
            if e["collision"] or e["out_of_map"]:
                expected[(str(seed), i)] = "collision" if e["collision"] else "exit"
    capsys.readouterr()
    assert expected, "a barely trained policy ends some episodes unsafe"
    assert unsafe.main([str(run), "--episodes", "30", "--seed", "2", "7"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:-1]]
    assert {(r[1], int(r[2])): r[4].split()[0] for r in rows} == expected
    assert all(r[8] in ("edge", "obstacle") for r in rows)
    assert all(r[8] == "edge" for r in rows if r[4].startswith("exit"))
    # the widest path is the task's: recomputed from the draw's episode
    from omniexp.report.draw import run_draw
    from omniexp.sim.widest import widest_path_clearance

    _, env, tasks = run_draw(run, 30, int(rows[0][1]))
    task = tasks[int(rows[0][2])]
    world = env.task_distribution.world(task.obstacles)
    assert float(rows[0][9]) == pytest.approx(
        widest_path_clearance(world, task.start, task.target), abs=0.005
    )
    assert lines[-1].startswith(f"{len(expected)} unsafe ends in 60 episodes of 1 runs")
    assert unsafe.main([str(run), "--episodes", "0"]) == 2
    # behind the safety filter (as omniexp.evaluate --safety-filter) none is left
    assert unsafe.main([str(run), "--episodes", "30", "--seed", "2", "7", "--safety-filter"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "no unsafe ends in 60 episodes of 1 runs"


def test_the_draw_puts_in_or_takes_out_the_safety_filter(tmp_path: Path) -> None:
    from omniexp.report.draw import run_draw

    run = tmp_path / "run"
    run_tiny(run, *ANY_POSE, "env.safety_filter.enabled=true", "env.safety_filter.rate=0.5")
    assert run_draw(run, 2, 0)[1].safety_filter.rate == 0.5  # the run's own
    assert run_draw(run, 2, 0, safety_filter=False)[1].safety_filter is None
    assert run_draw(run, 2, 0, safety_filter=True)[1].safety_filter.rate == 0.3  # the default


@pytest.mark.parametrize("module", ["unsafe", "stalls", "saturation", "foresight"])
@pytest.mark.parametrize(
    ("args", "message"),
    [(["--episodes", "0"], "error: --episodes: must be >= 1, got 0"),
     (["--seed", "-3"], "error: --seed: must be >= 0, got -3")],
)  # fmt: skip
def test_the_diagnostics_refuse_a_bad_draw_in_one_line(
    module: str, args: list[str], message: str, tmp_path: Path, capsys
) -> None:
    import importlib

    main = importlib.import_module(f"omniexp.report.{module}").main
    assert main([str(tmp_path), *args]) == 2
    assert capsys.readouterr().err.strip() == message
