"""The safety filter keeps any policy off obstacles and walls and leaves safe actions alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniexp.controllers.reference import ReferenceController
from omniexp.controllers.safety import SafetyFilter, _closest_allowed
from omniexp.env.actions import Heading, WheelSpeeds
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import run_episode
from omniexp.env.terminations import OnCollision, OnOutOfMap


def safety_rules() -> dict:
    return {"collision": OnCollision(), "out_of_map": OnOutOfMap()}


def heading_policy(env: OmniPoseEnv, angle: float, omega: float = 0.5):
    """Full speed toward the world direction ``angle`` [rad], turning at ``omega`` rad/s."""

    def policy(obs: np.ndarray) -> np.ndarray:
        theta = float(env.pose[2])
        vx, vy = math.cos(angle - theta), math.sin(angle - theta)
        wheels = np.array(env.kinematics.inverse_one(vx, vy, omega))
        return (wheels / np.abs(wheels).max()).astype(np.float32)

    return policy


@pytest.mark.parametrize("power", [1.0, 3.0])
def test_a_policy_driving_into_an_obstacle_is_stopped_short_of_it(power: float) -> None:
    env = OmniPoseEnv(
        obstacles=[[5.0, 2.0, 1.0]],
        start=(2.0, 2.0, 0.3),
        target=(8.0, 8.0, 0.0),
        terminations=safety_rules(),
        max_episode_steps=300,
        action=WheelSpeeds(power=power),
    )
    crash = run_episode(env, heading_policy(env, 0.0))
    assert crash.metrics["collision"]
    shield = SafetyFilter(heading_policy(env, 0.0), env, margin=0.02, rate=0.3)
    safe = run_episode(env, shield)
    assert not safe.metrics["collision"] and not safe.metrics["out_of_map"]
    assert safe.metrics["termination"] == "truncated"
    clearance = env.world.obstacle_clearance(safe.path[:, :2])
    assert clearance.min() >= 0.02 - 1e-9
    assert clearance.min() < 0.03  # it came up to the margin, it did not stop far away
    assert 0 < shield.interventions <= shield.steps == 300


def test_walls_are_kept_at_every_heading() -> None:
    env = OmniPoseEnv(
        obstacles=[], start=(5.0, 5.0, 0.0), terminations=safety_rules(), max_episode_steps=200
    )
    for angle in np.linspace(0.0, 2 * math.pi, 8, endpoint=False):
        shield = SafetyFilter(heading_policy(env, float(angle)), env, margin=0.05, rate=1.0)
        result = run_episode(env, shield)
        assert not result.metrics["out_of_map"]
        assert env.world.contains(result.path[:, :2], env.world.robot_radius + 0.05 - 1e-9).all()


def test_a_corner_between_an_obstacle_and_a_wall() -> None:
    """Two active constraints at once: the filtered velocity sits on their vertex."""
    env = OmniPoseEnv(
        obstacles=[[1.5, 3.0, 0.8]],
        start=(1.0, 1.2, 0.0),
        target=(8.0, 8.0, 0.0),
        terminations=safety_rules(),
        max_episode_steps=200,
    )
    result = run_episode(env, SafetyFilter(heading_policy(env, math.radians(135)), env))
    assert not result.metrics["collision"] and not result.metrics["out_of_map"]


def test_safe_actions_pass_unchanged() -> None:
    """Far from everything the filtered episode is the policy's, bit for bit."""
    env = OmniPoseEnv(obstacles=[], terminations=safety_rules(), max_episode_steps=120)
    plain = run_episode(env, ReferenceController(env))
    shield = SafetyFilter(ReferenceController(env), env, margin=0.0, rate=1.0)
    filtered = run_episode(env, shield)
    assert shield.interventions == 0
    np.testing.assert_array_equal(plain.path, filtered.path)


def test_closest_allowed_is_the_projection() -> None:
    # one half-plane v_x >= 0: the projection drops the negative part
    assert _closest_allowed(-1.0, 2.0, [(1.0, 0.0, 0.0)]) == pytest.approx((0.0, 2.0))
    # a wedge v_x >= 0, v_y >= 0: the vertex
    assert _closest_allowed(-1.0, -1.0, [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]) == pytest.approx(
        (0.0, 0.0)
    )
    # two conflicting demands (both positive bounds, opposite normals): nothing is allowed
    assert _closest_allowed(0.0, 0.0, [(1.0, 0.0, 0.1), (-1.0, 0.0, 0.1)]) is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"margin": -0.1}, "safety_filter.margin"),
        ({"rate": 0.0}, "safety_filter.rate"),
        ({"rate": 1.5}, "safety_filter.rate"),
    ],
)
def test_bad_settings_name_the_key(kwargs: dict, match: str) -> None:
    env = OmniPoseEnv(obstacles=[])
    with pytest.raises(ValueError, match=match):
        SafetyFilter(ReferenceController(env), env, **kwargs)


def test_needs_wheel_speeds() -> None:
    env = OmniPoseEnv(obstacles=[], action=Heading())
    with pytest.raises(ValueError, match="wheel_speeds"):
        SafetyFilter(lambda obs: np.zeros(1), env)
