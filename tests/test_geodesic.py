"""The path distance field (omniexp/sim/geodesic.py) and the progress term that reads it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from test_rewards_terminations import transition

from omniexp.env.shaping import PoseProgress
from omniexp.env.transition import Transition, TransitionBatch
from omniexp.sim.geodesic import (
    PATH_FIELDS,
    PathDistanceField,
    in_sight,
    path_field,
    sight_margin,
)
from omniexp.sim.world import World, WorldBatch

ROBOT = 0.125


def around_one_disc(a: float, rho: float) -> float:
    """The shortest path [m] between two points 2a apart, each a from the centre of a disc of
    radius rho on the line between them: two tangents and the arc between them."""
    return 2 * math.sqrt(a * a - rho * rho) + rho * (math.pi - 2 * math.acos(rho / a))


def test_without_obstacles_it_is_the_straight_distance() -> None:
    field = PathDistanceField(World(obstacles=np.zeros((0, 3))), np.array([3.0, 4.0]))
    rng = np.random.default_rng(0)
    points = rng.uniform(0.2, 9.8, (200, 2))
    want = np.hypot(points[:, 0] - 3.0, points[:, 1] - 4.0)
    np.testing.assert_allclose(field(points), want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("resolution", [0.1, 0.05])
def test_behind_one_disc_it_is_the_way_round(resolution: float) -> None:
    """The grid path is the analytic shortest path to within its 16-connected error (3%),
    never shorter than it by more than a grid step."""
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    field = PathDistanceField(world, np.array([8.0, 5.0]), resolution)
    got = float(field(np.array([[2.0, 5.0]]))[0])
    want = around_one_disc(3.0, 1.0 + ROBOT)
    assert want - resolution <= got <= want * 1.03
    assert got > 6.0  # the straight line, 6 m, is blocked


def test_it_is_continuous_across_the_shadow_of_an_obstacle() -> None:
    """Along a line that crosses the edge of the region that sees the goal, one 1 cm step
    changes the distance by at most a little more than 1 cm (no jump at the edge)."""
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    field = PathDistanceField(world, np.array([8.0, 5.0]), 0.1)
    ys = np.arange(5.0, 8.0, 0.01)
    points = np.stack([np.full_like(ys, 2.0), ys], axis=1)
    seen = in_sight(world, points, np.array([8.0, 5.0]))
    assert seen.any() and not seen.all()  # the line does cross the edge
    steps = np.abs(np.diff(field(points)))
    assert steps.max() < 0.012


def test_a_passage_narrower_than_the_robot_is_not_taken() -> None:
    """Two discs 0.2 m apart (the robot is 0.25 m wide) form one wall: the distance through
    the gap is not offered; the way round both is."""
    world = World(obstacles=np.array([[5.0, 3.9, 1.0], [5.0, 6.1, 1.0]]))
    goal = np.array([8.0, 5.0])
    field = PathDistanceField(world, goal, 0.05)
    got = float(field(np.array([[2.0, 5.0]]))[0])
    assert not in_sight(world, np.array([[2.0, 5.0]]), goal)[0]
    assert got > 7.0  # through the gap it would be 6 m


def test_every_point_has_a_finite_distance() -> None:
    """Inside an obstacle, or cut off from the goal, the field is still finite."""
    world = World(obstacles=np.array([[5.0, 5.0, 1.5], [1.0, 1.0, 1.0]]))
    field = PathDistanceField(world, np.array([8.0, 8.0]), 0.1)
    xs = np.linspace(0.0, 10.0, 41)
    points = np.stack(np.meshgrid(xs, xs), axis=-1).reshape(-1, 2)
    assert np.isfinite(field(points)).all()


def _transition(prev: np.ndarray, pose: np.ndarray, target: np.ndarray, world: World) -> Transition:
    return transition(
        prev_pose=prev,
        pose=pose,
        target=target,
        prev_distance=math.hypot(*(prev[:2] - target[:2])),
        distance=math.hypot(*(pose[:2] - target[:2])),
        orientation_error=float(target[2] - pose[2]),
        orientation_change=0.0,
        world=world,
    )


def test_path_progress_pays_the_way_round_and_equals_straight_in_sight() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    target = np.array([8.0, 5.0, 0.0])
    straight, path = PoseProgress(), PoseProgress(distance="path")
    # behind the disc, stepping sideways toward the way round: no straight progress
    # (the straight distance grows), positive path progress
    side = _transition(np.array([2.0, 5.0, 0.0]), np.array([2.0, 5.06, 0.0]), target, world)
    assert straight(side) < 0 < path(side)
    # in sight of the target both are the same
    near = _transition(np.array([7.0, 6.0, 0.0]), np.array([7.05, 5.98, 0.0]), target, world)
    # (np.hypot against math.hypot: equal to the last bits only where their kernels are)
    assert path(near) == pytest.approx(straight(near), rel=0, abs=1e-12)
    # the batched form is the scalar one, robot by robot
    other = World(obstacles=np.array([[4.0, 6.0, 0.8]]))
    ts = [side, near, _transition(side.prev_pose, side.pose, target, other)]
    names = [n for n in Transition.__slots__ if n != "world"]
    arrays = {name: np.array([getattr(t, name) for t in ts]) for name in names}
    batch = TransitionBatch(**arrays, worlds=WorldBatch([world, world, other]))
    np.testing.assert_allclose(path.batch(batch), [path(t) for t in ts], rtol=1e-12)


def test_path_progress_settings_name_the_key() -> None:
    with pytest.raises(ValueError, match=r"^reward\.terms\.progress\.distance: must be one of"):
        PoseProgress(distance="manhattan")
    with pytest.raises(ValueError, match=r"^reward\.terms\.progress\.resolution: must be > 0"):
        PoseProgress(distance="path", resolution=0.0)
    side = _transition(np.zeros(3), np.zeros(3), np.ones(3), World())
    no_map = replace(side, world=None)
    with pytest.raises(ValueError, match="carries no map"):
        PoseProgress(distance="path")(no_map)


def test_without_crash_progress_a_crash_step_pays_no_position_progress() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    target = np.array([8.0, 5.0, 0.0])
    paid, unpaid = (
        PoseProgress(distance="path"),
        PoseProgress(distance="path", crash_progress=False),
    )
    # a step into the obstacle: the pose after it is inside the grown disc
    hit = replace(
        _transition(np.array([3.8, 5.0, 0.0]), np.array([3.86, 5.0, 0.0]), target, world),
        collided=True,
    )
    PATH_FIELDS.clear()
    assert unpaid(hit) == 0.0  # orientation progress is 0 here (heading on target)
    assert len(PATH_FIELDS) == 0  # no distance was read at the crash pose
    assert paid(hit) != 0.0
    ok = _transition(np.array([2.0, 5.0, 0.0]), np.array([2.0, 5.06, 0.0]), target, world)
    assert unpaid(ok) == paid(ok)
    names = [n for n in Transition.__slots__ if n != "world"]
    batch = TransitionBatch(
        **{name: np.array([getattr(t, name) for t in (hit, ok)]) for name in names},
        worlds=WorldBatch([world, world]),
    )
    np.testing.assert_allclose(unpaid.batch(batch), [unpaid(hit), unpaid(ok)], rtol=1e-12)


def test_the_direction_is_straight_in_sight_and_round_the_disc_behind_it() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    goal = np.array([8.0, 5.0])
    field = PathDistanceField(world, goal, 0.1)
    seen = np.array([[7.0, 6.5], [8.0, 2.0]])
    want = (goal - seen) / np.hypot(*(goal - seen).T)[:, None]
    np.testing.assert_allclose(field.direction(seen), want, rtol=0, atol=1e-12)
    # behind the disc: along the tangent to the grown disc on the short side, within the
    # grid's few degrees (the grid's own slope is off by up to 11.5 deg: 16 directions)
    for point in ([2.5, 5.3], [2.0, 5.1], [3.0, 4.5], [1.0, 6.0], [3.5, 5.02]):
        p = np.array(point)
        ux, uy = field.direction(p[None])[0]
        assert math.hypot(ux, uy) == pytest.approx(1.0)
        to_centre = np.array([5.0, 5.0]) - p
        side = math.copysign(1.0, p[1] - 5.0)  # round the top above the axis
        tangent = math.atan2(to_centre[1], to_centre[0]) + side * math.asin(
            (1.0 + ROBOT) / math.hypot(*to_centre)
        )
        assert abs(math.degrees(math.atan2(uy, ux) - tangent)) < 7.0, point
        # the length through the chosen node is the field's, to within the grid's error
        length = field.route(p)[1]
        assert abs(length - field(p[None])[0]) < 0.05
    # at the goal itself there is no direction
    np.testing.assert_array_equal(field.direction(goal[None]), [[0.0, 0.0]])


def test_path_fields_are_shared_per_map_goal_and_resolution() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    one = path_field(world, np.array([8.0, 5.0, 1.0]), 0.1)
    assert path_field(World(obstacles=world.obstacles.copy()), np.array([8.0, 5.0]), 0.1) is one
    assert path_field(world, np.array([8.0, 5.0]), 0.05) is not one
    assert path_field(world, np.array([8.0, 5.5]), 0.1) is not one
    assert PoseProgress(distance="path").field(world, np.array([8.0, 5.0, 0.0])) is one


def test_a_clearance_closes_passages_narrower_than_the_robot_and_two_margins() -> None:
    """Two discs 0.35 m apart: open for the robot (0.25 m), closed with 0.1 m kept each side."""
    world = World(obstacles=np.array([[5.0, 3.825, 1.0], [5.0, 6.175, 1.0]]))
    goal, start = np.array([8.0, 5.0]), np.array([[2.0, 5.0]])
    through = float(PathDistanceField(world, goal, 0.05)(start)[0])
    assert through == pytest.approx(6.0)  # in sight through the gap
    kept = PathDistanceField(world, goal, 0.05, clearance=0.1)
    assert kept.margin == 0.1
    assert float(kept(start)[0]) > 7.0
    assert not in_sight(world, start, goal, 0.1)[0] and in_sight(world, start, goal)[0]


def test_within_the_clearance_the_distance_rises_toward_the_obstacle() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    goal = np.array([5.0, 9.0])  # above the disc: the points below see it past its side
    field = PathDistanceField(world, goal, 0.05, clearance=0.2)
    edge = 5.0 + 1.0 + ROBOT  # x where the robot's disc touches the obstacle at y = 5
    gaps = np.array([0.3, 0.15, 0.1, 0.05, 0.01])
    points = np.stack([edge + gaps, np.full_like(gaps, 5.0)], axis=1)
    excess = field(points) - np.hypot(*(goal - points).T)
    assert excess[0] == pytest.approx(0.0, abs=1e-12)  # outside the margin: straight
    assert (np.diff(excess) > 0).all()  # closer to the obstacle, a longer way


def test_the_margin_shrinks_to_the_goals_own_clearance() -> None:
    world = World(obstacles=np.array([[5.0, 5.0, 1.0]]))
    near = np.array([[5.0 + 1.0 + ROBOT + 0.04, 5.0], [5.0, 9.0], [0.2, 5.0]])
    np.testing.assert_allclose(
        sight_margin(world, near, 0.1), [0.04, 0.1, 0.2 - ROBOT], rtol=0, atol=1e-8
    )
    np.testing.assert_array_equal(sight_margin(world, near, 0.0), [0.0, 0.0, 0.0])
    field = PathDistanceField(world, near[0], 0.1, clearance=0.1)
    assert field.margin == pytest.approx(0.04)
    # the goal is seen from where its own margin allows: straight there
    assert field.visible(np.array([[8.0, 5.0], [7.0, 4.0]])).all()
    assert np.isfinite(field.grid).all() and field.grid.max() < 20.0
    with pytest.raises(ValueError, match=r"^reward\.terms\.progress\.clearance: must be >= 0"):
        PoseProgress(distance="path", clearance=-0.1)
