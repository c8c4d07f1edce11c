"""The safety filter keeps any policy off obstacles and walls and leaves safe actions alone."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_trainer import compose_tiny, run_tiny
from test_vector_env import actions_for

from omniexp.build import ConfigError, make_env, make_vector_env
from omniexp.config import validate
from omniexp.controllers.reference import ReferenceController
from omniexp.env.actions import Heading, WheelSpeeds
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import run_episode
from omniexp.env.safety import SafetyFilter, _closest_allowed
from omniexp.env.terminations import OnCollision, OnOutOfMap
from omniexp.evaluate import main as evaluate_main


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
    env.safety_filter = shield = SafetyFilter(margin=0.02, rate=0.3)
    safe = run_episode(env, heading_policy(env, 0.0))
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
    env.safety_filter = SafetyFilter(margin=0.05, rate=1.0)
    for angle in np.linspace(0.0, 2 * math.pi, 8, endpoint=False):
        result = run_episode(env, heading_policy(env, float(angle)))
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
        safety_filter=SafetyFilter(),
    )
    result = run_episode(env, heading_policy(env, math.radians(135)))
    assert not result.metrics["collision"] and not result.metrics["out_of_map"]


def test_safe_actions_pass_unchanged() -> None:
    """Far from everything the filtered episode is the policy's, bit for bit."""
    env = OmniPoseEnv(obstacles=[], terminations=safety_rules(), max_episode_steps=120)
    plain = run_episode(env, ReferenceController(env))
    env.safety_filter = shield = SafetyFilter(margin=0.0, rate=1.0)
    filtered = run_episode(env, ReferenceController(env))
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
        ({"margin": -0.1}, "env.safety_filter.margin"),
        ({"rate": 0.0}, "env.safety_filter.rate"),
        ({"rate": 1.5}, "env.safety_filter.rate"),
    ],
)
def test_bad_settings_name_the_key(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SafetyFilter(**kwargs)


def test_needs_wheel_speeds() -> None:
    with pytest.raises(ValueError, match=r"env\.safety_filter: needs the wheel_speeds action"):
        OmniPoseEnv(obstacles=[], action=Heading(), safety_filter=SafetyFilter())


RANDOM_TASKS = (
    "env.task.start=random",
    "env.task.target=random",
    "env.task.layout=random",
    "state=goal_obstacles",
    "env.max_episode_steps=60",
)


def test_the_config_key_puts_it_into_every_robot_of_the_vector_env() -> None:
    """``env.safety_filter.enabled``: each robot of the vector env is its scalar env with the
    filter, across autoresets; random walks that crash without it never crash with it."""
    n, steps, seed = 6, 150, 4
    plain = make_vector_env(compose_tiny(*RANDOM_TASKS), n)
    cfg = compose_tiny(*RANDOM_TASKS, "env.safety_filter.enabled=true")
    vec = make_vector_env(cfg, n)
    assert vec.safety_filter is not None and plain.safety_filter is None
    actions = actions_for(vec.robots[0], steps, n, seed=3)
    unsafe = {"plain": 0, "filtered": 0}
    for name, env in (("plain", plain), ("filtered", vec)):
        env.reset(seed=seed)
        for a in actions:
            _, _, _, _, info = env.step(a)
            unsafe[name] += int((info["collision"] | info["out_of_map"]).sum())
    assert unsafe["plain"] > 0 and unsafe["filtered"] == 0
    assert 0 < vec.safety_filter.interventions < vec.safety_filter.steps
    vec.reset(seed=seed)
    poses = [vec.step(a)[4]["pose"].copy() for a in actions]
    for i in range(n):
        single = make_env(cfg)
        single.reset(seed=seed + i)
        done = False
        for t, a in enumerate(actions[:, i]):
            if done:  # NEXT_STEP autoreset: the vector env resets this robot on this step
                single.reset()
                done = False
                np.testing.assert_array_equal(poses[t][i], single.pose)
                continue
            _, _, terminated, truncated, info = single.step(a)
            np.testing.assert_array_equal(poses[t][i], info["pose"], err_msg=f"robot {i} {t}")
            done = terminated or truncated


def test_a_bad_config_value_is_one_line_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"env.safety_filter.rate: must be in \(0, 1\]"):
        validate(compose_tiny("env.safety_filter.enabled=true", "env.safety_filter.rate=2"))


def test_a_run_trained_with_the_filter_is_tested_and_evaluated_with_it(tmp_path: Path) -> None:
    """``env.safety_filter.enabled``: the run's own test set has no unsafe end, evaluate
    uses the run's filter by default and takes it out with ``--no-safety-filter``."""
    run_dir = tmp_path / "run"
    metrics = run_tiny(
        run_dir, *RANDOM_TASKS[:4], "env.num_envs=2", "env.safety_filter.enabled=true"
    )
    assert metrics["test_collision_rate"] == metrics["test_out_of_map_rate"] == 0.0
    assert evaluate_main([str(run_dir), "--episodes", "4"]) == 0
    own = json.loads((run_dir / "evaluation.json").read_text())
    assert own["policy"].endswith("+safety_filter") and own["safety_filter"]["steps"] > 0
    assert evaluate_main([str(run_dir), "--episodes", "4", "--no-safety-filter"]) == 0
    bare = json.loads((run_dir / "evaluation_no_safety_filter.json").read_text())
    assert bare["safety_filter"] is None and not bare["policy"].endswith("+safety_filter")
    assert [e["start"] for e in bare["episodes"]] == [e["start"] for e in own["episodes"]]


def test_only_obstacles_within_reach_change_an_action() -> None:
    """Random poses and actions on random layouts: the filter's action equals its action on
    the world with only the obstacles within :meth:`SafetyFilter.reach` of the disc (and
    none where even those are out of reach); the reach is 0.16 m for the defaults."""
    from omniexp.sim.world import World

    env = OmniPoseEnv(layout_seed=3)
    shield = SafetyFilter()
    reach = shield.reach(env.kinematics, env.dt)
    assert reach == pytest.approx(0.02 + 0.4189 * 0.1 / 0.3, abs=1e-3)
    rng = np.random.default_rng(0)
    world = env.world
    changed = 0
    for _ in range(3000):
        x, y = rng.uniform(0.2, 9.8, 2)
        if world.obstacle_clearance(np.array([[x, y]]))[0] < 0:
            continue
        action = rng.uniform(-1, 1, 3)
        pose = (float(x), float(y), float(rng.uniform(-np.pi, np.pi)))
        full = shield(pose, action, world, env.kinematics, env.action_def, env.dt)
        gaps = np.hypot(world.obstacles[:, 0] - x, world.obstacles[:, 1] - y)
        near = world.obstacles[gaps - world.obstacles[:, 2] - world.robot_radius < reach]
        local = World(width=world.width, height=world.height, obstacles=near)
        np.testing.assert_array_equal(
            full, shield(pose, action, local, env.kinematics, env.action_def, env.dt)
        )
        changed += full is not action
    assert changed > 0


PENALTY = "+reward.terms.safety={_target_:omniexp.env.rewards.SafetyInterventionPenalty,c:10.0}"


def test_the_penalty_charges_each_change_the_filter_made() -> None:
    """``SafetyInterventionPenalty``: ``-c |f(a) - f(filter(a))|`` on the steps the filter
    changed (``info["safety_intervention"]``, wheel-speed fractions) and 0 on the others."""
    from omniexp.env.rewards import SafetyInterventionPenalty

    env = OmniPoseEnv(
        obstacles=[[5.0, 2.0, 1.0]],
        start=(2.0, 2.0, 0.3),
        target=(8.0, 8.0, 0.0),
        terminations=safety_rules(),
        rewards={"safety": SafetyInterventionPenalty(c=10.0)},
        max_episode_steps=300,
        safety_filter=SafetyFilter(),
    )
    policy = heading_policy(env, 0.0)  # full speed into the obstacle
    obs, _ = env.reset()
    changes = []
    for _ in range(120):
        pose = env.pose
        action = policy(obs)
        filtered = env.safety_filter(
            tuple(pose), action, env.world, env.kinematics, env.action_def, env.dt
        )
        obs, reward, *_, info = env.step(action)
        want = math.dist(action.astype(float).tolist(), np.asarray(filtered).tolist())
        assert info["safety_intervention"] == pytest.approx(want, abs=1e-12)
        assert reward == info["reward_terms"]["safety"] == -10.0 * info["safety_intervention"]
        changes.append(info["safety_intervention"])
    assert changes[0] == 0.0 and max(changes) > 0.5  # free at first, then pushing on the disc
    assert 2 * sum(c > 0 for c in changes) == env.safety_filter.interventions  # ours + env's


def test_the_penalty_without_the_filter_is_a_one_line_error() -> None:
    with pytest.raises(ConfigError, match=r"reward.terms.safety: charges for the safety filter"):
        make_env(compose_tiny(*RANDOM_TASKS, "reward=shaped", PENALTY))


def test_the_vector_env_charges_each_robot_as_its_scalar_env() -> None:
    """Rewards and changes of every robot equal its scalar env's, across autoresets."""
    n, seed = 4, 5
    cfg = compose_tiny(*RANDOM_TASKS, "reward=shaped", "env.safety_filter.enabled=true", PENALTY)
    vec = make_vector_env(cfg, n)
    actions = actions_for(vec.robots[0], 120, n, seed=2)
    vec.reset(seed=seed)
    steps = [vec.step(a) for a in actions]
    assert sum((s[4]["safety_intervention"] > 0).sum() for s in steps) > 0
    for i in range(n):
        single = make_env(cfg)
        single.reset(seed=seed + i)
        done = False
        for t, a in enumerate(actions[:, i]):
            if done:
                single.reset()
                done = False
                continue
            _, reward, terminated, truncated, info = single.step(a)
            # rewards to rtol 1e-12 as in test_vector_env.py (batched terms round differently)
            assert steps[t][1][i] == pytest.approx(reward, rel=1e-12, abs=1e-12), (i, t)
            assert steps[t][4]["safety_intervention"][i] == info["safety_intervention"]
            done = terminated or truncated


def test_relabelled_copies_keep_the_penalty(tmp_path: Path) -> None:
    """HER's copies are charged as the env charged the step (the change does not depend on
    the target), and a run with the penalty and relabelling resumes bit for bit."""
    from omniexp.train.hindsight import Hindsight

    cfg = compose_tiny(*RANDOM_TASKS, "reward=shaped", "env.safety_filter.enabled=true", PENALTY)
    from omniexp.env.tasks import Task

    env = make_env(cfg)
    disc = np.array([[5.0, 5.0, 1.0]])
    obs, _ = env.reset(options={"task": Task(np.array([3.3, 5, 0]), np.array([8, 8, 0]), disc, 0)})
    her, policy = Hindsight(env, 2), heading_policy(env, 0.0)  # into the disc
    for _ in range(40):
        action = policy(obs)
        obs, _, terminated, truncated, info = env.step(action)
        her.record(action, info)
        if terminated or truncated:
            break
    charged = [t for t, c in enumerate(her.interventions) if c > 0]
    assert charged
    t = charged[0]
    copy = her._transition(env.path, t, env.path[-1])
    assert copy.intervention == her.interventions[t]
    assert env.rewards["safety"](copy) == -10.0 * her.interventions[t]
    state = her.state_dict()
    again = Hindsight(env, 2)
    again.load_state_dict(state)
    assert again.interventions == her.interventions
    del state["interventions"]  # a checkpoint from before the penalty
    again.load_state_dict(state)
    assert again.interventions == [0.0] * len(her.actions)


def test_a_run_with_the_penalty_and_relabelling_resumes_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from test_trainer import run_killed_and_resumed

    overrides = [
        *RANDOM_TASKS,
        "reward=shaped",
        "termination=pose_reached",
        "env.safety_filter.enabled=true",
        PENALTY,
        "agent.her.goals=2",
        "env.num_envs=2",
        "trainer.checkpoint_interval=50",
    ]
    got, want = run_killed_and_resumed(tmp_path, monkeypatch, overrides, 250)
    assert got == want


def test_the_vector_env_leaves_the_callers_actions_alone() -> None:
    cfg = compose_tiny(*RANDOM_TASKS, "env.safety_filter.enabled=true")
    vec = make_vector_env(cfg, 3)
    actions = actions_for(vec.robots[0], 40, 3, seed=2).astype(float)
    given = actions.copy()
    vec.reset(seed=5)
    for a in actions:
        vec.step(a)
    assert vec.safety_filter.interventions > 0
    np.testing.assert_array_equal(actions, given)
