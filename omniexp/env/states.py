"""State definitions: what the agent observes of the robot and the target.

Each maps a pose (x [m], y [m], theta [rad], unwrapped) and the target pose to a float32
vector and declares its gymnasium Box. Angles are wrapped to [-pi, pi) before they are
observed. Obstacles are never observed (paper Eq. 5): a run trains on one fixed layout.

``normalize=True`` (off in the paper presets) rescales positions to [-1, 1] by the map size
and angles by pi, so the networks see inputs of order 1.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from omniexp.sim.world import World

#: Positions are observed clipped to the map grown by this margin [m].
POSITION_MARGIN = 1.0


class StateDefinition:
    """Base class. Subclasses set ``names`` and implement :meth:`_raw` and :meth:`_bounds`."""

    names: tuple[str, ...] = ()

    def __init__(self, normalize: bool = False) -> None:
        self.normalize = bool(normalize)
        self._low = np.zeros(self.dim, dtype=np.float32)
        self._high = np.ones(self.dim, dtype=np.float32)
        self._offset = np.zeros(self.dim)
        self._scale = np.ones(self.dim)

    @property
    def dim(self) -> int:
        """Length of the observation vector."""
        return len(self.names)

    def bind(self, world: World) -> spaces.Box:
        """Fix the bounds for a world; returns the observation space."""
        low, high = self._bounds(world)
        if self.normalize:
            self._offset = (high + low) / 2.0
            self._scale = (high - low) / 2.0
            low, high = -np.ones(self.dim), np.ones(self.dim)
        self._low, self._high = low.astype(np.float32), high.astype(np.float32)
        return spaces.Box(self._low, self._high, dtype=np.float32)

    def observe(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Observation, float32 of shape (dim,)."""
        raw = (self._raw(pose, target) - self._offset) / self._scale
        return np.clip(raw, self._low, self._high).astype(np.float32)

    def _raw(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _xy_bounds(world: World) -> tuple[list[float], list[float]]:
    m = POSITION_MARGIN
    return [-m, -m], [world.width + m, world.height + m]


class XYState(StateDefinition):
    """The previous method [16], Eq. 3: (x, y)."""

    names = ("x", "y")

    def _raw(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        return np.array([pose[0], pose[1]])

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        low, high = _xy_bounds(world)
        return np.array(low), np.array(high)


class PoseState(StateDefinition):
    """The paper, Eq. 5: (x, y, wrap(theta))."""

    names = ("x", "y", "theta")

    def _raw(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        return np.array([pose[0], pose[1], _wrap(pose[2])])

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        low, high = _xy_bounds(world)
        return np.array([*low, -math.pi]), np.array([*high, math.pi])


class PoseSinCosState(StateDefinition):
    """(x, y, sin theta, cos theta): continuous in theta, no wrap discontinuity."""

    names = ("x", "y", "sin_theta", "cos_theta")

    def _raw(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        return np.array([pose[0], pose[1], math.sin(pose[2]), math.cos(pose[2])])

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        low, high = _xy_bounds(world)
        return np.array([*low, -1.0, -1.0]), np.array([*high, 1.0, 1.0])


class GoalRelativeState(StateDefinition):
    """Target offset in the robot frame (dx_body, dy_body) [m], wrap(theta_t - theta), and
    the absolute position (x, y) so that a fixed obstacle layout stays learnable."""

    names = ("dx_body", "dy_body", "dtheta", "x", "y")

    def _raw(self, pose: np.ndarray, target: np.ndarray) -> np.ndarray:
        dx, dy = target[0] - pose[0], target[1] - pose[1]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return np.array(
            [c * dx + s * dy, -s * dx + c * dy, _wrap(target[2] - pose[2]), pose[0], pose[1]]
        )

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        reach = math.hypot(world.width, world.height) + POSITION_MARGIN
        low, high = _xy_bounds(world)
        return (
            np.array([-reach, -reach, -math.pi, *low]),
            np.array([reach, reach, math.pi, *high]),
        )
