"""Action definitions: how the actor's output moves the robot during one step of dt.

A pose here is a tuple of floats (x [m], y [m], theta [rad]); the env keeps its single-robot
state as floats because numpy's per-call overhead dominates at N = 1.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from omniexp.sim.kinematics import Kinematics

Pose = tuple[float, float, float]
Wheels = tuple[float, float, float]


def action_values(action: np.ndarray, dim: int) -> list[float]:
    """The ``dim`` entries of ``action`` as floats; raises ValueError on a wrong size or NaN."""
    if type(action) is not np.ndarray:
        action = np.asarray(action, dtype=float)
    values: list[float] = action.ravel().tolist()
    if len(values) != dim:
        raise ValueError(f"action: must have {dim} entries, got shape {np.shape(action)}")
    for v in values:
        if v != v:
            raise ValueError(f"action: must not be NaN, got {values}")
    return values


def action_array(actions: np.ndarray, num: int, dim: int) -> np.ndarray:
    """N robots' actions as float64 (num, dim); raises ValueError on a wrong shape or NaN."""
    values = np.asarray(actions, dtype=float)
    if values.shape != (num, dim):
        if values.size != num * dim:
            raise ValueError(f"actions: must have shape ({num}, {dim}), got {values.shape}")
        values = values.reshape(num, dim)
    if np.isnan(values).any():
        rows = np.flatnonzero(np.isnan(values).any(axis=1)).tolist()
        raise ValueError(f"actions: must not be NaN, got NaN for robots {rows}")
    return values


def _unit(v: float) -> float:
    """Clip to [-1, 1] (the normalised action box); infinities saturate."""
    return 1.0 if v > 1.0 else -1.0 if v < -1.0 else float(v)


class ActionDefinition:
    """Base class: declares the action space and applies an action to a pose.

    Every action space is the normalised box [-1, 1]^n (gymnasium's and SB3's checkers ask
    for it); each definition scales it to physical units itself. Out-of-box entries are
    clipped to the box; a NaN entry or a wrong size raises ValueError.
    """

    dim: int = 0

    def space(self, kinematics: Kinematics) -> spaces.Box:
        """The normalised action space [-1, 1]^dim."""
        return spaces.Box(-1.0, 1.0, shape=(self.dim,), dtype=np.float32)

    def apply(
        self, pose: Pose, action: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[Pose, Wheels]:
        """Next pose and the equivalent wheel speeds [rad/s] for ``action`` over ``dt`` s."""
        raise NotImplementedError

    def apply_batch(
        self, pose: np.ndarray, actions: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`apply` for N robots: poses (N, 3) and checked float64 actions (N, dim)
        (:func:`action_array`) -> next poses (N, 3), wheel speeds (N, 3) [rad/s]. This
        default calls :meth:`apply` per robot."""
        out = np.empty((len(pose), 3))
        wheels = np.empty((len(pose), 3))
        for i, (x, y, theta) in enumerate(pose.tolist()):
            out[i], wheels[i] = self.apply((x, y, theta), actions[i], kinematics, dt)
        return out, wheels

    def max_step_length(self, kinematics: Kinematics, dt: float) -> float:
        """Upper bound [m] on the translation of one step."""
        raise NotImplementedError


class WheelSpeeds(ActionDefinition):
    """The paper, Eq. 6: three wheel speeds, moved by Eq. 1 and 7.

    The action a in [-1, 1]^3 means wheel speeds ``wheel_limit * a`` rad/s, so an actor
    ending in tanh computes exactly the paper's ``5 pi tanh`` output (Table 1). With
    ``power`` p != 1 (not the paper) each wheel turns at ``wheel_limit * sign(a) |a|^p``:
    p > 1 spends more of the action range on slow wheels, so the small corrections at the
    target pose are a wider window of actions (p = 3: turning 0.5 deg in one step takes
    |a| = 0.26 instead of 0.017); full speed stays at |a| = 1.
    """

    dim = 3

    def __init__(self, power: float = 1.0) -> None:
        if not (isinstance(power, int | float) and power > 0):
            raise ValueError(
                f"action.power: must be > 0 (1: the paper's linear map), got {power!r}"
            )
        self.power = float(power)

    def wheel_fraction(self, action: np.ndarray) -> np.ndarray:
        """Action (..., 3) -> wheel speeds as a fraction of ``wheel_limit``, in [-1, 1]."""
        a = np.clip(action, -1.0, 1.0)
        return a if self.power == 1.0 else np.sign(a) * np.abs(a) ** self.power

    def action_for(self, fraction: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`wheel_fraction`: wheel-speed fractions (..., 3) in [-1, 1]
        -> the action that drives them."""
        f = np.clip(fraction, -1.0, 1.0)
        return f if self.power == 1.0 else np.sign(f) * np.abs(f) ** (1.0 / self.power)

    def apply(
        self, pose: Pose, action: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[Pose, Wheels]:
        a1, a2, a3 = action_values(action, 3)
        lim = kinematics.wheel_limit
        if self.power == 1.0:
            wheels = (lim * _unit(a1), lim * _unit(a2), lim * _unit(a3))
        else:
            f = self.wheel_fraction(np.array([a1, a2, a3]))
            wheels = (lim * float(f[0]), lim * float(f[1]), lim * float(f[2]))
        return kinematics.step_one(pose, wheels, dt), wheels

    def apply_batch(
        self, pose: np.ndarray, actions: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        wheels = kinematics.wheel_limit * self.wheel_fraction(actions)
        return kinematics.step_batch(pose, wheels, dt), wheels

    def max_step_length(self, kinematics: Kinematics, dt: float) -> float:
        return kinematics.max_step_length(dt)


class Heading(ActionDefinition):
    """The previous method [16], Eq. 3-4: a heading phi = pi * a, a in [-1, 1]; the robot
    moves a fixed ``step_length`` d [m] toward it and keeps its orientation."""

    dim = 1

    def __init__(self, step_length: float = 0.1) -> None:
        if not step_length > 0:
            raise ValueError(f"action.step_length: must be > 0, got {step_length}")
        self.step_length = float(step_length)

    def apply(
        self, pose: Pose, action: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[Pose, Wheels]:
        phi = math.pi * _unit(action_values(action, 1)[0])
        d = self.step_length
        x, y, theta = pose
        dx, dy = d * math.cos(phi), d * math.sin(phi)
        # The wheel speeds that realise this displacement in dt (they may exceed the limit:
        # the jump the paper criticises in the previous method).
        c, s = math.cos(theta), math.sin(theta)
        vx_world, vy_world = dx / dt, dy / dt
        wheels = kinematics.inverse_one(
            c * vx_world + s * vy_world, -s * vx_world + c * vy_world, 0.0
        )
        return (x + dx, y + dy, theta), wheels

    def apply_batch(
        self, pose: np.ndarray, actions: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        phi = math.pi * np.clip(actions[:, 0], -1.0, 1.0)
        d = self.step_length
        dx, dy = d * np.cos(phi), d * np.sin(phi)
        theta = pose[:, 2]
        c, s = np.cos(theta), np.sin(theta)
        vx_world, vy_world = dx / dt, dy / dt
        body = np.stack(
            [c * vx_world + s * vy_world, -s * vx_world + c * vy_world, np.zeros(len(pose))], axis=1
        )
        out = np.stack([pose[:, 0] + dx, pose[:, 1] + dy, theta], axis=1)
        return out, kinematics.inverse_batch(body)

    def max_step_length(self, kinematics: Kinematics, dt: float) -> float:
        return self.step_length
