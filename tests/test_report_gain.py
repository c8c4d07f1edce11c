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
