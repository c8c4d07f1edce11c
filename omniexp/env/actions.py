"""Action definitions: how the actor's output moves the robot during one step of dt."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from omniexp.sim.kinematics import Kinematics, integrate_body_velocity


class ActionDefinition:
    """Base class: declares the action space and applies an action to a pose.

    Every action space is the normalised box [-1, 1]^n (gymnasium's and SB3's checkers ask
    for it); each definition scales it to physical units itself.
    """

    dim: int = 0

    def space(self, kinematics: Kinematics) -> spaces.Box:
        """The normalised action space [-1, 1]^dim."""
        return spaces.Box(-1.0, 1.0, shape=(self.dim,), dtype=np.float32)

    def apply(
        self, pose: np.ndarray, action: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Next pose (3,) and the equivalent wheel speeds (3,) [rad/s] for ``action``."""
        raise NotImplementedError

    def max_step_length(self, kinematics: Kinematics, dt: float) -> float:
        """Upper bound [m] on the translation of one step."""
        raise NotImplementedError


class WheelSpeeds(ActionDefinition):
    """The paper, Eq. 6: three wheel speeds, moved by Eq. 1 and 7.

    The action a in [-1, 1]^3 means wheel speeds ``wheel_limit * a`` rad/s, so an actor
    ending in tanh computes exactly the paper's ``5 pi tanh`` output (Table 1).
    """

    dim = 3

    def apply(
        self, pose: np.ndarray, action: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        wheels = kinematics.wheel_limit * np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        return integrate_body_velocity(pose, kinematics.forward(wheels), dt), wheels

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
        self, pose: np.ndarray, action: np.ndarray, kinematics: Kinematics, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        phi = math.pi * float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -1.0, 1.0))
        d = self.step_length
        new_pose = np.array([pose[0] + d * math.cos(phi), pose[1] + d * math.sin(phi), pose[2]])
        # The wheel speeds that realise this displacement in dt (they may exceed the limit:
        # the jump the paper criticises in the previous method).
        c, s = math.cos(pose[2]), math.sin(pose[2])
        vx_world, vy_world = d * math.cos(phi) / dt, d * math.sin(phi) / dt
        body = np.array([c * vx_world + s * vy_world, -s * vx_world + c * vy_world, 0.0])
        return new_pose, kinematics.inverse(body)

    def max_step_length(self, kinematics: Kinematics, dt: float) -> float:
        return self.step_length
