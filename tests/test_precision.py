"""The precision options: log-progress shaping, fine goal features, long sweep folder names."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from test_rewards_terminations import transition

from omniexp.config import MAX_JOB_DIR_NAME, job_dir
from omniexp.env import OmniPoseEnv
from omniexp.env.shaping import LogPoseProgress
from omniexp.env.states import GoalObstaclesState, GoalRelativeState
from omniexp.env.transition import Transition


def _transition(
    prev_xy: tuple[float, float], xy: tuple[float, float], theta: float, prev_theta: float
) -> Transition:
    """A step toward the target (0, 0, 0) from ``prev_xy`` / ``prev_theta`` [m, rad]."""
    return transition(
        prev_pose=np.array([*prev_xy, prev_theta]),
        pose=np.array([*xy, theta]),
        target=np.array([0.0, 0.0, 0.0]),
        prev_distance=float(np.hypot(*prev_xy)),
        distance=float(np.hypot(*xy)),
        orientation_error=math.atan2(math.sin(-theta), math.cos(-theta)),
    )


def test_log_progress_pays_the_same_for_halving_at_every_scale() -> None:
    term = LogPoseProgress(k_logd=1.0, eps_d=1e-9)
    far = term(_transition((4.0, 0.0), (2.0, 0.0), 0.0, 0.0))
    near = term(_transition((0.04, 0.0), (0.02, 0.0), 0.0, 0.0))
    assert far == pytest.approx(math.log(2.0))
    assert near == pytest.approx(far)


def test_log_progress_orientation_uses_wrapped_errors_and_cancels_on_a_round_trip() -> None:
    term = LogPoseProgress(k_logtheta=2.0)
    # error from 20 deg to 10 deg, across the wrap (theta near 2 pi)
    forward = term(
        _transition(
            (1.0, 0.0), (1.0, 0.0), 2 * math.pi - math.radians(10), 2 * math.pi - math.radians(20)
        )
    )
    eps = math.radians(0.25)
    assert forward == pytest.approx(
        2.0 * math.log((math.radians(20) + eps) / (math.radians(10) + eps))
    )
    back = term(
        _transition(
            (1.0, 0.0), (1.0, 0.0), 2 * math.pi - math.radians(20), 2 * math.pi - math.radians(10)
        )
    )
    assert forward + back == pytest.approx(0.0)


@pytest.mark.parametrize(
    "kwargs, key",
    [({"k_logd": -1.0}, "reward.k_logd"), ({"eps_d": 0.0}, "reward.eps_d")],
)
def test_log_progress_rejects_bad_values(kwargs: dict, key: str) -> None:
    with pytest.raises(ValueError, match=key):
        LogPoseProgress(**kwargs)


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


def test_long_override_folder_names_are_cut_with_a_distinguishing_hash() -> None:
    base = ",".join(f"reward.term_{i}.coefficient={i}" for i in range(20))
    a, b = job_dir(base + ",x=1", 3), job_dir(base + ",x=2", 3)
    name_a, seed_a = a.split("/")
    assert seed_a == "seed=3" and len(name_a.encode()) <= MAX_JOB_DIR_NAME
    assert a != b
    assert job_dir("agent=td3", 0) == "agent=td3/seed=0"
