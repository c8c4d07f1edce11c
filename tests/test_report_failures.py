"""``omniexp.report.failures``: test episodes split by the straight line from start to target,
and the per-group rates as means over runs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from omniexp.build import make_env
from omniexp.report import failures
from omniexp.sim.world import World

ROOT = Path(__file__).resolve().parents[1]
PAPER_MAP_RUN = ROOT / "results/paper_map_protocol/paper_map_any_start/seed0"
ANY_POSE_RUN = ROOT / "results/any_pose/a8_16_robots/seed0"
# the paper's map: an obstacle of radius 1.218 m at (7.389, 1.238)
THROUGH_OBSTACLE = ([5.5, 1.24, 0.0], [9.5, 1.24, 0.0])
OPEN_LINE = ([2.0, 9.0, 0.0], [8.0, 9.0, 0.0])  # 2.5 m above every obstacle's top


def episode(line: tuple[list[float], list[float]], **outcome: object) -> dict[str, object]:
    row = {
        "layout_seed": 0,
        "start": line[0],
        "target": line[1],
        "within_goal": False,
        "collision": False,
        "out_of_map": False,
        "termination": "pose_reached",
        "final_position_error": 1.0,
    }
    row.update(outcome)
    return row


def make_run(folder: Path, rows: list[dict[str, object]]) -> Path:
    folder.mkdir(parents=True)
    shutil.copy(PAPER_MAP_RUN / "resolved_config.yaml", folder / "resolved_config.yaml")
    (folder / "test_episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


def test_segment_clearance_is_the_gap_to_the_nearest_obstacle_surface() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]), robot_radius=0.1)
    gap = world.segment_clearance(
        np.array([[0.0, 7.0], [0.0, 5.0]]), np.array([[10.0, 7.0], [10.0, 5.0]])
    )
    np.testing.assert_allclose(gap, [2.0 - 1.0 - 0.1, -1.1])
    assert World().segment_clearance(np.zeros((1, 2)), np.ones((1, 2)))[0] == np.inf


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 10.0), min_size=4, max_size=4), st.integers(0, 50))
def test_segment_clearance_is_negative_exactly_where_the_swept_disc_collides(
    ends: list[float], seed: int
) -> None:
    rng = np.random.default_rng(seed)
    world = World(obstacles=np.c_[rng.uniform(0, 10, (4, 2)), rng.uniform(0.5, 1.5, 4)])
    a, b = np.array([ends[:2]]), np.array([ends[2:]])
    gap = world.segment_clearance(a, b)[0]
    if abs(gap) > 1e-9:
        assert (gap < 0) == world.swept_collision(a, b)[0]


def test_groups_by_the_line_and_averages_rates_over_runs(tmp_path: Path) -> None:
    run_a = make_run(
        tmp_path / "a",
        [
            episode(THROUGH_OBSTACLE, collision=True),
            episode(THROUGH_OBSTACLE, within_goal=True),
            episode(OPEN_LINE, within_goal=True),
        ],
    )
    run_b = make_run(
        tmp_path / "b",
        [
            episode(THROUGH_OBSTACLE, termination="truncated"),
            episode(OPEN_LINE, termination="truncated", final_position_error=0.02),
            episode(OPEN_LINE, within_goal=True, termination="truncated"),
            episode(OPEN_LINE, out_of_map=True),
            episode(OPEN_LINE, within_goal=True),
        ],
    )
    table = {row["group"]: row for row in failures.failure_table([run_a, run_b])}
    assert list(table) == ["clear", "blocked"]
    blocked, clear = table["blocked"], table["clear"]
    assert (blocked["episodes"], clear["episodes"]) == (3, 5)
    assert blocked["share"] == pytest.approx(3 / 8)
    # run a: 1 of 2 blocked episodes within goal; run b: 0 of 1 -> mean 0.25, not pooled 1/3
    assert blocked["within_goal"] == pytest.approx(0.25)
    assert blocked["collision"] == pytest.approx(0.25)
    assert blocked["stalled"] == pytest.approx(0.5)
    assert blocked["off_heading"] == 0.0  # stalled 1 m away
    # a truncated episode within the goal is not stalled; one at the goal's 0.02 m but
    # outside its heading tolerance is stalled and off heading
    assert clear["within_goal"] == pytest.approx((1 + 2 / 4) / 2)
    assert clear["stalled"] == clear["off_heading"] == pytest.approx(1 / 8)
    assert clear["out_of_map"] == pytest.approx(1 / 8)
    (everything,) = failures.failure_table([run_a, run_b], by="all")
    assert (everything["group"], everything["episodes"], everything["runs"]) == ("all", 8, 2)
    # run a: 2 of 3 episodes within goal, run b: 2 of 5 -> the mean over runs, not 4 / 8
    assert everything["within_goal"] == pytest.approx((2 / 3 + 2 / 5) / 2)


def test_groups_by_the_nearer_end_of_the_episode_to_the_maps_edge(tmp_path: Path) -> None:
    """``--by edge``: the smaller of the start's and the target's distance to the edge."""
    middle = ([3.0, 5.0, 0.0], [7.0, 5.0, 0.0])  # 3 m from the edge at both ends
    run = make_run(
        tmp_path / "run",
        [
            episode(THROUGH_OBSTACLE, out_of_map=True),  # its target 0.5 m from the right edge
            episode(OPEN_LINE, within_goal=True),  # both ends 1 m below the top edge
            episode(middle, within_goal=True),
            episode(middle),
        ],
    )
    table = {row["group"]: row for row in failures.failure_table([run], by="edge")}
    assert list(table) == ["< 0.75 m", "0.75-1.5 m", ">= 1.5 m"]
    assert [row["episodes"] for row in table.values()] == [1, 1, 2]
    assert table["< 0.75 m"]["out_of_map"] == 1.0
    assert table[">= 1.5 m"]["within_goal"] == 0.5


def test_groups_by_the_margin_of_the_widest_path(tmp_path: Path) -> None:
    """``--by room``: a task's room is capped by its start's own margin from the left edge
    (x - 0.125 m), where the line above the obstacles leaves more."""
    tight = ([0.325, 9.0, 0.0], OPEN_LINE[1])  # its disc 0.2 m from the left edge
    half = ([0.5, 9.0, 0.0], OPEN_LINE[1])  # 0.375 m
    run = make_run(
        tmp_path / "run",
        [
            episode(tight, out_of_map=True),
            episode(half, within_goal=True),
            episode(OPEN_LINE, within_goal=True),  # 0.875 m below the top edge at both ends
            episode(OPEN_LINE),
        ],
    )
    table = {row["group"]: row for row in failures.failure_table([run], by="room")}
    assert list(table) == ["< 0.25 m", "0.25-0.5 m", ">= 0.5 m"]
    assert [row["episodes"] for row in table.values()] == [1, 1, 2]
    assert table["< 0.25 m"]["out_of_map"] == 1.0
    assert table[">= 0.5 m"]["within_goal"] == 0.5
    env = make_env(OmegaConf.load(run / "resolved_config.yaml"), evaluation=True)
    assert failures.room(env, episode(half), False) == pytest.approx(0.375, abs=0.02)


def test_random_layout_episodes_are_grouped_on_their_own_layout() -> None:
    """a8's seed-0 test set: the committed episodes on 200 held-out layouts; a collision on
    a clear straight line is rare, on a blocked one it is the common failure."""
    rows, _ = failures.read_episodes(ANY_POSE_RUN, None)
    table = {row["group"]: row for row in failures.failure_table([ANY_POSE_RUN])}
    assert sum(row["episodes"] for row in table.values()) == len(rows) == 200
    assert table["blocked"]["within_goal"] < table["clear"]["within_goal"]


def test_cli_prints_the_table_and_refuses_to_overwrite(tmp_path: Path, capsys) -> None:
    run = make_run(tmp_path / "run", [episode(OPEN_LINE, within_goal=True)])
    out = tmp_path / "failures.json"
    assert failures.main([str(run), "--by", "distance", "--out", str(out)]) == 0
    assert "| 6-8 m | 1 (100%) | 1 | 100.0%" in capsys.readouterr().out
    assert json.loads(out.read_text())["groups"][0]["group"] == "6-8 m"
    assert failures.main([str(run), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out:") and err.count("\n") == 1
    assert failures.main([str(tmp_path / "run"), "--near", "0"]) == 2
    assert "--near" in capsys.readouterr().err
