"""The clearance of a task's widest path (omniexp/sim/widest.py)."""

from __future__ import annotations

import numpy as np
import pytest

from omniexp.sim.widest import widest_path_clearance
from omniexp.sim.world import World

H = 0.02  # the grid spacing the tests ask for: the answers hold to about one spacing


def test_an_empty_map_leaves_the_ends_own_margin() -> None:
    world = World(obstacles=np.zeros((0, 3)))
    # the start is 0.5 m from the left edge: its disc keeps 0.375 m, the goal's 4.875 m
    got = widest_path_clearance(world, np.array([0.5, 5.0, 0.0]), np.array([5.0, 5.0, 1.0]), H)
    assert got == pytest.approx(0.375, abs=H)
    assert world.clearance(np.array([[0.5, 5.0]]))[0] == pytest.approx(0.375)


def test_a_wall_of_obstacles_leaves_the_widest_of_its_gaps() -> None:
    # a column of obstacles across x = 5: touching the bottom edge, then gaps of 0.30 m and
    # 0.60 m; a 0.25 m robot centred in the 0.60 m gap keeps (0.60 - 0.25) / 2 = 0.175 m
    obstacles = np.array([[5.0, 1.5, 1.5], [5.0, 5.3, 2.0], [5.0, 9.9, 2.0]])
    world = World(obstacles=obstacles)
    start, goal = np.array([1.5, 5.0]), np.array([8.5, 5.0])
    assert widest_path_clearance(world, start, goal, H) == pytest.approx(0.175, abs=H)
    # close the 0.60 m gap: only the 0.30 m one is left, (0.30 - 0.25) / 2 = 0.025 m
    closed = World(obstacles=np.array([[5.0, 1.5, 1.5], [5.0, 5.3, 2.0], [5.0, 9.6, 2.3]]))
    assert widest_path_clearance(closed, start, goal, H) == pytest.approx(0.025, abs=H)


def test_no_path_when_every_gap_is_narrower_than_the_robot() -> None:
    # gaps of 0.20 m and 0.10 m against a 0.25 m body: the goal cannot be reached
    world = World(obstacles=np.array([[5.0, 1.5, 1.5], [5.0, 5.2, 2.0], [5.0, 9.4, 2.1]]))
    got = widest_path_clearance(world, np.array([1.5, 5.0]), np.array([8.5, 5.0]), H)
    assert got == float("-inf")
    # on the same side of the wall the two points are joined
    assert widest_path_clearance(world, np.array([1.5, 5.0]), np.array([1.5, 8.0]), H) > 0


def test_a_bad_resolution_is_refused() -> None:
    with pytest.raises(ValueError, match="resolution"):
        widest_path_clearance(World(), np.zeros(2) + 5, np.zeros(2) + 6, resolution=0.0)
