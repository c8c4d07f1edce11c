"""Reward terms beyond the paper's Eq. 8-9, for the learning-quality work.

They follow the minimum-time formulation: progress toward the target pose is paid as it is
made, reaching the pose (within a tolerance) pays a bonus and ends the episode through the
``pose_reached`` termination rule. None of them is used by the ``paper`` presets.
"""

from __future__ import annotations

import math

import numpy as np

from omniexp.env.rewards import RewardTerm
from omniexp.env.transition import Transition, TransitionBatch


class PoseProgress(RewardTerm):
    """``k_d (d_prev - d) + k_theta (|e_prev| - |e|)``: progress in position [m] and in
    wrapped orientation error e [rad] over one step (Ng et al. 1999 shaping, gamma = 1)."""

    def __init__(self, k_d: float = 10.0, k_theta: float = 2.0) -> None:
        for key, value in (("k_d", k_d), ("k_theta", k_theta)):
            if not value >= 0:
                raise ValueError(f"reward.{key}: must be >= 0, got {value}")
        self.k_d, self.k_theta = float(k_d), float(k_theta)

    def __call__(self, t: Transition) -> float:
        prev_error = abs(t.prev_orientation_error)
        return self.k_d * (t.prev_distance - t.distance) + self.k_theta * (
            prev_error - abs(t.orientation_error)
        )

    def batch(self, t: TransitionBatch) -> np.ndarray:
        prev_error = np.abs(t.prev_orientation_error)
        return self.k_d * (t.prev_distance - t.distance) + self.k_theta * (
            prev_error - np.abs(t.orientation_error)
        )


class PoseReachedBonus(RewardTerm):
    """``value`` on the step position and orientation are both within tolerance."""

    def __init__(
        self, value: float = 100.0, position_tol: float = 0.01, orientation_tol_deg: float = 0.5
    ) -> None:
        if not position_tol > 0:
            raise ValueError(f"reward.position_tol: must be > 0, got {position_tol}")
        if not orientation_tol_deg > 0:
            raise ValueError(f"reward.orientation_tol_deg: must be > 0, got {orientation_tol_deg}")
        self.value = float(value)
        self.position_tol = float(position_tol)
        self.orientation_tol = math.radians(orientation_tol_deg)

    def __call__(self, t: Transition) -> float:
        reached = (
            t.distance <= self.position_tol and abs(t.orientation_error) <= self.orientation_tol
        )
        return self.value if reached else 0.0

    def batch(self, t: TransitionBatch) -> np.ndarray:
        reached = (t.distance <= self.position_tol) & (
            np.abs(t.orientation_error) <= self.orientation_tol
        )
        return np.where(reached, self.value, 0.0)


class LogPoseProgress(RewardTerm):
    """``k_logd ln((d_prev + eps_d) / (d + eps_d)) + k_logtheta ln((|e_prev| + eps_theta) /
    (|e| + eps_theta))``: progress in log-distance [m] and log-orientation error [rad].

    Halving the error pays the same at every scale, so the last centimetres and degrees are
    worth as much as the first metres (the linear :class:`PoseProgress` pays ~0 there). It
    is a difference of potentials, so oscillating about the target earns nothing.
    """

    def __init__(
        self,
        k_logd: float = 0.0,
        k_logtheta: float = 0.0,
        eps_d: float = 0.005,
        eps_theta_deg: float = 0.25,
    ) -> None:
        for key, value in (("k_logd", k_logd), ("k_logtheta", k_logtheta)):
            if not value >= 0:
                raise ValueError(f"reward.{key}: must be >= 0, got {value}")
        for key, value in (("eps_d", eps_d), ("eps_theta_deg", eps_theta_deg)):
            if not value > 0:
                raise ValueError(f"reward.{key}: must be > 0, got {value}")
        self.k_logd, self.k_logtheta = float(k_logd), float(k_logtheta)
        self.eps_d, self.eps_theta = float(eps_d), math.radians(eps_theta_deg)

    def __call__(self, t: Transition) -> float:
        prev_error = abs(t.prev_orientation_error)
        position = math.log((t.prev_distance + self.eps_d) / (t.distance + self.eps_d))
        orientation = math.log(
            (prev_error + self.eps_theta) / (abs(t.orientation_error) + self.eps_theta)
        )
        return self.k_logd * position + self.k_logtheta * orientation

    def batch(self, t: TransitionBatch) -> np.ndarray:
        prev_error = np.abs(t.prev_orientation_error)
        position = np.log((t.prev_distance + self.eps_d) / (t.distance + self.eps_d))
        orientation = np.log(
            (prev_error + self.eps_theta) / (np.abs(t.orientation_error) + self.eps_theta)
        )
        return self.k_logd * position + self.k_logtheta * orientation
