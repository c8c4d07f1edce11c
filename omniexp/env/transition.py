"""The record of one environment step that reward terms and termination rules read."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Transition:
    """What one step did, in world units (m, rad). Poses are (x, y, theta), theta unwrapped.

    Attributes:
        prev_pose, pose: pose before and after the step, shape (3,).
        target: target pose, shape (3,).
        prev_distance, distance: distance [m] from robot centre to target before / after.
        orientation_error: wrap(theta_target - theta) after the step [rad], in [-pi, pi].
        orientation_change: wrap(theta - theta_prev) over the step [rad].
        collided: the robot's disc touched an obstacle during the step.
        out_of_map: the robot's disc crossed a wall.
        in_region: distance <= d0 after the step.
        region_entered_before: the robot had been inside d0 before this step.
        wheel_speeds: the wheel speeds actually applied [rad/s], shape (3,).
        step: index of this step in the episode, from 1.
    """

    prev_pose: np.ndarray
    pose: np.ndarray
    target: np.ndarray
    prev_distance: float
    distance: float
    orientation_error: float
    orientation_change: float
    collided: bool
    out_of_map: bool
    in_region: bool
    region_entered_before: bool
    wheel_speeds: np.ndarray
    step: int

    @property
    def prev_orientation_error(self) -> float:
        """wrap(theta_target - theta_prev) before the step [rad], in [-pi, pi]."""
        delta = float(self.target[2] - self.prev_pose[2])
        return math.atan2(math.sin(delta), math.cos(delta))
