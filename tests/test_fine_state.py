"""Fine goal features of the goal-relative states: centimetre resolution beside the coarse
entries."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from omniexp.env import OmniPoseEnv
from omniexp.env.states import GoalObstaclesState, GoalRelativeState


def test_fine_features_resolve_centimetres_and_keep_the_coarse_entries() -> None:
    coarse = GoalRelativeState(normalize=True)
    fine = GoalRelativeState(normalize=True, fine_position_scale=0.2, fine_orientation_scale_deg=10)
    env_coarse = OmniPoseEnv(state=coarse)
    env_fine = OmniPoseEnv(state=fine)
    assert fine.names[:5] == coarse.names and fine.names[5:] == (
        "dx_fine",
        "dy_fine",
        "dtheta_fine",
    )
    target = (8.0, 7.2, math.pi / 2)
    a = fine.observe((7.99, 7.2, math.pi / 2), target)
    b = fine.observe((7.98, 7.2, math.pi / 2), target)
    np.testing.assert_array_equal(a[:5], coarse.observe((7.99, 7.2, math.pi / 2), target))
    # facing +y, a world-x offset is a body-y offset: 1 cm more of it moves the fine entry
    # by ~0.05, the normalised coarse one by < 0.001
    assert abs(b[1] - a[1]) < 1e-3 and abs(b[6] - a[6]) > 0.04
    assert env_fine.observation_space.shape == (8,) and env_coarse.observation_space.shape == (5,)
    tilted = fine.observe((8.0, 7.2, math.pi / 2 - math.radians(1)), target)
    assert tilted[7] == pytest.approx(math.tanh(0.1), abs=1e-6)


def test_fine_features_sit_before_the_obstacle_entries_and_pass_the_env_checker() -> None:
    state = GoalObstaclesState(
        normalize=True, fine_position_scale=0.2, fine_orientation_scale_deg=10
    )
    assert state.names[5:8] == ("dx_fine", "dy_fine", "dtheta_fine")
    assert state.names[8] == "obstacle0_dx" and state.dim == 8 + 3 * state.n_obstacles
    env = OmniPoseEnv(state=state)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def test_fine_scales_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match=r"state\.fine_position_scale"):
        GoalRelativeState(fine_position_scale=-0.1)
