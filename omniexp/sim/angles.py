"""Angle wrapping: every angle difference the project observes, rewards or reports is wrapped
to [-pi, pi] with atan2(sin, cos) (theta itself grows without bound)."""

from __future__ import annotations

import math

import numpy as np


def wrap(angle: float) -> float:
    """One angle [rad] wrapped to [-pi, pi] (floats: the single-robot env step)."""
    return math.atan2(math.sin(angle), math.cos(angle))


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Angles [rad] wrapped to [-pi, pi] elementwise (arrays)."""
    return np.arctan2(np.sin(angle), np.cos(angle))
