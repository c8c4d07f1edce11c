"""Hindsight relabelling (omniexp/train/hindsight.py): relabelled transitions are the ones
the env would have produced for the relabelled target, and runs with it resume exactly."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_rewards_terminations import FORWARD
from test_trainer import compose_tiny, run_killed_and_resumed, run_tiny

from omniexp.agents.replay import ReplayBuffer
from omniexp.build import ConfigError, make_env, make_trainer
from omniexp.env import OmniPoseEnv
from omniexp.env.tasks import Task
from omniexp.sim.geodesic import PATH_FIELDS, in_sight
from omniexp.train.hindsight import Hindsight

ANY_POSE = [
    "state=goal_obstacles",
    "reward=shaped",
    "termination=pose_reached",
    "reward.k_logd=2.0",
    "reward.k_logtheta=1.0",
    "state.fine_position_scale=0.2",
    "state.fine_orientation_scale_deg=10",
    "env.task.start=random",
    "env.task.target=random",
    "env.task.layout=random",
]


def _episode(env: Any, seed: int, steps: int) -> tuple[list, Hindsight]:
    """A random-action episode; returns its real transitions and the recorder."""
    rng = np.random.default_rng(seed)
    her = Hindsight(env, 2)
    obs, _ = env.reset(seed=seed)
    real = []
    for _ in range(steps):
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        next_obs, reward, terminated, truncated, info = env.step(action)
        her.record(action, info)
        real.append((obs, action, reward, next_obs, terminated))
        obs = next_obs
        if terminated or truncated:
            break
    return real, her


@pytest.mark.parametrize(
    "progress",
    [
        ["reward.terms.progress.distance=euclidean"],
        ["reward.terms.progress.distance=path"],
        ["reward.terms.progress.distance=path", "reward.terms.progress.crash_progress=false"],
        ["reward.terms.progress.distance=path", "reward.terms.progress.clearance=0.1"],
    ],
)
def test_relabelling_with_the_episode_target_reproduces_the_env_transitions(
    progress: list[str],
) -> None:
    env = make_env(compose_tiny(*ANY_POSE, *progress))
    real, her = _episode(env, 3, 60)
    path, target = env.path, env.target
    for t, (obs, _action, reward, next_obs, terminated) in enumerate(real):
        trans = her._transition(path, t, target)
        got = env.reward_scale * sum(term(trans) for term in env.rewards.values())
        assert got == reward
        assert any(rule(trans) for rule in env.terminations.values()) == terminated
        np.testing.assert_array_equal(env.state_def.observe(path[t], target), obs)
        np.testing.assert_array_equal(env.state_def.observe(path[t + 1], target), next_obs)


def test_future_goals_come_from_later_in_the_episode_and_reaching_one_ends_it() -> None:
    env = make_env(compose_tiny(*ANY_POSE))
    real, her = _episode(env, 4, 40)
    buffer = ReplayBuffer(1000, env.observation_space.shape[0], 3)
    stored = her.relabel(buffer, np.random.default_rng(0))
    steps = len(real)
    assert stored == len(buffer) == 2 * steps
    assert her.actions == []  # cleared for the next episode
    # each copy's action is its transition's; the goal of a copy whose target is the pose
    # after its own step is reached: the bonus is paid and the copy terminates
    np.testing.assert_array_equal(buffer.actions[:stored:2], np.stack([r[1] for r in real]))
    path = env.path
    for i in range(stored):
        t = i // 2
        # the relabelled goal is one of the later poses: the observation at it is "reached"
        later = [env.state_def.observe(path[t + 1], path[j + 1]) for j in range(t, steps)]
        assert any(np.array_equal(buffer.next_obs[i], o) for o in later)
    reached = buffer.terminated[:stored] == 1.0
    assert reached.any() and (buffer.rewards[:stored][reached] >= 100.0).all()


def test_final_strategy_relabels_with_the_last_pose() -> None:
    env = make_env(compose_tiny(*ANY_POSE))
    real, her = _episode(env, 5, 30)
    her.strategy = "final"
    buffer = ReplayBuffer(1000, env.observation_space.shape[0], 3)
    her.relabel(buffer, np.random.default_rng(0))
    last = env.path[-1]
    want = [env.state_def.observe(env.path[t + 1], last) for t in range(len(real))]
    np.testing.assert_array_equal(buffer.next_obs[: 2 * len(real) : 2], np.stack(want))
    assert buffer.terminated[2 * len(real) - 1] == 1.0  # the last step reaches its own pose


def test_line_of_sight_keeps_the_copies_whose_target_every_pose_sees() -> None:
    """With ``line_of_sight`` the copies are those of the same draws whose target is in sight
    of every pose their 3-step return reads; their path distance rewards are the straight
    distance ones, so no distance field is built for a relabelled target."""
    overrides = [*ANY_POSE, "agent.n_step=3", "reward.terms.progress.distance=path"]
    env = make_env(compose_tiny(*overrides))
    for seed in range(20):  # straight-driving episodes until one has copies out of sight
        rng = np.random.default_rng(seed)
        her = Hindsight(env, 2, n_step=3, gamma=0.98)
        env.reset(seed=seed)
        bias = rng.uniform(-1, 1, 3)
        for _ in range(150):
            action = np.clip(bias + 0.3 * rng.standard_normal(3), -1, 1).astype(np.float32)
            *_, terminated, truncated, info = env.step(action)
            her.record(action, info)
            if terminated or truncated:
                break
        path, steps = env.path, len(her.actions)
        later = np.random.default_rng(0).integers(np.arange(steps)[:, None], steps, (steps, 2))
        seen = [her._sighted(path, t, later[t]) for t in range(steps)]
        if not all(s.all() for s in seen):
            break
    else:
        pytest.fail("no episode has a relabelled target out of sight")
    kept = [(t, g) for t in range(steps) for g in range(2) if seen[t][g]]
    recorded = her.state_dict()
    buffers = {}
    for sight in (False, True):
        her.load_state_dict(recorded)
        her.line_of_sight = sight
        PATH_FIELDS.clear()
        buffers[sight] = ReplayBuffer(1000, env.observation_space.shape[0], 3, discounts=True)
        assert her.relabel(buffers[sight], np.random.default_rng(0)) == len(buffers[sight])
    every, sighted = buffers[False], buffers[True]
    assert len(every) == 2 * steps and len(sighted) == len(kept) < len(every)
    rows = [2 * t + g for t, g in kept]
    np.testing.assert_array_equal(sighted.obs[: len(rows)], every.obs[rows])
    np.testing.assert_array_equal(sighted.rewards[: len(rows)], every.rewards[rows])
    assert len(PATH_FIELDS) == 0  # no field for a relabelled target was built
    for t, g in kept:
        window = path[t : min(t + 3, steps) + 1, :2]
        goal = path[later[t][g] + 1, :2]
        assert in_sight(env.world, window, goal).all()


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["agent.her.goals=4"], "agent.her.goals"),  # the paper's state does not see the target
        ([*ANY_POSE, "agent.her.goals=-1"], "agent.her.goals"),
        ([*ANY_POSE, "agent.her.goals=2", "agent.her.strategy=episode"], "agent.her.strategy"),
    ],
)
def test_impossible_relabelling_settings_name_the_key(
    overrides: list[str], key: str, tmp_path: Path
) -> None:
    with pytest.raises(ConfigError, match=key) as err:
        make_trainer(compose_tiny(*overrides), tmp_path)
    assert "\n" not in str(err.value)


def test_a_run_with_relabelling_resumes_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    overrides = [*ANY_POSE, "agent.her.goals=3", "trainer.checkpoint_interval=50"]

    def mid_episode(trainer: Any) -> None:  # the episode's steps are in the checkpoint
        assert trainer.hindsight.actions

    got, want = run_killed_and_resumed(tmp_path, monkeypatch, overrides, 250, mid_episode)
    assert got == want
    for name in ("evaluations.jsonl", "test_episodes.jsonl"):
        assert (tmp_path / "cut" / name).read_text() == (tmp_path / "whole" / name).read_text()
    # relabelling changed the run: the same run without it learns from other data
    plain = run_tiny(tmp_path / "plain", *ANY_POSE, "trainer.checkpoint_interval=50")
    plain = {k: v for k, v in plain.items() if k in want}
    assert json.dumps(plain, sort_keys=True) != json.dumps(want, sort_keys=True)


def _on_one_disc(
    overrides: list[str], start: tuple[float, float], target: tuple[float, float]
) -> OmniPoseEnv:
    """The env of ``overrides`` reset to one episode from ``start`` to ``target`` (x, y [m],
    heading 0) round a disc of radius 1 m at (5, 5)."""
    env = make_env(compose_tiny(*overrides))
    task = Task(
        start=np.array([*start, 0.0]),
        target=np.array([*target, 0.0]),
        obstacles=np.array([[5.0, 5.0, 1.0]]),
        layout_seed=0,
    )
    env.reset(options={"task": task})
    return env


def test_crash_in_sight_keeps_the_copies_of_the_steps_before_a_collision(
    tmp_path: Path,
) -> None:
    """A collision's pose sees nothing: ``line_of_sight`` drops every copy whose 3-step return
    reads it; with a progress that pays nothing on a crash (``crash_progress=false``, which
    makes the trainer set ``crash_in_sight``) those copies are kept and need no field."""
    overrides = [
        *ANY_POSE,
        "agent.n_step=3",
        "agent.her.goals=2",
        "agent.her.line_of_sight=true",
        "reward.terms.progress.distance=path",
        "reward.terms.progress.crash_progress=false",
    ]
    trainer = make_trainer(compose_tiny(*overrides), tmp_path)
    assert trainer.hindsight.crash_in_sight
    # straight into an obstacle that blocks the way to the target
    env = _on_one_disc(overrides, (3.3, 5.0), (8.0, 5.0))
    her = Hindsight(env, 2, n_step=3, gamma=0.98, line_of_sight=True)
    info: dict[str, Any] = {"collision": False}
    while not info["collision"]:
        *_, terminated, _, info = env.step(FORWARD)
        her.record(FORWARD, info)
    assert terminated
    # the step before the collision, relabelled with its own pose: its return reads the crash
    t = len(her.actions) - 2
    goals = np.array([t, t])
    assert not her._sighted(env.path, t, goals).any()
    her.crash_in_sight = True
    assert her._sighted(env.path, t, goals).all()
    PATH_FIELDS.clear()
    buffer = ReplayBuffer(1000, env.observation_space.shape[0], 3, discounts=True)
    her.relabel(buffer, np.random.default_rng(0))
    assert len(buffer) > 0 and len(PATH_FIELDS) == 0  # no field was built


def test_line_of_sight_keeps_the_progress_clearance(tmp_path: Path) -> None:
    """With a clearance the path distance is straight only where the segment keeps it, so
    HER's sight keeps it too (the trainer passes it): a target seen past an obstacle closer
    than the margin is out of sight."""
    overrides = [
        *ANY_POSE,
        "agent.her.goals=2",
        "agent.her.line_of_sight=true",
        "reward.terms.progress.distance=path",
        "reward.terms.progress.clearance=0.1",
    ]
    assert make_trainer(compose_tiny(*overrides), tmp_path).hindsight.sight_clearance == 0.1
    env = _on_one_disc(overrides, (3.0, 6.2), (8.0, 8.0))
    her = Hindsight(env, 1, line_of_sight=True)
    # poses along y = 6.2, past the disc's top 0.075 m clear of it
    path = np.array([[3.0, 6.2, 0.0], [4.0, 6.2, 0.0], [6.0, 6.2, 0.0], [7.0, 6.2, 0.0]])
    goal = np.array([1])  # relabelled with path[2] = (6, 6.2), seen past the top
    assert her._sighted(path, 0, goal).all()
    her.sight_clearance = 0.1
    assert not her._sighted(path, 0, goal).any()


def test_a_run_with_path_distance_and_line_of_sight_resumes_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    overrides = [
        *ANY_POSE,
        "agent.her.goals=2",
        "agent.her.line_of_sight=true",
        "reward.terms.progress.distance=path",
        "trainer.checkpoint_interval=50",
    ]
    got, want = run_killed_and_resumed(tmp_path, monkeypatch, overrides, 250)
    assert got == want


def test_validate_knows_the_strategies_the_relabeller_has() -> None:
    from omniexp.config import _HER_STRATEGY
    from omniexp.train.hindsight import STRATEGIES

    check, allowed = _HER_STRATEGY
    assert all(check(s) for s in STRATEGIES) and allowed == "one of " + ", ".join(STRATEGIES)
