"""Reward terms of the paper's Eq. 8-9 with Table 4's values; the env sums them.

Each term is a small callable ``term(transition) -> float``; :meth:`RewardTerm.batch` is the
same for N robots at once (:class:`~omniexp.env.transition.TransitionBatch` -> (N,) array),
the same arithmetic on arrays; a term without one falls back to calling itself per robot.
Which terms a run uses, and their coefficients, come from the ``reward`` config group; a
term not listed is not paid.
Signs: Table 4 lists positive coefficients k4..k6, and the text calls R4-R6 penalties, so
the terms pay ``-k * quantity``. Angles are wrapped before they are penalised.
"""

from __future__ import annotations

import numpy as np

from omniexp.env.transition import Transition, TransitionBatch


class RewardTerm:
    """Base class: one additive reward term.

    Subclasses implement ``__call__`` (one robot) and may override :meth:`batch` (N robots);
    the default :meth:`batch` calls ``__call__`` per robot.
    """

    def __call__(self, t: Transition) -> float:
        raise NotImplementedError

    def batch(self, t: TransitionBatch) -> np.ndarray:
        """The term for N robots, float64 (N,): ``__call__`` per robot unless overridden."""
        return np.array([self(one) for one in t.transitions()], dtype=float)


def _non_negative(key: str, value: float) -> float:
    if not value >= 0:
        raise ValueError(f"reward.{key}: must be >= 0, got {value}")
    return float(value)


class CollisionPenalty(RewardTerm):
    """R1: ``value`` (Table 4: -1000) on the step the robot hits an obstacle."""

    def __init__(self, value: float = -1000.0) -> None:
        self.value = float(value)

    def __call__(self, t: Transition) -> float:
        return self.value if t.collided else 0.0

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return np.where(t.collided, self.value, 0.0)


class OutOfMapPenalty(RewardTerm):
    """R2: ``value`` (Table 4: -1000) on the step the robot leaves the map."""

    def __init__(self, value: float = -1000.0) -> None:
        self.value = float(value)

    def __call__(self, t: Transition) -> float:
        return self.value if t.out_of_map else 0.0

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return np.where(t.out_of_map, self.value, 0.0)


class TargetRegionBonus(RewardTerm):
    """R3 (Eq. 9): ``min(k3 / d, cap)`` while d <= d0, else 0. Paid on every such step."""

    def __init__(self, k3: float = 10.0, d0: float = 0.5, cap: float = 1000.0) -> None:
        self.k3 = _non_negative("k3", k3)
        if not d0 > 0:
            raise ValueError(f"env.d0: must be > 0, got {d0}")
        self.d0 = float(d0)
        self.cap = _non_negative("cap", cap)

    def __call__(self, t: Transition) -> float:
        if t.distance > self.d0:
            return 0.0
        return min(self.k3 / max(t.distance, 1e-12), self.cap)

    def batch(self, t: TransitionBatch) -> np.ndarray:
        bonus = np.minimum(self.k3 / np.maximum(t.distance, 1e-12), self.cap)
        return np.where(t.distance > self.d0, 0.0, bonus)


class OrientationPenalty(RewardTerm):
    """R4: ``-k4 * |wrap(theta_t - theta)|`` [rad]."""

    def __init__(self, k4: float = 5.0) -> None:
        self.k4 = _non_negative("k4", k4)

    def __call__(self, t: Transition) -> float:
        return -self.k4 * abs(t.orientation_error)

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return -self.k4 * np.abs(t.orientation_error)


class OrientationChangePenalty(RewardTerm):
    """R5: ``-k5 * |wrap(theta_i - theta_(i-1))|`` [rad]."""

    def __init__(self, k5: float = 20.0) -> None:
        self.k5 = _non_negative("k5", k5)

    def __call__(self, t: Transition) -> float:
        return -self.k5 * abs(t.orientation_change)

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return -self.k5 * np.abs(t.orientation_change)


class DistancePenalty(RewardTerm):
    """R6: ``-k6 * d`` [m]."""

    def __init__(self, k6: float = 3.0) -> None:
        self.k6 = _non_negative("k6", k6)

    def __call__(self, t: Transition) -> float:
        return -self.k6 * t.distance

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return -self.k6 * t.distance


class ProgressReward(RewardTerm):
    """Potential-based shaping ``k * (d_prev - gamma d)``: pays progress toward the target.

    Not in the paper; an option for the learning-quality work (Ng et al. 1999: it leaves
    the optimal policy unchanged).
    """

    def __init__(self, k: float = 10.0, gamma: float = 1.0) -> None:
        self.k = _non_negative("k", k)
        self.gamma = float(gamma)

    def __call__(self, t: Transition) -> float:
        return self.k * (t.prev_distance - self.gamma * t.distance)

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return self.k * (t.prev_distance - self.gamma * t.distance)


class TimePenalty(RewardTerm):
    """``-c`` per step: pays for reaching the target sooner (not in the paper)."""

    def __init__(self, c: float = 1.0) -> None:
        self.c = _non_negative("c", c)

    def __call__(self, t: Transition) -> float:
        return -self.c

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return np.full(len(t), -self.c)


class NearTargetPenalty(RewardTerm):
    """``-c`` per step that ends within ``radius`` [m] of the target position (not in the
    paper).

    A time penalty that runs only near the target. Landing inside a pose-reached band one step
    later costs about (1 - gamma) x bonus (1 at gamma = 0.99, bonus 100), less than a critic's
    error near the band, so a critic cannot rank the landing step above its neighbours and
    the policy may cycle around the target heading; each step spent near the target costs c
    more. Far from the target nothing changes: unlike :class:`TimePenalty`, whose value of
    wandering -c / (1 - gamma) can undercut the collision penalty, it gives no reason to end
    an episode early.
    """

    def __init__(self, c: float = 1.0, radius: float = 0.1) -> None:
        self.c = _non_negative("c", c)
        if not radius > 0:
            raise ValueError(f"reward.radius: must be > 0 [m], got {radius}")
        self.radius = float(radius)

    def __call__(self, t: Transition) -> float:
        return -self.c if t.distance <= self.radius else 0.0

    def batch(self, t: TransitionBatch) -> np.ndarray:
        return np.where(t.distance <= self.radius, -self.c, 0.0)


class SafetyInterventionPenalty(RewardTerm):
    """``-c * |a - filter(a)|`` per step: pays for each action the safety filter had to change
    (``env.safety_filter``; :attr:`Transition.intervention`, normalised wheel speeds), so
    that a policy trained inside the filter learns to keep its constraints on its own
    instead of leaning on it (not in the paper). 0 without a filter.
    """

    def __init__(self, c: float = 10.0) -> None:
        self.c = _non_negative("c", c)

    def __call__(self, t: Transition) -> float:
        return -self.c * t.intervention

    def batch(self, t: TransitionBatch) -> np.ndarray:
        if t.intervention is None:
            return np.zeros(len(t))
        return -self.c * t.intervention
