"""A classical reference controller: the floor a learned controller is compared against.

Proportional pose control through the inverse kinematics (Eq. 2) plus a potential field
around obstacles and walls. It is privileged: it reads the env's true pose, target and
world, not the observation. Per step, with p = (x, y), t the target and theta the pose angle:

1. attraction ``v = k_position * (t - p)``, its norm capped at ``max_speed`` [m/s];
2. for each obstacle whose surface is closer than ``influence`` rho to the robot's disc
   (clearance c < rho): ``v += max_speed * g * (n + k_tangent * s * tau)`` with
   ``g = k_repulse * (rho / c - 1) * min(1, |t - p| / rho)``, n the unit vector away from
   the obstacle centre, tau = n rotated by +90 deg and s = +-1. The tangential part moves
   the robot around an obstacle that lies straight ahead (the local minimum of a purely
   repulsive field); the factor ``min(1, d / rho)`` (Ge and Cui 2000) removes the field at
   the target, so it cannot shift the final pose. Walls repel the same way, without the
   tangential part;
3. obstacles whose gap is too narrow to pass comfortably (< 2 L + rho / 2) form a group,
   and s is chosen once per group, on first contact, as the side toward the target; it is
   kept while any member is within rho. Going round all members in the same sense follows
   the group's outline past the gaps instead of into one (same-sense tangents cancel in a
   gap, opposite ones would both point into it);
4. the world velocity is rotated to the body frame by -theta, ``omega = k_orientation *
   wrap(theta_t - theta)``, wheel speeds = M^-1 (v_x, v_y, omega);
5. if a wheel exceeds the limit, all three are scaled by the same factor, which keeps the
   direction of the body velocity; the result is divided by the wheel limit, giving the
   normalised ``wheel_speeds`` action in [-1, 1]^3.

It is a potential field, so it can still be trapped in a dead end formed by several
obstacles. On the paper's map (4 obstacles, diameters 1.5-2.5 m) it reached the target
without collision for layout seeds 0-99 with both kinematics variants (at most 470 steps
with ``paper``, 243 with ``exact``).

Without obstacles near the target the error shrinks by (1 - k dt) per step once the wheels
are unsaturated, so it reaches ~0 (1e-14 m after 500 steps on the paper's map).

Terminations: the paper's ``distance_increase`` rule ends the episode the first time the
distance grows after entering d0 — whatever the reason (a repulsion near a target close to
an obstacle, a pose already at rounding level). On the paper's maps this controller's
distance falls monotonically inside d0, so such an episode only ends at the step limit. For
reference runs use :func:`reference_terminations` (collision, out of map, pose reached:
stops as soon as the pose is within tolerance) or collision / out of map and the step limit.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from omniexp.env.actions import WheelSpeeds
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import EpisodeResult, run_episode
from omniexp.env.terminations import OnCollision, OnOutOfMap, PoseReached, TerminationRule
from omniexp.sim.angles import wrap


def _positive(key: str, value: float) -> float:
    if not value > 0:
        raise ValueError(f"reference.{key}: must be > 0, got {value}")
    return float(value)


def _non_negative(key: str, value: float) -> float:
    if not value >= 0:
        raise ValueError(f"reference.{key}: must be >= 0, got {value}")
    return float(value)


class ReferenceController:
    """Policy ``obs -> action`` for an :class:`OmniPoseEnv` with the ``wheel_speeds`` action.

    Args:
        env: the env (or a wrapper of it) whose pose it reads at every call.
        k_position: position gain [1/s]; the error shrinks by (1 - k dt) per unsaturated step.
        k_orientation: orientation gain [1/s].
        max_speed: cap [m/s] on the attraction; default: the fastest translation every
            direction allows at the wheel limit.
        influence: rho [m], clearance within which obstacles and walls repel.
        k_repulse: repulsion gain (dimensionless, relative to ``max_speed``).
        k_tangent: weight of the tangential (go-around) part relative to the repulsion.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        *,
        k_position: float = 2.0,
        k_orientation: float = 2.0,
        max_speed: float | None = None,
        influence: float = 0.4,
        k_repulse: float = 0.5,
        k_tangent: float = 4.0,
    ) -> None:
        base = env.unwrapped
        if not isinstance(base, OmniPoseEnv):
            raise ValueError(f"reference.env: must be an OmniPoseEnv, got {type(base).__name__}")
        if not isinstance(base.action_def, WheelSpeeds):
            raise ValueError(
                "action: the reference controller needs wheel_speeds, got "
                f"{type(base.action_def).__name__}"
            )
        self.env = base
        self.k_position = _positive("k_position", k_position)
        self.k_orientation = _positive("k_orientation", k_orientation)
        self.max_speed = (
            _positive("max_speed", max_speed) if max_speed is not None else self._full_speed()
        )
        self.influence = _positive("influence", influence)
        self.k_repulse = _non_negative("k_repulse", k_repulse)
        self.k_tangent = _non_negative("k_tangent", k_tangent)
        self._world = base.world
        self._groups = self._group_obstacles()
        self._side: dict[int, float] = {}

    def _group_obstacles(self) -> list[int]:
        """Group id per obstacle. Obstacles whose gap is narrower than the robot's diameter
        plus ``influence / 2`` form one group (union-find): the robot goes around all members
        of a group in the same sense, so it follows the group's outline past the gaps
        instead of being drawn into one."""
        world = self.env.world
        obstacles = world.obstacles.tolist()
        parent = list(range(len(obstacles)))

        def root(i: int) -> int:
            while parent[i] != i:
                i = parent[i]
            return i

        narrow = 2 * world.robot_radius + self.influence / 2
        for i, (xi, yi, ri) in enumerate(obstacles):
            for j, (xj, yj, rj) in enumerate(obstacles[:i]):
                if math.hypot(xi - xj, yi - yj) - ri - rj < narrow:
                    parent[root(i)] = root(j)
        return [root(i) for i in range(len(obstacles))]

    def _full_speed(self) -> float:
        """The largest speed [m/s] reachable in every translation direction at the limit."""
        kin = self.env.kinematics
        angles = np.linspace(0.0, 2 * math.pi, 360, endpoint=False)
        units = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)
        per_unit_speed = np.abs(kin.inverse(units)).max(axis=1)  # wheel rad/s per 1 m/s
        return float(kin.wheel_limit / per_unit_speed.max())

    def velocity(self) -> tuple[float, float]:
        """Desired world-frame velocity (v_x, v_y) [m/s] at the env's current pose."""
        env = self.env
        x, y, _ = env.pose.tolist()
        tx, ty, _ = env.target.tolist()
        ex, ey = tx - x, ty - y
        distance = math.hypot(ex, ey)
        vx, vy = self.k_position * ex, self.k_position * ey
        speed = math.hypot(vx, vy)
        if speed > self.max_speed:
            vx, vy = vx * self.max_speed / speed, vy * self.max_speed / speed
        rho = self.influence
        fade = min(1.0, distance / rho)
        world = env.world
        near: set[int] = set()
        for (ox, oy, radius), group in zip(world.obstacles.tolist(), self._groups, strict=True):
            dx, dy = x - ox, y - oy
            centre = math.hypot(dx, dy)
            clearance = centre - radius - world.robot_radius
            if clearance >= rho or centre == 0.0:
                continue
            near.add(group)
            nx, ny = dx / centre, dy / centre
            gain = self.max_speed * self._gain(clearance) * fade
            side = self._side.setdefault(group, 1.0 if -ny * ex + nx * ey >= 0 else -1.0)
            vx += gain * (nx - self.k_tangent * side * ny)
            vy += gain * (ny + self.k_tangent * side * nx)
        for group in set(self._side) - near:
            del self._side[group]
        margin = world.robot_radius
        for clearance, nx, ny in (
            (x - margin, 1.0, 0.0),
            (world.width - margin - x, -1.0, 0.0),
            (y - margin, 0.0, 1.0),
            (world.height - margin - y, 0.0, -1.0),
        ):
            if clearance < rho:
                gain = self.max_speed * self._gain(clearance) * fade
                vx, vy = vx + gain * nx, vy + gain * ny
        return vx, vy

    def _gain(self, clearance: float) -> float:
        return self.k_repulse * (self.influence / max(clearance, 1e-3) - 1.0)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Normalised wheel-speed action in [-1, 1]^3, float32 (``obs`` is not used)."""
        env = self.env
        if env.world is not self._world:  # a new episode's layout (randomized tasks)
            self._world, self._groups, self._side = env.world, self._group_obstacles(), {}
        vx, vy = self.velocity()
        theta = float(env.pose[2])
        c, s = math.cos(theta), math.sin(theta)
        omega = self.k_orientation * wrap(float(env.target[2]) - theta)
        wheels = env.kinematics.inverse_one(c * vx + s * vy, -s * vx + c * vy, omega)
        fraction = env.kinematics.fraction_within_limit(wheels)
        action_def = env.action_def
        action = (
            action_def.action_for(fraction) if isinstance(action_def, WheelSpeeds) else fraction
        )
        return np.clip(action.astype(np.float32), -1.0, 1.0)


def reference_terminations(
    position_tol: float = 0.005, orientation_tol_deg: float = 0.5
) -> dict[str, TerminationRule]:
    """Rules for reference runs: collision, out of map, and stop once the pose is reached."""
    return {
        "collision": OnCollision(),
        "out_of_map": OnOutOfMap(),
        "pose_reached": PoseReached(position_tol, orientation_tol_deg),
    }


def run_reference(env: gym.Env[Any, Any], **controller_kwargs: float) -> EpisodeResult:
    """One episode of :class:`ReferenceController` on ``env`` via ``run_episode``.

    The env's own termination rules apply; see the module docstring on
    ``distance_increase``.
    """
    controller = ReferenceController(env, **controller_kwargs)
    return run_episode(controller.env, controller)
