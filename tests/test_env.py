"""OmniPoseEnv: API checkers, spaces, rendering, bad values, checkpoint state, and a property
test that no step crosses an obstacle or a wall undetected."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import omniexp  # noqa: F401  (registers the env id)
from omniexp.build import ConfigError, make_env
from omniexp.env.actions import Heading, WheelSpeeds
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.states import GoalRelativeState, PoseSinCosState, PoseState, XYState
from omniexp.sim.kinematics import Kinematics

STATES = [XYState, PoseState, PoseSinCosState, GoalRelativeState]
ACTIONS = [WheelSpeeds, Heading]
INFO_KEYS = {
    "reward_terms",
    "distance",
    "orientation_error_deg",
    "collision",
    "out_of_map",
    "in_region",
    "region_entered",
    "wheel_speeds",
    "pose",
    "termination",
    "safety_intervention",
}


# -- API checkers ----------------------------------------------------------------------


@pytest.mark.parametrize("normalize", [False, True])
@pytest.mark.parametrize("action", ACTIONS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("state", STATES, ids=lambda c: c.__name__)
def test_gymnasium_and_sb3_checkers_pass(state: type, action: type, normalize: bool) -> None:
    env = gym.make(
        "omniexp/OmniPose-v0",
        state=state(normalize=normalize),
        action=action(),
        render_mode="rgb_array",
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    # SB3 may warn (e.g. about unnormalised observations); it must not fail
    sb3_check_env(OmniPoseEnv(state=state(normalize=normalize), action=action()), warn=True)


def test_make_by_id_with_defaults_is_the_paper_setup() -> None:
    env = gym.make("omniexp/OmniPose-v0")
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    assert isinstance(base, OmniPoseEnv)
    assert env.observation_space.shape == (3,) and env.action_space.shape == (3,)
    np.testing.assert_allclose(obs, [2.0, 2.0, 0.0])
    np.testing.assert_allclose(base.target, [8.0, 7.2, math.pi / 2])
    assert len(base.world.obstacles) == 4 and base.d0 == 0.5
    assert info["distance"] == pytest.approx(math.hypot(6.0, 5.2))
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert set(info) == INFO_KEYS
    assert set(info["reward_terms"]) == {
        "collision",
        "out_of_map",
        "target_region",
        "orientation",
        "orientation_change",
        "distance",
    }
    assert isinstance(reward, float) and not terminated and not truncated


@pytest.mark.parametrize("state", STATES, ids=lambda c: c.__name__)
def test_observations_stay_in_the_space_even_far_outside(state: type) -> None:
    for normalize in (False, True):
        env = OmniPoseEnv(state=state(normalize=normalize), obstacles=[], terminations={})
        env.reset()
        env.set_state({**env.get_state(), "pose": np.array([-50.0, 70.0, 123.0])})
        obs = env.observe()
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        if normalize:
            assert np.abs(obs).max() <= 1.0


def test_normalised_pose_state_maps_the_bounds_to_unit_box() -> None:
    env = OmniPoseEnv(state=PoseState(normalize=True), obstacles=[])
    obs = env.state_def.observe(np.array([-1.0, 11.0, math.pi / 2]), env.target)
    np.testing.assert_allclose(obs, [-1.0, 1.0, 0.5], atol=1e-6)


def test_goal_relative_state_is_in_the_robot_frame() -> None:
    env = OmniPoseEnv(state=GoalRelativeState(), obstacles=[], start=(7.0, 7.2, 90.0))
    obs, _ = env.reset()
    # the target is 1 m along world +x, which is the robot's -y when theta = 90 deg
    np.testing.assert_allclose(obs, [0.0, -1.0, 0.0, 7.0, 7.2], atol=1e-6)


# -- rendering -------------------------------------------------------------------------


def test_rgb_render_is_an_image_of_the_episode() -> None:
    env = OmniPoseEnv(render_mode="rgb_array")
    env.reset()
    for _ in range(5):
        env.step(env.action_space.sample())
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and min(frame.shape[:2]) >= 200
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 10  # not a blank canvas
    assert OmniPoseEnv().render() is None


# -- bad values ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"dt": -0.1}, "env.dt"),
        ({"dt": 0.0}, "env.dt"),
        ({"d0": 0.0}, "env.d0"),
        ({"d0": -0.5}, "env.d0"),
        ({"max_episode_steps": 0}, "env.max_episode_steps"),
        ({"reward_scale": 0.0}, "reward.scale"),
        ({"width": 0.0}, "env.width"),
        ({"start": (12.0, 2.0, 0.0)}, "env.start"),
        ({"start": (2.0, -1.0, 0.0)}, "env.start"),
        ({"start": (0.05, 5.0, 0.0)}, "env.start"),  # centre inside, disc across the wall
        ({"start": (2.0, 2.0)}, "env.start"),
        ({"target": (8.0, 10.5, 90.0)}, "env.target"),
        ({"obstacles": [[2.0, 2.5, 0.6]]}, "env.start"),  # start inside an obstacle
        ({"obstacles": [[8.0, 7.0, 0.5]]}, "env.target"),
        ({"obstacles": [[1.0, 2.0]]}, "env.obstacles.explicit"),
        ({"clearance": -0.1}, "env.obstacles.clearance"),
        ({"obstacle_diameter_range": (1.0,)}, "env.obstacles.diameter_range"),
        ({"obstacle_count": -1}, "env.obstacles.count"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_values_raise_naming_the_key(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key.replace(".", r"\.")) as info:
        OmniPoseEnv(**kwargs)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "kwargs,key",
    [
        ({"wheel_radius": 0.0}, "env.kinematics.wheel_radius"),
        ({"wheel_radius": -0.04}, "env.kinematics.wheel_radius"),
        ({"body_radius": 0.0}, "env.kinematics.body_radius"),
        ({"body_radius": -0.1}, "env.kinematics.body_radius"),
    ],
)
def test_bad_geometry_raises_naming_the_key(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        OmniPoseEnv(kinematics=Kinematics(**kwargs))


@pytest.mark.parametrize(
    "override,key",
    [
        ("env.dt=-0.1", "env.dt"),
        ("env.d0=0", "env.d0"),
        ("env.kinematics.wheel_radius=0", "env.kinematics.wheel_radius"),
        ("env.kinematics.body_radius=-1", "env.kinematics.body_radius"),
        ("env.start=[20,2,0]", "env.start"),
    ],
)
def test_bad_values_from_the_config_name_the_key(compose_cfg, override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        make_env(compose_cfg(override))


def test_bad_actions_and_reset_options_are_rejected() -> None:
    env = OmniPoseEnv(obstacles=[[5.0, 5.0, 1.0]])
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match=r"env\.start"):
        env.reset(options={"start": (5.0, 5.0, 0.0)})  # inside the obstacle
    with pytest.raises(ValueError, match=r"env\.target"):
        env.reset(options={"target": (-1.0, 5.0, 0.0)})


def test_reset_options_move_start_and_target() -> None:
    env = OmniPoseEnv(obstacles=[])
    obs, info = env.reset(options={"start": (3.0, 4.0, 45.0), "target": (3.0, 5.0, 0.0)})
    np.testing.assert_allclose(obs, [3.0, 4.0, math.pi / 4], atol=1e-6)
    assert info["distance"] == pytest.approx(1.0)
    assert info["orientation_error_deg"] == pytest.approx(-45.0)
    np.testing.assert_allclose(env.reset()[0], obs)  # kept for later episodes


# -- single-robot path == batched kinematics -------------------------------------------

wheel = st.floats(-30.0, 30.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(["paper", "exact"]),
    st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-100, 100)),
    st.tuples(wheel, wheel, wheel),
    st.floats(0.001, 2.0),
)
def test_scalar_step_equals_batched_step(
    variant: str, pose: tuple, wheels: tuple, dt: float
) -> None:
    kin = Kinematics(variant=variant)  # type: ignore[arg-type]
    batched = kin.step(np.array([pose]), np.array([wheels]), dt)[0]
    np.testing.assert_allclose(kin.step_one(pose, wheels, dt), batched, rtol=1e-12, atol=1e-12)
    body = np.array(wheels) / 10.0
    np.testing.assert_allclose(kin.inverse_one(*body), kin.inverse(body), rtol=1e-12, atol=1e-12)


def test_env_step_follows_eq1_and_eq7() -> None:
    env = OmniPoseEnv(kinematics=Kinematics(variant="exact"), obstacles=[], terminations={})
    env.reset()
    rng = np.random.default_rng(0)
    pose = env.pose
    for _ in range(50):
        action = rng.uniform(-1.2, 1.2, 3).astype(np.float32)
        info = env.step(action)[4]
        wheels = env.kinematics.wheel_limit * np.clip(action.astype(float), -1, 1)
        np.testing.assert_allclose(info["wheel_speeds"], wheels)
        pose = env.kinematics.step(pose[None], wheels[None], env.dt)[0]
        np.testing.assert_allclose(info["pose"], pose, rtol=1e-12, atol=1e-12)


def test_heading_moves_a_fixed_step_and_reports_matching_wheel_speeds() -> None:
    env = OmniPoseEnv(action=Heading(step_length=0.1), obstacles=[], start=(5, 5, 30.0))
    env.reset()
    info = env.step(np.array([0.5], dtype=np.float32))[4]  # phi = 90 deg
    np.testing.assert_allclose(info["pose"], [5.0, 5.1, math.radians(30.0)], atol=1e-12)
    body = env.kinematics.forward(info["wheel_speeds"])
    theta = math.radians(30.0)
    world = [
        body[0] * math.cos(theta) - body[1] * math.sin(theta),
        body[0] * math.sin(theta) + body[1] * math.cos(theta),
    ]
    np.testing.assert_allclose(np.array(world) * env.dt, [0.0, 0.1], atol=1e-12)
    assert body[2] == pytest.approx(0.0, abs=1e-12)


# -- checkpoint state ------------------------------------------------------------------


def test_get_state_set_state_continues_exactly() -> None:
    env = OmniPoseEnv(layout_seed=3)
    env.reset()
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (20, 3)).astype(np.float32)
    for a in actions[:10]:
        env.step(a)
    snapshot = env.get_state()
    first = [env.step(a) for a in actions[10:]]
    fresh = OmniPoseEnv(layout_seed=3)
    fresh.set_state(snapshot)
    second = [fresh.step(a) for a in actions[10:]]
    for (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) in zip(first, second, strict=True):
        np.testing.assert_array_equal(o1, o2)
        assert (r1, t1, u1, i1["distance"]) == (r2, t2, u2, i2["distance"])
    np.testing.assert_array_equal(env.path, fresh.path)
    assert env.path.shape == (21, 3)


# -- property test: no NaN, nothing crossed undetected ---------------------------------

unit = st.one_of(
    st.sampled_from([-1.0, 1.0, 0.0]),
    st.floats(-1.0, 1.0),
    st.sampled_from([-math.inf, math.inf, -7.5, 7.5]),  # clipped to the box
)
segments = st.lists(st.tuples(st.tuples(unit, unit, unit), st.integers(1, 40)), max_size=12)


def swept_clearance(env: OmniPoseEnv, start: np.ndarray, end: np.ndarray, n: int = 64):
    """Minimum obstacle clearance and wall margin over n + 1 points of the segment."""
    points = start[:2] + np.linspace(0.0, 1.0, n + 1)[:, None] * (end[:2] - start[:2])
    w, r = env.world, env.world.robot_radius
    walls = np.minimum.reduce(
        [
            points[:, 0] - r,
            w.width - r - points[:, 0],
            points[:, 1] - r,
            w.height - r - points[:, 1],
        ]
    )
    return env.world.obstacle_clearance(points).min(), walls.min()


@settings(max_examples=40, deadline=None)
@given(
    variant=st.sampled_from(["paper", "exact"]),
    heading=st.booleans(),
    dt=st.sampled_from([0.1, 0.5, 1.0]),
    layout_seed=st.integers(0, 2**31 - 1),
    start=st.tuples(st.floats(1.0, 9.0), st.floats(1.0, 9.0), st.floats(-180.0, 180.0)),
    plan=segments,
)
def test_no_nan_and_no_obstacle_or_wall_crossed_undetected(
    variant: str, heading: bool, dt: float, layout_seed: int, start: tuple, plan: list
) -> None:
    env = OmniPoseEnv(
        kinematics=Kinematics(variant=variant),  # type: ignore[arg-type]
        action=Heading(step_length=0.3) if heading else WheelSpeeds(),
        dt=dt,
        start=start,
        obstacle_count=10,
        obstacle_diameter_range=(0.3, 1.5),
        layout_seed=layout_seed,
        clearance=0.0,
        terminations={},  # drive on through everything, so every kind of step is checked
        max_episode_steps=10_000,
    )
    env.reset()
    bound = env.action_def.max_step_length(env.kinematics, dt)
    prev = env.pose
    for action, repeat in plan:
        a = np.array(action[:1] if heading else action, dtype=np.float64)
        for _ in range(repeat):
            obs, reward, _, _, info = env.step(a)
            pose = info["pose"]
            assert np.isfinite(obs).all() and np.isfinite(pose).all() and math.isfinite(reward)
            assert env.observation_space.contains(obs)
            assert np.isfinite(info["wheel_speeds"]).all()
            assert math.hypot(*(pose[:2] - prev[:2])) <= bound + 1e-12
            if not heading:
                assert np.abs(info["wheel_speeds"]).max() <= env.kinematics.wheel_limit
            obstacle, wall = swept_clearance(env, prev, pose)
            if obstacle < -1e-9:
                assert info["collision"], (prev, pose)
            if info["collision"]:  # and no false alarm beyond the sampling resolution
                assert obstacle < math.hypot(*(pose[:2] - prev[:2])) / 64 + 1e-9
            start_inside = not env.world.out_of_map_one(prev[0], prev[1])
            if start_inside and wall < -1e-9:
                assert info["out_of_map"], (prev, pose)
            assert info["out_of_map"] == env.world.out_of_map_one(pose[0], pose[1])
            prev = pose


def test_full_speed_step_through_a_thin_obstacle_is_caught() -> None:
    # dt = 1 s at full speed moves 0.73 m, three robot diameters: only a swept test sees
    # the 2 cm post that lies across the middle of the step
    env = OmniPoseEnv(
        kinematics=Kinematics(variant="exact"),
        dt=1.0,
        obstacles=[[2.363, 2.13, 0.01]],
        start=(2.0, 2.0, 0.0),
    )
    env.reset()
    _, reward, terminated, _, info = env.step(np.array([0.0, 1.0, -1.0], dtype=np.float32))
    assert info["pose"][0] == pytest.approx(2.0 + 0.04 * 2 / 3 * math.sqrt(3) * 5 * math.pi)
    assert env.world.obstacle_clearance(info["pose"][None, :2])[0] > 0  # end point is clear
    assert info["collision"] and terminated and info["termination"] == ["collision"]
    assert reward <= -1000.0


def test_wheel_power_map_widens_the_slow_actions_and_keeps_full_speed() -> None:
    """``action.power`` p: wheel speed = limit * sign(a) |a|^p; p = 1 is the paper's map."""
    a = np.array([-1.5, -0.5, 0.0, 0.2, 1.0])
    np.testing.assert_array_equal(WheelSpeeds().wheel_fraction(a), np.clip(a, -1, 1))
    cubic = WheelSpeeds(power=3.0)
    np.testing.assert_allclose(cubic.wheel_fraction(a), [-1.0, -0.125, 0.0, 0.008, 1.0])
    np.testing.assert_allclose(cubic.action_for(cubic.wheel_fraction(a)), np.clip(a, -1, 1))
    pose = (5.0, 5.0, 0.0)
    kin = Kinematics()
    for action in ([0.5, -0.5, 0.25], [2.0, -0.1, 0.0]):
        _, wheels = cubic.apply(pose, np.array(action), kin, 0.1)
        want = kin.wheel_limit * cubic.wheel_fraction(np.array(action))
        np.testing.assert_allclose(wheels, want)
        _, batch = cubic.apply_batch(np.array([pose]), np.array([action]), kin, 0.1)
        np.testing.assert_allclose(batch[0], want)
    with pytest.raises(ValueError, match=r"action\.power"):
        WheelSpeeds(power=0.0)
