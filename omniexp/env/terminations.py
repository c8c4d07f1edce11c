"""Termination rules: each returns True when the episode must end on this step.

An ended episode is ``terminated`` (no bootstrap). The step limit is not a rule here: it
truncates, and the env reports it as ``truncated``. :meth:`TerminationRule.batch` decides
for N robots at once (bool (N,)); a rule without one falls back to calling itself per robot.
"""

from __future__ import annotations

import numpy as np

from omniexp.env.transition import Transition, TransitionBatch


class TerminationRule:
    """Base class: one reason to end an episode.

    Subclasses implement ``__call__`` (one robot) and may override :meth:`batch` (N robots);
    the default :meth:`batch` calls ``__call__`` per robot.
    """

    def __call__(self, t: Transition) -> bool:
        raise NotImplementedError

    def batch(self, t: TransitionBatch) -> np.ndarray:
        """The rule for N robots, bool (N,): ``__call__`` per robot unless overridden."""
        return np.array([bool(self(one)) for one in t.transitions()], dtype=bool)


class OnCollision(TerminationRule):
    """End when the robot touched an obstacle."""

    def __call__(self, t: Transition) -> bool:
        return t.collided

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return t.collided.copy()


class OnOutOfMap(TerminationRule):
    """End when the robot's disc crossed a wall."""

    def __call__(self, t: Transition) -> bool:
        return t.out_of_map

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return t.out_of_map.copy()


class TargetRegion(TerminationRule):
    """The previous method [16]: end on entering the target region, d <= d0."""

    def __init__(self, d0: float = 0.5) -> None:
        if not d0 > 0:
            raise ValueError(f"env.d0: must be > 0, got {d0}")
        self.d0 = float(d0)

    def __call__(self, t: Transition) -> bool:
        return t.distance <= self.d0

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return t.distance <= self.d0


class DistanceIncrease(TerminationRule):
    """The paper's rule (section 3.2): once inside d0, end as soon as the distance grows."""

    def __call__(self, t: Transition) -> bool:
        return t.region_entered_before and t.distance > t.prev_distance

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return t.region_entered_before & (t.distance > t.prev_distance)


class PoseReached(TerminationRule):
    """End when position and orientation are both within tolerance (a success stop)."""

    def __init__(self, position_tol: float = 0.02, orientation_tol_deg: float = 1.0) -> None:
        if not position_tol > 0:
            raise ValueError(f"termination.position_tol: must be > 0, got {position_tol}")
        if not orientation_tol_deg > 0:
            raise ValueError(
                f"termination.orientation_tol_deg: must be > 0, got {orientation_tol_deg}"
            )
        self.position_tol = float(position_tol)
        self.orientation_tol = float(orientation_tol_deg) * 3.141592653589793 / 180.0

    def __call__(self, t: Transition) -> bool:
        return t.distance <= self.position_tol and abs(t.orientation_error) <= self.orientation_tol

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return (t.distance <= self.position_tol) & (
            np.abs(t.orientation_error) <= self.orientation_tol
        )
