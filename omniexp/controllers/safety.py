"""A safety filter: the smallest change to a policy's action that keeps the robot off the
obstacles and inside the map (a discrete-time control barrier function, Ames et al. 2019;
Agrawal and Sreenath 2017).

For the robot's disc at position p, each obstacle i (centre c_i, radius r_i) and each wall
gives a barrier h_i(p) >= 0 on the free side: ``h = |p - c_i| - r_i - R - margin`` for an
obstacle (R the robot's radius), ``h = x - R - margin`` and alike for the walls. One env step
translates the robot along the straight segment p -> p + v dt (Eq. 7, v the world-frame
velocity of the commanded wheel speeds), so the filter asks, for every i,

    n_i . v  >=  -rate * h_i(p) / dt,        n_i = grad h_i(p)   (a unit vector),

i.e. the robot may close at most ``rate`` of each gap in one step. Every h_i is convex in p
(a distance to a disc, or linear), so ``h_i(p + s v dt) >= h_i(p) + s n_i . v dt >= (1 -
s rate) h_i(p)`` along the whole segment (0 <= s <= 1): from a pose with all h_i >= 0 no step
collides or leaves the map, whatever the policy commands. The filtered velocity is the one
closest to the policy's among those allowed (a two-dimensional quadratic programme, solved
exactly by trying the policy's velocity, its projection on each constraint and each
constraint pair's vertex); the rotation is the policy's. If the new wheel speeds exceed the
limit, all three are scaled by one factor, which stays allowed (the allowed set is convex
and holds v = 0). An action that already satisfies every constraint passes unchanged.

Like the reference controller the filter is privileged: it reads the env's true pose and
obstacles, not the observation. It does not plan: where a gap is narrower than the robot it
stops the robot at the gap, and the episode can end at the step limit instead of in a
collision.
"""

from __future__ import annotations

import math
from itertools import combinations
from typing import Any

import gymnasium as gym
import numpy as np

from omniexp.env.actions import WheelSpeeds
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy

#: (n_x, n_y, bound): the constraint n . v >= bound on the world velocity [m/s].
Constraint = tuple[float, float, float]
_SLACK = 1e-12  # m/s: rounding allowed on a constraint


def _closest_allowed(
    vx: float, vy: float, constraints: list[Constraint]
) -> tuple[float, float] | None:
    """The velocity closest to (vx, vy) with n . v >= bound for every constraint, or None if
    no velocity satisfies them all (only possible when some bound is > 0)."""

    def allowed(ux: float, uy: float) -> bool:
        return all(nx * ux + ny * uy >= b - 1e-9 for nx, ny, b in constraints)

    candidates: list[tuple[float, float]] = []
    for nx, ny, b in constraints:  # on one constraint's line (n is a unit vector)
        shift = b - (nx * vx + ny * vy)
        candidates.append((vx + shift * nx, vy + shift * ny))
    for (ax, ay, ab), (bx, by, bb) in combinations(constraints, 2):  # on two lines at once
        det = ax * by - ay * bx
        if abs(det) > 1e-9:
            candidates.append(((ab * by - ay * bb) / det, (ax * bb - ab * bx) / det))
    best: tuple[float, float] | None = None
    best_distance = math.inf
    for ux, uy in candidates:
        distance = (ux - vx) ** 2 + (uy - vy) ** 2
        if distance < best_distance and allowed(ux, uy):
            best, best_distance = (ux, uy), distance
    return best


class SafetyFilter:
    """Wraps a :data:`Policy` of an :class:`OmniPoseEnv` with the ``wheel_speeds`` action.

    Args:
        policy: obs -> normalised action in [-1, 1]^3.
        env: the env (or a wrapper of it) whose pose and world it reads at every call.
        margin: clearance [m] kept from obstacles and walls, >= 0.
        rate: the fraction of a gap the robot may close in one step, in (0, 1].

    ``steps`` and ``interventions`` count the calls and the actions it changed.
    """

    def __init__(
        self, policy: Policy, env: gym.Env[Any, Any], *, margin: float = 0.02, rate: float = 0.3
    ) -> None:
        base = env.unwrapped
        if not isinstance(base, OmniPoseEnv):
            raise ValueError(
                f"safety_filter.env: must be an OmniPoseEnv, got {type(base).__name__}"
            )
        if not isinstance(base.action_def, WheelSpeeds):
            raise ValueError(
                "action: the safety filter needs wheel_speeds, got "
                f"{type(base.action_def).__name__}"
            )
        if not margin >= 0:
            raise ValueError(f"safety_filter.margin: must be >= 0 m, got {margin}")
        if not 0 < rate <= 1:
            raise ValueError(f"safety_filter.rate: must be in (0, 1], got {rate}")
        self.policy, self.env = policy, base
        self.margin, self.rate = float(margin), float(rate)
        self.steps = self.interventions = 0

    def constraints(self, x: float, y: float) -> list[Constraint]:
        """The constraints of the module docstring at position (x, y) [m]."""
        world, dt = self.env.world, self.env.dt
        keep = world.robot_radius + self.margin
        out: list[Constraint] = []
        for ox, oy, radius in world.obstacles.tolist():
            dx, dy = x - ox, y - oy
            centre = math.hypot(dx, dy)
            if centre > 0.0:
                h = centre - radius - keep
                out.append((dx / centre, dy / centre, -self.rate * h / dt))
        for h, nx, ny in (
            (x - keep, 1.0, 0.0),
            (world.width - keep - x, -1.0, 0.0),
            (y - keep, 0.0, 1.0),
            (world.height - keep - y, 0.0, -1.0),
        ):
            out.append((nx, ny, -self.rate * h / dt))
        return out

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The policy's action, or the closest allowed one (float64, shape (3,): float32
        would round the wheel speeds off the allowed set)."""
        action = self.policy(obs)
        self.steps += 1
        env, kin = self.env, self.env.kinematics
        action_def = env.action_def
        assert isinstance(action_def, WheelSpeeds)
        limit = kin.wheel_limit
        fraction = action_def.wheel_fraction(np.asarray(action, dtype=float).reshape(3))
        vx_b, vy_b, omega = (float(v) for v in kin.forward(limit * fraction))
        x, y, theta = env.pose.tolist()
        c, s = math.cos(theta), math.sin(theta)
        vx, vy = c * vx_b - s * vy_b, s * vx_b + c * vy_b
        constraints = self.constraints(x, y)
        if all(nx * vx + ny * vy >= b - _SLACK for nx, ny, b in constraints):
            return action
        self.interventions += 1
        allowed = _closest_allowed(vx, vy, constraints)
        ux, uy = allowed if allowed is not None else (0.0, 0.0)
        wheels = kin.inverse_one(c * ux + s * uy, -s * ux + c * uy, omega)
        peak = max(abs(w) for w in wheels)
        scale = limit / peak if peak > limit else 1.0
        filtered = action_def.action_for(np.array([w * scale / limit for w in wheels]))
        return np.clip(filtered, -1.0, 1.0)
