"""``python -m omniexp.report.gain``: the heading-error multiplier of one greedy step at the
target, read off a policy whose gain is known."""

from __future__ import annotations

import numpy as np
import pytest

from omniexp.env import OmniPoseEnv
from omniexp.env.states import GoalRelativeState
from omniexp.env.tasks import TaskDistribution, episode_set
from omniexp.report import gain


def _proportional(env: OmniPoseEnv, k: float):
    """Turns in place by k times the heading error (obs[2] = wrap(theta_t - theta)) per step."""

    def policy(obs: np.ndarray) -> np.ndarray:
        omega = k * float(obs[2]) / env.dt
        wheels = np.array(env.kinematics.inverse_one(0.0, 0.0, omega))
        return (wheels / env.kinematics.wheel_limit).astype(np.float32)

    return policy


@pytest.mark.parametrize("k", [0.5, 1.0, 1.5, 2.5])
def test_the_multiplier_of_a_proportional_turn_is_one_minus_its_gain(k: float) -> None:
    env = OmniPoseEnv(state=GoalRelativeState(), task=TaskDistribution(layout="random"))
    tasks = episode_set(env.task_distribution, env.configured_task, 2, 3, "test")
    m = gain.heading_multipliers(env, _proportional(env, k), tasks, [0.5, 2.0])
    assert m.shape == (3, 4)
    np.testing.assert_allclose(m, 1.0 - k, atol=1e-6)


def test_runs_without_a_checkpoint_are_a_one_line_error(tmp_path, capsys) -> None:
    assert gain.main([str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_the_rotation_direction_turns_in_place_counter_clockwise() -> None:
    env = OmniPoseEnv(state=GoalRelativeState(), task=TaskDistribution(layout="random"))
    env.reset(seed=0)
    before = env.path[-1].copy()
    env.step((0.1 * gain.rotation_direction(env)).astype(np.float32))
    after = env.path[-1]
    np.testing.assert_allclose(after[:2], before[:2], atol=1e-12)
    assert after[2] > before[2]


def test_the_critic_row_reads_the_best_scored_rotation_not_the_actor() -> None:
    """A critic that scores the step landing on the target heading best gives m ~ 0 beside a
    proportional actor that overshoots (k = 2.5: m = -1.5)."""
    env = OmniPoseEnv(state=GoalRelativeState(), task=TaskDistribution(layout="random"))
    tasks = episode_set(env.task_distribution, env.configured_task, 2, 3, "test")
    u = gain.rotation_direction(env)
    env.reset(seed=0)
    theta0 = float(env.path[-1][2])
    env.step(u.astype(np.float32))
    turn_per_unit = float(env.path[-1][2]) - theta0  # [rad] per unit along u in one step

    def q(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return -((obs[:, 2] - turn_per_unit * (actions @ u)) ** 2)

    actor = _proportional(env, 2.5)
    np.testing.assert_allclose(gain.heading_multipliers(env, actor, tasks, [2.0]), -1.5, atol=1e-6)
    m = gain.critic_multipliers(env, actor, q, tasks, [2.0])
    assert m.shape == (3, 2)
    # the sweep's spacing (0.01 along u) bounds how close to 0 the best scored step lands
    assert np.all(np.abs(m) <= 0.5 * 0.01 * abs(turn_per_unit) / np.radians(2.0) + 1e-9)
