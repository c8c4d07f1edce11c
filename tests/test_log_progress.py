"""Log-progress shaping (``reward=shaped``'s LogPoseProgress): the same pay for halving the
distance or the orientation error at every scale."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_rewards_terminations import transition

from omniexp.env.shaping import LogPoseProgress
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
