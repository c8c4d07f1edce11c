"""Every reward term and termination rule, on scripted transitions and scripted env runs."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import FrozenInstanceError, replace

import numpy as np
import pytest

from omniexp.build import make_env
from omniexp.env.omni_pose_env import OmniPoseEnv, paper_rewards
from omniexp.env.rewards import (
    CollisionPenalty,
    DistancePenalty,
    NearTargetPenalty,
    OrientationChangePenalty,
    OrientationPenalty,
    OutOfMapPenalty,
    ProgressReward,
    TargetRegionBonus,
    TimePenalty,
)
from omniexp.env.terminations import (
    DistanceIncrease,
    OnCollision,
    OnOutOfMap,
    PoseReached,
    TargetRegion,
)
from omniexp.env.transition import Transition

# Pure body-frame motions of the default (paper) kinematics, as normalised actions.
FORWARD = np.array([0.0, 1.0, -1.0], dtype=np.float32)  # +x body, 0.0363 m per step
BACKWARD = -FORWARD
STAY = np.zeros(3, dtype=np.float32)
STEP = 0.04 / 3 * math.sqrt(3) * 5 * math.pi * 0.1  # m travelled per FORWARD step


def transition(**overrides: object) -> Transition:
    base = Transition(
        prev_pose=np.array([1.0, 1.0, 0.0]),
        pose=np.array([1.1, 1.0, 0.0]),
        target=np.array([8.0, 7.2, math.pi / 2]),
        prev_distance=2.0,
        distance=1.9,
        orientation_error=0.3,
        orientation_change=-0.2,
        collided=False,
        out_of_map=False,
        in_region=False,
        region_entered_before=False,
        wheel_speeds=np.zeros(3),
        step=1,
    )
    return replace(base, **overrides)  # type: ignore[arg-type]


# -- reward terms on scripted transitions ----------------------------------------------


def test_transition_is_read_only() -> None:
    with pytest.raises(FrozenInstanceError):
        transition().distance = 0.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "term,flag", [(CollisionPenalty, "collided"), (OutOfMapPenalty, "out_of_map")]
)
def test_r1_r2_pay_once_on_the_event(term: Callable, flag: str) -> None:
    assert term()(transition(**{flag: True})) == -1000.0
    assert term()(transition(**{flag: False})) == 0.0
    assert term(value=-5.0)(transition(**{flag: True})) == -5.0


def test_r3_is_min_k3_over_d_capped_inside_d0_only() -> None:
    r3 = TargetRegionBonus(k3=10.0, d0=0.5, cap=1000.0)
    assert r3(transition(distance=0.51)) == 0.0
    assert r3(transition(distance=0.5)) == pytest.approx(20.0)  # d = d0 is inside
    assert r3(transition(distance=0.1)) == pytest.approx(100.0)
    assert r3(transition(distance=0.001)) == 1000.0  # 10 / 0.001 = 10000, capped
    assert r3(transition(distance=0.0)) == 1000.0  # no division by zero
    assert TargetRegionBonus(k3=20.0)(transition(distance=0.1)) == pytest.approx(200.0)


def test_r4_r5_r6_are_penalties_on_absolute_values() -> None:
    assert OrientationPenalty(k4=5.0)(transition(orientation_error=-0.3)) == pytest.approx(-1.5)
    assert OrientationPenalty(k4=5.0)(transition(orientation_error=0.3)) == pytest.approx(-1.5)
    r5 = OrientationChangePenalty(k5=20.0)
    assert r5(transition(orientation_change=-0.2)) == pytest.approx(-4.0)
    assert r5(transition(orientation_change=0.0)) == 0.0
    assert DistancePenalty(k6=3.0)(transition(distance=1.9)) == pytest.approx(-5.7)


def test_progress_reward_pays_the_distance_gained() -> None:
    assert ProgressReward(k=10.0)(transition(prev_distance=2.0, distance=1.9)) == pytest.approx(1.0)
    assert ProgressReward(k=10.0)(transition(prev_distance=1.9, distance=2.0)) == pytest.approx(
        -1.0
    )
    shaped = ProgressReward(k=1.0, gamma=0.5)(transition(prev_distance=2.0, distance=2.0))
    assert shaped == pytest.approx(1.0)


def test_time_penalty_charges_the_same_every_step() -> None:
    assert TimePenalty(c=0.5)(transition()) == -0.5
    assert TimePenalty(c=0.5)(transition(step=90, distance=0.01, in_region=True)) == -0.5


def test_near_target_penalty_charges_only_steps_ending_within_its_radius() -> None:
    term = NearTargetPenalty(c=2.0, radius=0.1)
    assert term(transition(prev_distance=0.5, distance=0.1)) == -2.0
    assert term(transition(prev_distance=0.05, distance=0.02)) == -2.0
    assert term(transition(prev_distance=0.05, distance=0.1001)) == 0.0
    assert term(transition(prev_distance=3.0, distance=2.5)) == 0.0


@pytest.mark.parametrize(
    "build,key",
    [
        (lambda: TargetRegionBonus(k3=-1.0), "reward.k3"),
        (lambda: TargetRegionBonus(d0=0.0), "env.d0"),
        (lambda: OrientationPenalty(k4=-1.0), "reward.k4"),
        (lambda: OrientationChangePenalty(k5=-0.1), "reward.k5"),
        (lambda: DistancePenalty(k6=-3.0), "reward.k6"),
        (lambda: ProgressReward(k=-1.0), "reward.k"),
        (lambda: TimePenalty(c=-0.5), "reward.c"),
        (lambda: NearTargetPenalty(c=-0.5), "reward.c"),
        (lambda: NearTargetPenalty(radius=0.0), "reward.radius"),
        (lambda: TargetRegion(d0=0.0), "env.d0"),
        (lambda: PoseReached(position_tol=0.0), "termination.position_tol"),
        (lambda: PoseReached(orientation_tol_deg=-1.0), "termination.orientation_tol_deg"),
    ],
)
def test_bad_coefficients_are_rejected(build: Callable, key: str) -> None:
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        build()


# -- termination rules on scripted transitions -----------------------------------------


def test_collision_and_out_of_map_rules() -> None:
    assert OnCollision()(transition(collided=True))
    assert not OnCollision()(transition(out_of_map=True))
    assert OnOutOfMap()(transition(out_of_map=True))
    assert not OnOutOfMap()(transition(collided=True))


def test_target_region_rule_ends_on_entering_d0() -> None:
    assert TargetRegion(d0=0.5)(transition(distance=0.5))
    assert not TargetRegion(d0=0.5)(transition(distance=0.500001))


def test_distance_increase_needs_the_region_entered_before() -> None:
    rule = DistanceIncrease()
    assert rule(transition(region_entered_before=True, prev_distance=0.1, distance=0.11))
    assert not rule(transition(region_entered_before=True, prev_distance=0.1, distance=0.09))
    assert not rule(transition(region_entered_before=True, prev_distance=0.1, distance=0.1))
    assert not rule(transition(region_entered_before=False, prev_distance=0.6, distance=0.7))


def test_pose_reached_needs_both_tolerances() -> None:
    rule = PoseReached(position_tol=0.01, orientation_tol_deg=1.0)
    assert rule(transition(distance=0.01, orientation_error=math.radians(-1.0)))
    assert not rule(transition(distance=0.011, orientation_error=0.0))
    assert not rule(transition(distance=0.0, orientation_error=math.radians(1.01)))


# -- scripted env runs -----------------------------------------------------------------


def drive(env: OmniPoseEnv, action: np.ndarray, limit: int = 1000) -> list[tuple]:
    """Step ``action`` until the episode ends; the (obs, reward, term, trunc, info) list."""
    env.reset()
    steps = []
    for _ in range(limit):
        steps.append(env.step(action))
        if steps[-1][2] or steps[-1][3]:
            return steps
    raise AssertionError("episode did not end")


def test_driving_into_an_obstacle_at_full_speed_collides() -> None:
    env = OmniPoseEnv(obstacles=[[3.5, 2.0, 0.5]], start=(2.0, 2.0, 0.0))
    steps = drive(env, FORWARD)
    *before, last = steps
    _, reward, terminated, truncated, info = last
    assert terminated and not truncated
    assert info["collision"] and info["termination"] == ["collision"]
    assert info["reward_terms"]["collision"] == -1000.0
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert not any(s[4]["collision"] for s in before)
    # the disc touches at x = 3.5 - 0.5 - 0.125 = 2.875: the first step past it collides
    assert env.path[-2, 0] < 2.875 <= env.path[-1, 0]


def test_driving_out_of_the_map() -> None:
    steps = drive(OmniPoseEnv(obstacles=[]), BACKWARD)
    _, _, terminated, truncated, info = steps[-1]
    assert terminated and not truncated
    assert info["out_of_map"] and info["termination"] == ["out_of_map"]
    assert info["reward_terms"]["out_of_map"] == -1000.0
    assert info["pose"][0] < 0.125 <= steps[-2][4]["pose"][0]


def test_distance_increase_ends_just_after_the_closest_point() -> None:
    env = OmniPoseEnv(obstacles=[], start=(7.0, 7.2, 0.0))  # paper rules by default
    steps = drive(env, FORWARD)
    distances = [s[4]["distance"] for s in steps]
    _, _, terminated, _, info = steps[-1]
    assert terminated and info["termination"] == ["distance_increase"]
    assert distances[-1] > distances[-2]
    before = distances[:-1]
    assert all(b < a for a, b in itertools.pairwise(before))
    assert min(distances) < STEP  # it passed the target, the closest step is within one step


def test_distance_increase_fires_at_once_when_starting_inside_d0() -> None:
    env = OmniPoseEnv(obstacles=[], start=(7.8, 7.2, 0.0))
    steps = drive(env, BACKWARD)
    assert len(steps) == 1 and steps[0][4]["termination"] == ["distance_increase"]


def test_target_region_rule_stops_at_d0() -> None:
    env = OmniPoseEnv(
        obstacles=[], start=(6.0, 7.2, 0.0), terminations={"target_region": TargetRegion(0.5)}
    )
    steps = drive(env, FORWARD)
    final = steps[-1][4]["distance"]
    assert steps[-1][2] and steps[-1][4]["termination"] == ["target_region"]
    # the previous method's floor: it stops between d0 - step and d0
    assert 0.5 - STEP < final <= 0.5
    assert all(s[4]["distance"] > 0.5 for s in steps[:-1])


def test_step_limit_truncates_and_a_rule_on_the_last_step_terminates() -> None:
    env = OmniPoseEnv(obstacles=[], max_episode_steps=5)
    steps = drive(env, STAY)
    assert len(steps) == 5
    assert [s[3] for s in steps] == [False] * 4 + [True]
    assert not any(s[2] for s in steps)
    env = OmniPoseEnv(obstacles=[], start=(7.8, 7.2, 0.0), max_episode_steps=1)
    ((_, _, terminated, truncated, _),) = drive(env, BACKWARD)
    assert terminated and not truncated


def test_bonus_is_paid_every_step_inside_d0() -> None:
    env = OmniPoseEnv(obstacles=[], start=(7.8, 7.2, 90.0), max_episode_steps=3, terminations={})
    steps = drive(env, STAY)
    assert [s[4]["reward_terms"]["target_region"] for s in steps] == pytest.approx([50.0] * 3)
    assert all(s[4]["in_region"] and s[4]["region_entered"] for s in steps)


def test_orientation_terms_wrap_angles() -> None:
    env = OmniPoseEnv(obstacles=[], terminations={})
    env.reset()
    # three full turns past the target orientation: R4 sees no error
    env.set_state({**env.get_state(), "pose": np.array([2.0, 2.0, math.pi / 2 + 6 * math.pi])})
    info = env.step(STAY)[4]
    assert info["reward_terms"]["orientation"] == pytest.approx(0.0, abs=1e-9)
    assert info["orientation_error_deg"] == pytest.approx(0.0, abs=1e-6)
    # a small rotation across +-pi: R5 pays for 0.05 rad, not 2 pi - 0.05
    env.set_state({**env.get_state(), "pose": np.array([2.0, 2.0, math.pi - 0.025])})
    turn = np.full(3, -0.05 / (0.032 * 5 * math.pi), dtype=np.float32)  # omega dt = +0.05
    info = env.step(turn)[4]
    assert info["pose"][2] > math.pi
    assert info["reward_terms"]["orientation_change"] == pytest.approx(-20.0 * 0.05, rel=1e-5)


def test_reward_is_the_scaled_sum_and_terms_can_be_dropped() -> None:
    terms = paper_rewards()
    del terms["orientation_change"]
    env = OmniPoseEnv(obstacles=[], rewards=terms, reward_scale=0.01)
    env.reset()
    _, reward, _, _, info = env.step(FORWARD)
    assert set(info["reward_terms"]) == {
        "collision",
        "out_of_map",
        "target_region",
        "orientation",
        "distance",
    }
    assert reward == pytest.approx(0.01 * sum(info["reward_terms"].values()))
    assert info["reward_terms"]["distance"] == pytest.approx(-3.0 * info["distance"])
    assert info["reward_terms"]["orientation"] == pytest.approx(-5.0 * math.pi / 2)


def test_terms_are_dropped_and_reweighted_from_the_command_line(compose_cfg) -> None:
    cfg = compose_cfg("reward.k3=20", "~reward.terms.orientation_change", "env.obstacles.count=0")
    env = make_env(cfg)
    assert "orientation_change" not in env.rewards
    assert env.rewards["target_region"].k3 == 20.0  # type: ignore[attr-defined]


def test_near_target_penalty_joins_the_shaped_reward_from_the_command_line(compose_cfg) -> None:
    """The override a row uses: the term on top of experiment=any_pose's shaped reward."""
    cfg = compose_cfg(
        "experiment=any_pose",
        "+reward.terms.near_target={_target_: omniexp.env.rewards.NearTargetPenalty,"
        " c: 2.0, radius: 0.1}",
    )
    env = make_env(cfg)
    term = env.rewards["near_target"]
    assert isinstance(term, NearTargetPenalty) and (term.c, term.radius) == (2.0, 0.1)


def test_readme_example_term_is_added_from_the_command_line(compose_cfg) -> None:
    """README's "Adding a reward term" command: TimePenalty joins the paper's terms."""
    cfg = compose_cfg(
        "+reward.terms.time={_target_: omniexp.env.rewards.TimePenalty, c: 0.5}",
        "env.obstacles.count=0",
    )
    env = make_env(cfg)
    assert isinstance(env.rewards["time"], TimePenalty) and len(env.rewards) == 7
    env.reset(seed=0)
    info = env.step(STAY)[4]
    assert info["reward_terms"]["time"] == -0.5
