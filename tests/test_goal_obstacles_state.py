"""The obstacle-sensing state: geometry of the sensed vectors and the env checker."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import omniexp  # noqa: F401  (registers the env id)
from omniexp.env import OmniPoseEnv
from omniexp.env.states import GoalObstaclesState
from omniexp.sim.world import World

OBSTACLES = [[5.0, 2.0, 0.5], [2.0, 8.0, 1.0]]


def _env(**state_kwargs: float) -> OmniPoseEnv:
    return OmniPoseEnv(state=GoalObstaclesState(**state_kwargs), obstacles=OBSTACLES)


def test_nearest_obstacle_is_sensed_in_the_robot_frame() -> None:
    env = _env(sensing_range=3.0)
    obs, _ = env.reset(options={"start": (3.0, 2.0, 90.0)})
    # obstacle 0 centre 2 m along world +x = robot -y (theta = 90 deg); gap = 2 - 0.5 - 0.125
    gap = 2.0 - 0.5 - env.world.robot_radius
    dx, dy, near = obs[5:8]
    assert dx == pytest.approx(0.0, abs=1e-6)
    assert dy == pytest.approx(-gap, abs=1e-6)
    assert near == pytest.approx(1.0 - gap / 3.0, abs=1e-6)
    # the second obstacle is 4.9 m away: beyond range, it reads zeros
    np.testing.assert_allclose(obs[8:11], 0.0)


def test_nearest_wall_is_sensed_in_the_robot_frame() -> None:
    env = _env(sensing_range=2.0, sense_walls=True)
    assert env.state_def.names[-3:] == ("wall_dx", "wall_dy", "wall_near")
    r = env.world.robot_radius
    # 0.8 m from the top edge (y = 10), 1.5 m from the right one; heading 90 deg: world +y is
    # the robot's +x
    obs, _ = env.reset(options={"start": (8.5, 9.2, 90.0)})
    gap = 10.0 - 9.2 - r
    np.testing.assert_allclose(obs[-3:], [gap, 0.0, 1.0 - gap / 2.0], atol=1e-6)
    # heading 0: the top edge is to the robot's left (+y)
    obs, _ = env.reset(options={"start": (8.5, 9.2, 0.0)})
    np.testing.assert_allclose(obs[-3:], [0.0, gap, 1.0 - gap / 2.0], atol=1e-6)
    # the map's centre is 5 m from every edge: beyond range, zeros
    obs, _ = env.reset(options={"start": (5.0, 5.0, 30.0)})
    np.testing.assert_allclose(obs[-3:], 0.0)
    assert env.observation_space.shape == (5 + 3 * 2 + 3,)


def test_obstacles_are_sorted_nearest_first() -> None:
    env = _env(sensing_range=10.0)
    obs, _ = env.reset(options={"start": (2.0, 6.0, 0.0)})
    first_gap = 2.0 - 1.0 - env.world.robot_radius
    assert math.hypot(*obs[5:7]) == pytest.approx(first_gap, abs=1e-5)
    assert obs[7] > obs[10]


@pytest.mark.parametrize("normalize", [False, True])
def test_env_checker_passes_without_warnings(normalize: bool) -> None:
    env = gym.make(
        "omniexp/OmniPose-v0",
        state=GoalObstaclesState(normalize=normalize),
        render_mode="rgb_array",
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_path_direction_points_round_the_obstacle_that_blocks_the_line() -> None:
    state = GoalObstaclesState(path_direction=True)
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    box = state.bind(world)
    assert state.names[-3:] == ("path_dx", "path_dy", "path_detour")
    np.testing.assert_array_equal(box.low[-3:], [-1, -1, 0])
    np.testing.assert_array_equal(box.high[-3:], [1, 1, 1])
    target = (8.0, 5.0, 0.0)
    # in sight: the straight direction in the robot frame (heading 90 deg: world +x is the
    # robot's -y), no detour
    obs = state.observe((8.0, 2.0, math.pi / 2), target)
    np.testing.assert_allclose(obs[-3:], [1.0, 0.0, 0.0], atol=1e-6)
    obs = state.observe((6.0, 5.0 + 1.5, math.pi / 2), target)
    ux, uy = (np.array([2.0, -1.5]) / 2.5).tolist()
    np.testing.assert_allclose(obs[-3:], [uy, -ux, 0.0], atol=1e-6)
    # behind the disc, a little above its axis, heading 0: round the top (world +y is the
    # robot's +y), with a detour of a few decimetres
    dx, dy, detour = state.observe((2.5, 5.3, 0.0), target)[-3:]
    assert dy > 0.2 and math.hypot(dx, dy) == pytest.approx(1.0, abs=1e-6)  # straight: -0.05
    assert 0.1 < detour < 0.6
    # a pose overlapping the obstacle (the episode ends there): straight, no field needed
    np.testing.assert_allclose(
        state.observe((4.5, 5.0, 0.0), target)[-3:], [1.0, 0.0, 0.0], atol=1e-6
    )


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"n_obstacles": 0}, "n_obstacles"),
        ({"sensing_range": 0.0}, "sensing_range"),
        ({"path_direction": True, "path_resolution": 0.0}, "path_resolution"),
    ],
)
def test_bad_options_are_rejected(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=f"state.{key}"):
        GoalObstaclesState(**kwargs)


@pytest.mark.parametrize(("right_x", "fits"), [(6.2, False), (6.4, True)])
def test_clearance_ahead_says_whether_the_robot_fits_through_a_gap(
    right_x: float, fits: bool
) -> None:
    """Two obstacles 0.2 m or 0.4 m apart (the robot is 0.25 m across), the target beyond
    the gap: ahead_clear is the swept disc's clearance over the range, negative where the
    robot does not fit; the nearest-surface entries read the same in both layouts."""
    state = GoalObstaclesState(sensing_range=3.0, sense_ahead=True)
    env = OmniPoseEnv(state=state, obstacles=[[4.0, 5.0, 1.0], [right_x, 5.0, 1.0]])
    assert state.names[-1] == "ahead_clear" and env.observation_space.shape == (5 + 6 + 1,)
    mid = (4.0 + right_x) / 2
    obs, _ = env.reset(options={"start": (mid, 3.0, 0.0), "target": (mid, 8.0, 0.0)})
    half_gap = (right_x - 4.0) / 2 - 1.0
    want = (half_gap - env.world.robot_radius) / 3.0
    assert obs[-1] == pytest.approx(want, abs=1e-6)
    assert (obs[-1] > 0) == fits
    # the line to the target's position counts, not the heading
    turned, _ = env.reset(options={"start": (mid, 3.0, 135.0), "target": (mid, 8.0, 0.0)})
    assert turned[-1] == pytest.approx(obs[-1], abs=1e-6)
    # a target short of the gap: the line ends there (0.5 m), clear of both obstacles
    obs, _ = env.reset(options={"start": (mid, 3.0, 0.0), "target": (mid, 3.5, 0.0)})
    near_end = math.hypot(mid - 4.0, 5.0 - 3.5) - 1.0 - env.world.robot_radius
    assert obs[-1] == pytest.approx(near_end / 3.0, abs=1e-6)
    # nothing within range along the line: 1; no obstacle at all: 1
    obs, _ = env.reset(options={"start": (1.0, 1.0, 0.0), "target": (1.0, 2.0, 0.0)})
    assert obs[-1] == pytest.approx(1.0)
    empty = OmniPoseEnv(state=GoalObstaclesState(sense_ahead=True), obstacles=[])
    assert empty.reset(options={"start": (mid, 3.0, 0.0)})[0][-1] == 1.0
