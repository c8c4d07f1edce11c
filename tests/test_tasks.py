"""Task distributions and the evaluation sets drawn from them (omniexp/env/tasks.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_trainer import compose_tiny, run_killed_and_resumed

from omniexp.build import ConfigError, make_env, make_trainer
from omniexp.env.tasks import LAYOUT_SEEDS, episode_set
from omniexp.sim.widest import widest_path_clearance

RANDOM = ["env.task.start=random", "env.task.target=random", "env.task.layout=random"]


def _key(task: Any) -> tuple:
    return (task.layout_seed, *np.round(task.start, 9), *np.round(task.target, 9))


def test_evaluation_sets_are_fixed_by_their_seeds_and_disjoint() -> None:
    env = make_env(compose_tiny(*RANDOM), evaluation=True)
    dist, fixed = env.task_distribution, env.configured_task
    val = episode_set(dist, fixed, 1, 30, "validation")
    assert [_key(t) for t in val] == [
        _key(t) for t in episode_set(dist, fixed, 1, 30, "validation")
    ]
    assert [_key(t) for t in val] != [
        _key(t) for t in episode_set(dist, fixed, 3, 30, "validation")
    ]
    test = episode_set(dist, fixed, 1, 30, "test")  # the same seed, another stream
    assert not {_key(t) for t in val} & {_key(t) for t in test}
    for tasks, split in ((val, "validation"), (test, "test")):
        low, high = LAYOUT_SEEDS[split]
        assert all(low <= t.layout_seed < high for t in tasks)
    for t in val + test:  # free poses, far enough apart
        world = dist.world(t.obstacles)
        for pose in (t.start, t.target):
            assert world.obstacle_clearance(pose[None, :2])[0] > dist.pose_margin
            assert not world.out_of_map(pose[None, :2])[0]
        assert math.dist(t.start[:2], t.target[:2]) >= dist.min_target_distance


def test_the_paper_task_is_evaluated_from_random_starts_on_its_own_layout() -> None:
    env = make_env(compose_tiny(), evaluation=True)
    dist, fixed = env.task_distribution, env.configured_task
    tasks = episode_set(dist, fixed, 1, 10, "validation")
    assert all(t.obstacles is fixed.obstacles and t.layout_seed == 0 for t in tasks)
    assert all(np.array_equal(t.target, fixed.target) for t in tasks)
    assert len({tuple(t.start) for t in tasks}) == 10
    assert not any(np.array_equal(t.start, fixed.start) for t in tasks)


def test_training_episodes_draw_layouts_from_the_training_range_only() -> None:
    env = make_env(compose_tiny(*RANDOM))
    env.reset(seed=5)
    seen, sensed = set(), []
    for _ in range(40):
        obs, info = env.reset()
        seen.add(info["layout_seed"])
        assert env.world.obstacles.shape == (4, 3)
        sensed.append(obs[-6:].copy())  # the two nearest obstacles: they change with the layout
    low, high = LAYOUT_SEEDS["train"]
    assert len(seen) == 40 and all(low <= s < high for s in seen)
    assert len({tuple(s) for s in sensed}) > 1


def test_a_fixed_task_draws_nothing_new() -> None:
    """The default task is the paper's: every reset gives the configured start and layout."""
    env = make_env(compose_tiny())
    first, _ = env.reset(seed=0)
    obstacles = env.world.obstacles
    for _ in range(3):
        obs, _ = env.reset()
        np.testing.assert_array_equal(obs, first)
        assert env.world.obstacles is obstacles


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("env.task.min_target_distance=100", r"env\.task\.min_target_distance: must be in \[0, "),
        ("env.task.layout=sometimes", r"env\.task\.layout: must be one of fixed, random"),
        ("env.task.pose_margin=4.0", r"env\.task\.start: no free pose"),
        (
            "env.task.distance_curriculum_episodes=-1",
            r"env\.task\.distance_curriculum_episodes: must be >= 0",
        ),
        (
            "env.task.distance_curriculum_episodes=5 env.task.curriculum_start_distance=1.0",
            r"env\.task\.curriculum_start_distance: must be > env\.task\.min_target_distance",
        ),
        ("env.task.tight_fraction=1.5", r"env\.task\.tight_fraction: must be in \[0, 1\]"),
        (
            "env.task.tight_fraction=0.5 env.task.tight_margin=0.1",
            r"env\.task\.tight_margin: must be > env\.task\.pose_margin",
        ),
    ],
)
def test_impossible_task_settings_are_one_line_config_errors(
    override: str, match: str, tmp_path: Path
) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        make_trainer(compose_tiny(*RANDOM, *override.split()), tmp_path)
    assert "\n" not in str(info.value)


def test_randomized_tasks_resume_bit_for_bit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    overrides = [*RANDOM, "trainer.checkpoint_interval=50", "trainer.test_episodes=20"]
    # step 250: mid-episode (100-step episodes end earlier or at 100, 200, ...)
    got, want = run_killed_and_resumed(tmp_path, monkeypatch, overrides, 250)
    assert got == want
    for name in ("evaluations.jsonl", "test_episodes.jsonl"):
        assert (tmp_path / "cut" / name).read_text() == (tmp_path / "whole" / name).read_text()
    rows = [
        json.loads(r) for r in (tmp_path / "whole/test_episodes.jsonl").read_text().splitlines()
    ]
    low, high = LAYOUT_SEEDS["test"]
    assert len(rows) == 20 and all(low <= r["layout_seed"] < high for r in rows)


def test_the_obstacle_curriculum_grows_training_layouts_and_resumes() -> None:
    cfg = compose_tiny(*RANDOM, "env.task.obstacle_curriculum_episodes=8")
    env = make_env(cfg)
    env.reset(seed=1)  # training task 0
    counts = [len(env.world.obstacles)]
    for _ in range(11):
        env.reset()
        counts.append(len(env.world.obstacles))
    assert counts == [round(4 * min(1, k / 8)) for k in range(12)]
    assert counts[0] == 0 and counts[-1] == 4
    state = env.get_state()
    again = make_env(cfg)
    again.reset(seed=99)
    again.set_state(state)
    env.reset(), again.reset()
    np.testing.assert_array_equal(env.world.obstacles, again.world.obstacles)
    # evaluation episodes always have every obstacle
    tasks = episode_set(env.task_distribution, env.configured_task, 1, 5, "validation")
    assert all(len(t.obstacles) == 4 for t in tasks)


@pytest.mark.parametrize("parts", [RANDOM, ["env.task.start=random"]], ids=["random", "to_fixed"])
def test_the_distance_curriculum_bounds_training_tasks_only(parts: list[str]) -> None:
    cfg = compose_tiny(*parts, "env.task.distance_curriculum_episodes=20")
    env = make_env(cfg)
    dist = env.task_distribution
    diagonal = math.hypot(10, 10)
    bounds = [dist.curriculum_max_distance(k) for k in range(22)]
    assert bounds[0] == 2.0 and bounds[10] == pytest.approx(2.0 + (diagonal - 2.0) / 2)
    assert bounds[20] is None and bounds[21] is None  # no bound from episode 20 on
    env.reset(seed=3)
    apart = [math.dist(env.start[:2], env.target[:2])]
    for _ in range(19):
        env.reset()
        apart.append(math.dist(env.start[:2], env.target[:2]))
    assert all(1.0 <= d <= b for d, b in zip(apart, bounds, strict=False))
    # the same draws without the curriculum go farther than its first bounds
    free = make_env(compose_tiny(*parts))
    free.reset(seed=3)
    far = [math.dist(free.start[:2], free.target[:2])]
    for _ in range(4):
        free.reset()
        far.append(math.dist(free.start[:2], free.target[:2]))
    assert max(far) > 2.5 and max(apart[:5]) <= 2.0 + 4 * (diagonal - 2.0) / 20
    # evaluation episodes are never bounded, and resumed envs continue the schedule
    tasks = episode_set(dist, env.configured_task, 1, 20, "validation")
    assert max(math.dist(t.start[:2], t.target[:2]) for t in tasks) > 2.5
    state = env.get_state()
    again = make_env(cfg)
    again.reset(seed=99)
    again.set_state(state)
    env.reset(), again.reset()
    np.testing.assert_array_equal(env.target, again.target)


def _end_margins(env: Any) -> tuple[float, float]:
    """The start's and target's own margins [m] to the nearest obstacle or edge."""
    gaps = env.task_distribution.world(env.world.obstacles).clearance(
        np.array([env.start[:2], env.target[:2]])
    )
    return float(gaps[0]), float(gaps[1])


def test_tight_tasks_are_drawn_as_often_as_configured_in_training_only() -> None:
    cfg = compose_tiny(*RANDOM, "env.task.tight_fraction=1.0")
    env = make_env(cfg)
    env.reset(seed=4)
    margins = [_end_margins(env)]
    rooms = [widest_path_clearance(env.world, env.start, env.target, resolution=0.05)]
    for _ in range(29):
        env.reset()
        margins.append(_end_margins(env))
        rooms.append(widest_path_clearance(env.world, env.start, env.target, resolution=0.05))
    # every task has an end between pose_margin and tight_margin, so little room on the way
    assert all(min(m) < 0.25 and min(m) > 0.2 for m in margins)
    assert max(rooms) < 0.25 + 0.05
    # the end is chosen evenly: both starts and targets are the tight one
    assert sum(m[0] < 0.25 for m in margins) >= 5 and sum(m[1] < 0.25 for m in margins) >= 5

    def tight_share(fraction: float) -> float:
        env = make_env(compose_tiny(*RANDOM, f"env.task.tight_fraction={fraction}"))
        env.reset(seed=5)
        tight = [min(_end_margins(env)) < 0.25]
        for _ in range(199):
            env.reset()
            tight.append(min(_end_margins(env)) < 0.25)
        return float(np.mean(tight))

    plain, half = tight_share(0.0), tight_share(0.5)
    assert plain < 0.25 and 0.4 < half < 0.75  # plain ~0.1, half ~0.5 + 0.5 * plain
    # evaluation sets are drawn from the plain distribution, the option or not
    plain_env = make_env(compose_tiny(*RANDOM))
    for split in ("validation", "test"):
        a = episode_set(env.task_distribution, env.configured_task, 1, 10, split)
        b = episode_set(plain_env.task_distribution, plain_env.configured_task, 1, 10, split)
        assert [_key(t) for t in a] == [_key(t) for t in b]


def test_a_tight_draw_without_a_random_end_is_the_plain_one() -> None:
    env = make_env(compose_tiny("env.task.layout=random"))  # fixed start and target
    dist, fixed = env.task_distribution, env.configured_task
    assert not dist.draw_tight(np.random.default_rng(0))
    plain = dist.sample(np.random.default_rng(1), fixed)
    tight = dist.sample(np.random.default_rng(1), fixed, tight=True)
    assert _key(plain) == _key(tight)


def test_tight_tasks_resume_with_the_env() -> None:
    cfg = compose_tiny(*RANDOM, "env.task.tight_fraction=0.5")
    env = make_env(cfg)
    env.reset(seed=6)
    for _ in range(3):
        env.reset()
    again = make_env(cfg)
    again.reset(seed=99)
    again.set_state(env.get_state())
    for _ in range(5):
        env.reset(), again.reset()
        np.testing.assert_array_equal(env.start, again.start)
        np.testing.assert_array_equal(env.target, again.target)
