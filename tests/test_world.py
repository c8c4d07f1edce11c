"""The world: obstacle sampling, collision and map-leaving tests."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.sim.world import LayoutError, World, sample_obstacles

START, TARGET = (2.0, 2.0), (8.0, 7.2)


def sample(seed: int, **kwargs: object) -> np.ndarray:
    args: dict = {
        "count": 4,
        "diameter_range": (1.5, 2.5),
        "width": 10.0,
        "height": 10.0,
        "keep_free": [START, TARGET],
        "free_radius": 0.625,
        "layout_seed": seed,
    }
    args.update(kwargs)
    return sample_obstacles(**args)


def test_same_layout_seed_same_layout_different_seeds_differ() -> None:
    np.testing.assert_array_equal(sample(3), sample(3))
    layouts = [sample(seed) for seed in range(10)]
    for i in range(10):
        for j in range(i):
            assert not np.allclose(layouts[i], layouts[j])


def test_env_layout_follows_layout_seed() -> None:
    a, b, c = (OmniPoseEnv(layout_seed=s).world.obstacles for s in (7, 7, 8))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize("seed", range(20))
def test_sampled_layout_respects_its_constraints(seed: int) -> None:
    obstacles = sample(seed)
    assert obstacles.shape == (4, 3)
    x, y, r = obstacles.T
    assert ((2 * r >= 1.5) & (2 * r <= 2.5)).all()
    assert ((x - r >= 0) & (x + r <= 10) & (y - r >= 0) & (y + r <= 10)).all()
    for fx, fy in (START, TARGET):
        assert (np.hypot(x - fx, y - fy) - r >= 0.625).all()  # start / target kept free
    for i in range(4):
        for j in range(i):
            assert np.hypot(x[i] - x[j], y[i] - y[j]) >= r[i] + r[j]


def test_impossible_layout_fails_with_one_line_error() -> None:
    with pytest.raises(LayoutError) as info:
        sample(0, count=60, diameter_range=(2.5, 2.5))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("env.obstacles:")
    assert "60" in message


def test_impossible_layout_through_the_env() -> None:
    with pytest.raises(ValueError, match=r"env\.obstacles"):
        OmniPoseEnv(obstacle_count=60, obstacle_diameter_range=(2.5, 2.5))


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"count": -1}, "env.obstacles.count"),
        ({"diameter_range": (2.0, 1.0)}, "env.obstacles.diameter_range"),
        ({"diameter_range": (0.0, 1.0)}, "env.obstacles.diameter_range"),
    ],
)
def test_bad_sampling_parameters(kwargs: dict, key: str) -> None:
    with pytest.raises(LayoutError, match=key):
        sample(0, **kwargs)


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"width": 0.0}, "env.width"),
        ({"height": -1.0}, "env.height"),
        ({"robot_radius": 0.0}, "env.kinematics.body_radius"),
        ({"obstacles": [[1.0, 1.0, 0.0]]}, "env.obstacles.explicit"),
    ],
)
def test_bad_world_values(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key):
        World(**kwargs)


def test_layout_round_trips_through_json(tmp_path) -> None:
    world = World(obstacles=sample(1))
    world.save(tmp_path / "layout.json")
    back = World.from_dict(json.loads((tmp_path / "layout.json").read_text()))
    np.testing.assert_array_equal(back.obstacles, world.obstacles)
    assert (back.width, back.height, back.robot_radius) == (10.0, 10.0, 0.125)


def test_collision_and_wall_tests_on_hand_cases() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]), robot_radius=0.125)
    # a segment passing through the obstacle, both end points far from it
    assert world.collides_one(3.0, 5.0, 7.0, 5.0)
    # passing at a clearance of 0.01 above the surface does not touch
    assert not world.collides_one(3.0, 6.135, 7.0, 6.135)
    # just inside the disc radius 1.125 does
    assert world.collides_one(3.0, 6.12, 7.0, 6.12)
    # a zero-length step checks the point itself
    assert world.collides_one(5.5, 5.5, 5.5, 5.5)
    assert not world.collides_one(1.0, 1.0, 1.0, 1.0)
    assert world.out_of_map_one(0.1, 5.0) and world.out_of_map_one(5.0, 9.9)
    assert not world.out_of_map_one(0.125, 9.875)
    assert World().obstacle_clearance(np.array([[1.0, 1.0]]))[0] == np.inf


coordinate = st.floats(-1.0, 11.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(0.5, 9.5), st.floats(0.5, 9.5), st.floats(0.05, 1.5)),
        max_size=6,
    ),
    coordinate,
    coordinate,
    coordinate,
    coordinate,
)
def test_scalar_checks_match_the_batched_ones(
    obstacles: list, x0: float, y0: float, x1: float, y1: float
) -> None:
    world = World(obstacles=np.array(obstacles).reshape(-1, 3))
    start, end = np.array([[x0, y0]]), np.array([[x1, y1]])
    assert world.collides_one(x0, y0, x1, y1) == bool(world.swept_collision(start, end)[0])
    assert world.out_of_map_one(x1, y1) == bool(world.out_of_map(end)[0])
    # the swept test agrees with a dense sampling of the segment (up to the sample spacing)
    points = start + np.linspace(0.0, 1.0, 401)[:, None] * (end - start)
    sampled = world.obstacle_clearance(points).min()
    spacing = np.hypot(x1 - x0, y1 - y0) / 400
    if sampled < -1e-12:
        assert world.collides_one(x0, y0, x1, y1)
    if world.collides_one(x0, y0, x1, y1):
        assert sampled < spacing + 1e-12
