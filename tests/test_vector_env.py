"""OmniPoseVectorEnv: each robot's trajectory is OmniPoseEnv's for the same seeds and actions.

Poses and flags are compared exactly; observations, rewards and reward terms to rtol 1e-12
(numpy's atan2 / hypot / tanh / log may differ from ``math``'s in the last bit).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from omegaconf import DictConfig
from test_trainer import compose_tiny

from omniexp.build import make_env, make_vector_env
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rewards import RewardTerm
from omniexp.env.states import GoalObstaclesState, GoalRelativeState, PoseState, StateDefinition
from omniexp.env.terminations import TerminationRule
from omniexp.env.transition import Transition, TransitionBatch
from omniexp.env.vector_env import OmniPoseVectorEnv
from omniexp.sim.world import World, WorldBatch

RTOL, ATOL = 1e-12, 1e-12
RANDOM_TASKS = (
    "env.task.start=random",
    "env.task.target=random",
    "env.task.layout=random",
    "state=goal_obstacles",
    "reward=shaped",
    "termination=pose_reached",
)
CONFIGS = {
    "random_tasks": RANDOM_TASKS,
    "random_tasks_curriculum": (*RANDOM_TASKS, "env.task.obstacle_curriculum_episodes=3"),
    "random_tasks_power_3": (*RANDOM_TASKS, "action.power=3"),
    "random_tasks_path_distance": (*RANDOM_TASKS, "reward.terms.progress.distance=path"),
    "paper": (),
    "paper_near_target": ("env.start=[7.8,7.0,0.0]",),  # inside d0: distance_increase fires
    "paper_previous": ("method=paper_previous",),
    "paper_previous_near_target": ("method=paper_previous", "env.start=[7.2,6.6,0.0]"),
    "exploring_starts": ("env.random_start_prob=0.5", "state=goal_relative"),
}


def cfg_of(name: str, *extra: str) -> DictConfig:
    return compose_tiny("env.max_episode_steps=40", *CONFIGS[name], *extra)


def actions_for(env: OmniPoseEnv, steps: int, n: int, seed: int) -> np.ndarray:
    """(steps, n, act_dim) actions: biased random walks that hit walls and obstacles."""
    rng = np.random.default_rng(seed)
    dim = int(env.action_space.shape[0])  # type: ignore[index]
    bias = rng.uniform(-1, 1, (1, n, dim))
    return np.clip(bias + 0.7 * rng.standard_normal((steps, n, dim)), -1.2, 1.2)


def scalar_next_step(env: OmniPoseEnv, seed: int, actions: np.ndarray) -> list[dict[str, Any]]:
    """One robot under NEXT_STEP autoreset: reset(seed), then per action a step, or after an
    episode end a reset (reward 0, flags False); the record of each."""
    obs, info = env.reset(seed=seed)
    records = [{"obs": obs, "pose": info["pose"], "distance": info["distance"]}]
    done = False
    for action in actions:
        if done:
            obs, info = env.reset()
            records.append({"obs": obs, "pose": info["pose"], "reward": 0.0,
                            "terminated": False, "truncated": False,
                            "distance": info["distance"], "reset": True})  # fmt: skip
            done = False
            continue
        obs, reward, terminated, truncated, info = env.step(action)
        records.append({"obs": obs, "pose": info["pose"].copy(), "reward": reward,
                        "terminated": terminated, "truncated": truncated,
                        "distance": info["distance"], "terms": info["reward_terms"],
                        "termination": info["termination"], "reset": False})  # fmt: skip
        done = terminated or truncated
    return records


def check_robot(records: list[dict[str, Any]], vec: list[dict[str, Any]], i: int) -> None:
    for t, (want, got) in enumerate(zip(records, vec, strict=True)):
        where = f"robot {i}, step {t}"
        np.testing.assert_array_equal(got["pose"][i], want["pose"], err_msg=where)
        np.testing.assert_allclose(got["obs"][i], want["obs"], rtol=RTOL, atol=0, err_msg=where)
        assert math.isclose(got["distance"][i], want["distance"], rel_tol=RTOL), where
        if t == 0:
            continue
        assert got["terminated"][i] == want["terminated"], where
        assert got["truncated"][i] == want["truncated"], where
        assert math.isclose(got["reward"][i], want["reward"], rel_tol=RTOL, abs_tol=ATOL), where
        assert got["stepped"][i] == (not want["reset"]), where
        if want["reset"]:
            continue
        for name, value in want["terms"].items():
            assert math.isclose(got["terms"][name][i], value, rel_tol=RTOL, abs_tol=ATOL), (
                where,
                name,
            )
        assert [k for k, v in got["termination"].items() if v[i]] == want["termination"], where


def vector_rollout(vec: OmniPoseVectorEnv, seed: int, actions: np.ndarray) -> list[dict[str, Any]]:
    obs, info = vec.reset(seed=seed)
    out = [{"obs": obs, "pose": info["pose"], "distance": info["distance"]}]
    for a in actions:
        obs, reward, terminated, truncated, info = vec.step(a)
        out.append({"obs": obs, "pose": info["pose"], "reward": reward, "terminated": terminated,
                    "truncated": truncated, "distance": info["distance"],
                    "terms": info["reward_terms"], "termination": info["termination"],
                    "stepped": info["_reward_terms"]})  # fmt: skip
    return out


@pytest.mark.parametrize("name", list(CONFIGS))
def test_each_robot_is_the_scalar_env_across_autoresets(name: str) -> None:
    cfg = cfg_of(name)
    n, steps, seed = 6, 160, 11
    vec = make_vector_env(cfg, n)
    actions = actions_for(vec.robots[0], steps, n, seed=3)
    got = vector_rollout(vec, seed, actions)
    ends = resets = 0
    for i in range(n):
        records = scalar_next_step(make_env(cfg), seed + i, actions[:, i])
        check_robot(records, got, i)
        ends += sum(bool(r.get("terminated") or r.get("truncated")) for r in records)
        resets += sum(bool(r.get("reset")) for r in records)
    assert ends >= n and resets >= n  # the rollout crossed autoresets
    if "random_tasks" in name:  # robots on their own layouts
        assert len({t.layout_seed for t in vec.tasks}) == n


def test_terminations_of_every_kind_are_covered() -> None:
    """The configurations above end episodes by each rule the comparison relies on."""
    fired: set[str] = set()
    for name in CONFIGS:
        vec = make_vector_env(cfg_of(name), 8)
        actions = actions_for(vec.robots[0], 160, 8, seed=3)
        for step in vector_rollout(vec, 5, actions)[1:]:
            fired |= {k for k, v in step["termination"].items() if v.any()}
            if step["truncated"].any():
                fired.add("truncated")
    assert {"collision", "out_of_map", "distance_increase", "target_region", "truncated"} <= fired


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_equals_gymnasiums_sync_vector_env(mode: AutoresetMode) -> None:
    """The same seeds (seed + i) and autoreset semantics as SyncVectorEnv of OmniPoseEnvs."""
    cfg = cfg_of("random_tasks")
    n = 4
    ours = OmniPoseVectorEnv(n, env=make_env(cfg), autoreset_mode=mode)
    sync = SyncVectorEnv([lambda: make_env(cfg) for _ in range(n)], autoreset_mode=mode)
    assert ours.metadata["autoreset_mode"] is mode
    assert ours.single_observation_space == sync.single_observation_space
    assert ours.observation_space == sync.observation_space
    assert ours.action_space == sync.action_space
    o1, i1 = ours.reset(seed=7)
    o2, i2 = sync.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(i1["layout_seed"], i2["layout_seed"])
    finals = 0
    for a in actions_for(ours.robots[0], 120, n, seed=1):
        o1, r1, te1, tr1, i1 = ours.step(a.astype(np.float32))
        o2, r2, te2, tr2, i2 = sync.step(a.astype(np.float32))
        np.testing.assert_allclose(o1, o2, rtol=RTOL, atol=0)
        np.testing.assert_allclose(r1, r2, rtol=RTOL, atol=ATOL)
        np.testing.assert_array_equal(te1, te2)
        np.testing.assert_array_equal(tr1, tr2)
        np.testing.assert_array_equal(i1["pose"], i2["pose"])
        np.testing.assert_array_equal(i1["_pose"], i2["_pose"])
        if "_reward_terms" in i2:  # absent when every robot reset on this step
            np.testing.assert_array_equal(i1["_reward_terms"], i2["_reward_terms"])
        if "final_obs" in i2:
            finals += int(i2["_final_obs"].sum())
            np.testing.assert_array_equal(i1["_final_obs"], i2["_final_obs"])
            for k in np.flatnonzero(i2["_final_obs"]):
                np.testing.assert_allclose(i1["final_obs"][k], i2["final_obs"][k], rtol=RTOL)
                f1, f2 = i1["final_info"], i2["final_info"]
                assert f1["_pose"][k] and f2["_pose"][k]
                np.testing.assert_array_equal(f1["pose"][k], f2["pose"][k])
                fired = [name for name, flags in f1["termination"].items() if flags[k]]
                assert fired == f2["termination"][k]
                for name, value in f1["reward_terms"].items():
                    assert math.isclose(value[k], f2["reward_terms"][name][k], rel_tol=RTOL)
        else:
            assert "final_obs" not in i1
    assert finals > 0 or mode is AutoresetMode.NEXT_STEP


def test_make_vec_by_id_and_the_registered_step_limit() -> None:
    spec = gym.spec("omniexp/OmniPose-v0")
    assert spec.max_episode_steps == 500 and spec.vector_entry_point is not None
    vec = gym.make_vec("omniexp/OmniPose-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(vec, OmniPoseVectorEnv) and vec.num_envs == 3
    assert vec.max_episode_steps == 500
    assert vec.observation_space.shape == (3, 3) and vec.action_space.shape == (3, 3)
    assert vec.single_action_space.shape == (3,)
    short = gym.make_vec(
        "omniexp/OmniPose-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        max_episode_steps=7,
        obstacles=[],
    )
    short.reset(seed=0)
    for _ in range(6):
        assert not short.step(np.zeros((2, 3)))[3].any()
    assert short.step(np.zeros((2, 3)))[3].all()


def test_time_limit_of_make_does_not_change_episodes() -> None:
    """gymnasium.make's TimeLimit (the registered 500 steps) on the env that truncates at
    500 itself: the same observations, rewards and flags as the bare env, to the last step.
    On a step that terminates exactly at the limit TimeLimit also sets ``truncated``
    (gymnasium's convention; ``terminated`` wins for bootstrapping): checked too."""
    wrapped = gym.make("omniexp/OmniPose-v0", obstacles=[], start=(5.0, 5.0, 0.0))
    assert any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(wrapped))
    bare = OmniPoseEnv(obstacles=[], start=(5.0, 5.0, 0.0))
    rng = np.random.default_rng(0)
    for episode in range(2):  # a truncated episode, then one that leaves the map
        o1, _ = wrapped.reset(seed=episode)
        o2, _ = bare.reset(seed=episode)
        np.testing.assert_array_equal(o1, o2)
        length = 0
        while True:
            a = rng.uniform(-0.05, 0.05, 3) if episode == 0 else np.array([1.0, -1.0, 0.0])
            s1, s2 = wrapped.step(a), bare.step(a)
            length += 1
            np.testing.assert_array_equal(s1[0], s2[0])
            assert s1[1:4] == s2[1:4]
            if s1[2] or s1[3]:
                break
        assert length == 500 if episode == 0 else length < 500
    # an episode that terminates on the very step of the limit: TimeLimit adds truncated
    limit = gym.make("omniexp/OmniPose-v0", max_episode_steps=3, obstacles=[])
    inner = limit.unwrapped
    assert isinstance(inner, OmniPoseEnv)
    bare = OmniPoseEnv(obstacles=[], max_episode_steps=3)
    inner.max_episode_steps = 3  # the env's own limit, as the wrapper's
    for env in (limit, bare):
        env.reset(seed=0)
        base = env.unwrapped
        assert isinstance(base, OmniPoseEnv)
        base.set_state({**base.get_state(), "pose": np.array([9.785, 5.0, 0.0])})
    east = np.array([0.0, 1.0, -1.0])  # +x at 0.036 m per step: out of the map at step 3
    for step in range(1, 4):
        s1, s2 = limit.step(east), bare.step(east)
        np.testing.assert_array_equal(s1[0], s2[0])
        assert s1[1] == s2[1] and s1[2] == s2[2] == (step == 3)
        assert s1[3] == (step == 3) and not s2[3]  # (True, True) vs (True, False)


def _wrappers(env: gym.Env[Any, Any]) -> list[gym.Env[Any, Any]]:
    out = [env]
    while isinstance(env, gym.Wrapper):
        env = env.env
        out.append(env)
    return out


# -- batched pieces against their scalar forms -------------------------------------------


def random_batch(n: int, seed: int) -> TransitionBatch:
    """Transitions mixing far, near and exact-tolerance cases."""
    rng = np.random.default_rng(seed)
    prev = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 10, n), rng.uniform(-9, 9, n)])
    target = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 10, n), rng.uniform(-4, 4, n)])
    pose = prev + rng.normal(0, 0.05, (n, 3))
    near = rng.random(n) < 0.5  # half of them within centimetres and degrees of the target
    pose[near] = target[near] + rng.normal(0, 0.005, (int(near.sum()), 3))
    d = np.hypot(pose[:, 0] - target[:, 0], pose[:, 1] - target[:, 1])
    dp = np.hypot(prev[:, 0] - target[:, 0], prev[:, 1] - target[:, 1])
    err = np.arctan2(np.sin(target[:, 2] - pose[:, 2]), np.cos(target[:, 2] - pose[:, 2]))
    change = np.arctan2(np.sin(pose[:, 2] - prev[:, 2]), np.cos(pose[:, 2] - prev[:, 2]))
    return TransitionBatch(
        prev_pose=prev, pose=pose, target=target, prev_distance=dp, distance=d,
        orientation_error=err, orientation_change=change, collided=rng.random(n) < 0.2,
        out_of_map=rng.random(n) < 0.2, in_region=d <= 0.5,
        region_entered_before=rng.random(n) < 0.5, wheel_speeds=rng.normal(0, 5, (n, 3)),
        step=rng.integers(1, 500, n),
    )  # fmt: skip


def every_term_and_rule() -> tuple[dict[str, RewardTerm], dict[str, TerminationRule]]:
    from omniexp.env.omni_pose_env import paper_rewards, paper_terminations
    from omniexp.env.rewards import NearTargetPenalty, ProgressReward, TimePenalty
    from omniexp.env.shaping import LogPoseProgress, PoseProgress, PoseReachedBonus
    from omniexp.env.terminations import PoseReached, TargetRegion

    terms: dict[str, RewardTerm] = {
        **paper_rewards(),
        "progress": ProgressReward(k=7.0, gamma=0.99),
        "time": TimePenalty(0.5),
        "near_target": NearTargetPenalty(c=2.0, radius=0.5),
        "pose_progress": PoseProgress(),
        "pose_bonus": PoseReachedBonus(position_tol=0.01, orientation_tol_deg=0.5),
        "log_progress": LogPoseProgress(k_logd=1.0, k_logtheta=0.5),
    }
    rules = {
        **paper_terminations(),
        "target_region": TargetRegion(0.5),
        "pose_reached": PoseReached(position_tol=0.01, orientation_tol_deg=0.5),
    }
    return terms, rules


def test_every_term_and_rule_batched_equals_scalar() -> None:
    t = random_batch(4000, seed=0)
    terms, rules = every_term_and_rule()
    for name, term in terms.items():
        scalar = np.array([term(t.transition(i)) for i in range(len(t))])
        batched = term.batch(t)
        assert batched.shape == (len(t),) and batched.dtype == np.float64, name
        np.testing.assert_allclose(batched, scalar, rtol=RTOL, atol=ATOL, err_msg=name)
        assert np.ptp(scalar) > 0 or name == "time", name  # the cases reach both branches
    for name, rule in rules.items():
        scalar_flags = np.array([rule(t.transition(i)) for i in range(len(t))])
        flags = rule.batch(t)
        assert flags.dtype == np.bool_, name
        np.testing.assert_array_equal(flags, scalar_flags, err_msg=name)
        assert 0 < flags.sum() < len(t), name


class Custom(RewardTerm):
    """A term with no batched form: the per-robot fallback."""

    def __call__(self, t: Transition) -> float:
        return float(t.step) * t.distance - (3.0 if t.collided else 0.0)


class CustomRule(TerminationRule):
    def __call__(self, t: Transition) -> bool:
        return t.step % 3 == 0 and t.distance < 6.0


class CustomState(PoseState):
    """A state with no batched form (``_raw_batch`` of the base: the fallback)."""

    _raw_batch = StateDefinition._raw_batch


class SensingCustomState(GoalObstaclesState):
    """An obstacle-sensing state without its batched form: the fallback senses each world."""

    _raw_batch = StateDefinition._raw_batch


def test_fallbacks_for_pieces_without_a_batched_form() -> None:
    t = random_batch(300, seed=1)
    np.testing.assert_array_equal(
        Custom().batch(t), [Custom()(t.transition(i)) for i in range(len(t))]
    )
    np.testing.assert_array_equal(
        CustomRule().batch(t), [CustomRule()(t.transition(i)) for i in range(len(t))]
    )
    cfg = cfg_of("random_tasks")
    base = make_env(cfg)
    for state, twin in ((CustomState(), PoseState()), (SensingCustomState(), GoalObstaclesState())):
        env = OmniPoseEnv(state=state, rewards={"custom": Custom()},
                          terminations={"custom": CustomRule()}, task=base.task_distribution,
                          max_episode_steps=30)  # fmt: skip
        twin_env = OmniPoseEnv(state=twin, rewards={"custom": Custom()},
                               terminations={"custom": CustomRule()},
                               task=base.task_distribution, max_episode_steps=30)  # fmt: skip
        n = 3
        actions = actions_for(env, 70, n, seed=2)
        got = vector_rollout(OmniPoseVectorEnv(n, env=env), 4, actions)
        for i in range(n):
            check_robot(scalar_next_step(twin_env, 4 + i, actions[:, i]), got, i)


@pytest.mark.parametrize("normalize", [False, True])
def test_batched_states_equal_scalar_on_their_own_worlds(normalize: bool) -> None:
    rng = np.random.default_rng(5)
    n = 200
    worlds = [
        World(obstacles=rng.uniform([1, 1, 0.3], [9, 9, 1.2], (int(rng.integers(0, 5)), 3)))
        for _ in range(n)
    ]
    batch = WorldBatch(worlds)
    pose = np.column_stack(
        [rng.uniform(-2, 12, n), rng.uniform(-2, 12, n), rng.uniform(-20, 20, n)]
    )
    target = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 10, n), rng.uniform(-4, 4, n)])
    states = [
        GoalRelativeState(normalize, fine_position_scale=0.05, fine_orientation_scale_deg=2.0),
        GoalObstaclesState(normalize, n_obstacles=3, sensing_range=1.5),
        GoalObstaclesState(normalize, n_obstacles=6, sensing_range=20.0),
        GoalObstaclesState(normalize, n_obstacles=2, sensing_range=1.5, sense_walls=True),
        GoalObstaclesState(normalize, n_obstacles=2, path_direction=True, path_resolution=0.2),
        GoalObstaclesState(normalize, n_obstacles=2, sensing_range=3.0, sense_ahead=True),
    ]
    for state in states:
        state.bind(worlds[0])
        got = state.observe_batch(pose, target, batch)
        for i in range(n):
            state.sense(worlds[i])
            want = state.observe(pose[i], target[i])
            np.testing.assert_allclose(got[i], want, rtol=RTOL, atol=1e-7, err_msg=str(i))


def test_world_batch_flags_equal_scalar_and_grow() -> None:
    rng = np.random.default_rng(6)
    n = 500
    worlds = [World(obstacles=rng.uniform([1, 1, 0.3], [9, 9, 1.5], (3, 3))) for _ in range(n)]
    batch = WorldBatch(worlds)
    start = rng.uniform(-0.5, 10.5, (n, 2))
    end = start + rng.normal(0, 0.6, (n, 2))
    end[:20] = start[:20]  # standing still
    hit = batch.collides(start[:, 0], start[:, 1], end[:, 0], end[:, 1])
    out = batch.out_of_map(end[:, 0], end[:, 1])
    for i in range(n):
        assert hit[i] == worlds[i].collides_one(*start[i], *end[i])
        assert out[i] == worlds[i].out_of_map_one(*end[i])
    assert 0 < hit.sum() < n and 0 < out.sum() < n
    bigger = World(obstacles=rng.uniform([1, 1, 0.3], [9, 9, 1.5], (6, 3)))
    batch.set(7, bigger)  # more obstacles than the padding: every robot re-padded
    assert batch.obstacles.shape == (n, 6, 3) and batch.counts[7] == 6 and batch.counts[8] == 3
    hit = batch.collides(start[:, 0], start[:, 1], end[:, 0], end[:, 1])
    for i in range(n):
        assert hit[i] == (bigger if i == 7 else worlds[i]).collides_one(*start[i], *end[i])


def test_reset_mask_seed_lists_and_errors() -> None:
    cfg = cfg_of("random_tasks")
    vec = make_vector_env(cfg, 3)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((3, 3)))
    obs, _ = vec.reset(seed=[5, 9, 1])
    scalar = make_env(cfg)
    np.testing.assert_array_equal(obs[1], scalar.reset(seed=9)[0])
    before = vec.tasks
    mask = np.array([False, True, False])
    obs2, info = vec.reset(seed=[None, 9, None], options={"reset_mask": mask})
    np.testing.assert_array_equal(info["_layout_seed"], mask)
    np.testing.assert_array_equal(obs2[[0, 2]], obs[[0, 2]])
    np.testing.assert_array_equal(obs2[1], obs[1])  # the same seed: the same task
    assert vec.tasks[0].layout_seed == before[0].layout_seed
    with pytest.raises(ValueError, match="NaN"):
        vec.step(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="num_envs"):
        OmniPoseVectorEnv(0)


def go_to_pose(env: OmniPoseEnv, obs: np.ndarray) -> np.ndarray:
    """A proportional controller on the goal entries (dx_body, dy_body, dtheta) of ``obs``."""
    velocity = np.array([2.0 * obs[0], 2.0 * obs[1], 2.0 * obs[2]], dtype=float)
    a = env.kinematics.inverse(velocity) / env.kinematics.wheel_limit
    return a / max(1.0, float(np.abs(a).max()))


def test_robots_reaching_their_poses_equal_the_scalar_env() -> None:
    """Episodes that end by pose_reached (a controller's actions, replayed in the batch)."""
    cfg = cfg_of("random_tasks", "env.max_episode_steps=150")
    n, steps, seed = 4, 300, 21
    actions = np.zeros((steps, n, 3))
    reached = 0
    for i in range(n):  # record each robot's controller actions on the scalar env
        env = make_env(cfg)
        obs, _ = env.reset(seed=seed + i)
        done = False
        for t in range(steps):
            if done:
                obs, _ = env.reset()
                done = False
                continue
            actions[t, i] = go_to_pose(env, obs)
            obs, _, terminated, truncated, info = env.step(actions[t, i])
            reached += "pose_reached" in info["termination"]
            done = terminated or truncated
    assert reached >= n
    got = vector_rollout(make_vector_env(cfg, n), seed, actions)
    for i in range(n):
        check_robot(scalar_next_step(make_env(cfg), seed + i, actions[:, i]), got, i)
