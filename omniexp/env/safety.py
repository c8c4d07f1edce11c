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
obstacles, not the observation. It needs them only near the robot: a constraint can bind only
where ``rate * h / dt`` is below the robot's top speed, so an obstacle or wall farther than
:meth:`SafetyFilter.reach` from the robot's disc (0.16 m for the defaults and the paper's
robot: 0.42 m/s, dt = 0.1 s) never changes an action; a short-range sensor that gives the
nearby surfaces would do. It does not plan: where a gap is narrower than the robot it
stops the robot at the gap, and the episode can end at the step limit instead of in a
collision.

It is part of the env when ``env.safety_filter.enabled`` (:class:`OmniPoseEnv`'s
``safety_filter``): every action, in training and in evaluation, passes it before Eq. 1
and 7, and the agent's stored action is the one it chose (the filter is part of the
transition); each step's change, :meth:`SafetyFilter.change`, is ``info["safety_intervention"]``
and what :class:`~omniexp.env.rewards.SafetyInterventionPenalty` charges for.
``python -m omniexp.evaluate RUN --safety-filter`` puts it into the
evaluation env of a run trained without it. The vector env calls the same scalar code per
robot (no batched form): in Python that roughly doubles its step at N = 16 robots, a few
percent of a training run's time.
"""

from __future__ import annotations

import argparse
import math
from itertools import combinations

import numpy as np

from omniexp.env.actions import ActionDefinition, Pose, WheelSpeeds
from omniexp.sim.kinematics import Kinematics
from omniexp.sim.world import World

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
    """The filter of the module docstring for one robot geometry.

    Args:
        margin: clearance [m] kept from obstacles and walls, >= 0.
        rate: the fraction of a gap the robot may close in one step, in (0, 1].

    ``steps`` and ``interventions`` count the actions it saw and the ones it changed.
    """

    def __init__(self, margin: float = 0.02, rate: float = 0.3) -> None:
        if not margin >= 0:
            raise ValueError(f"env.safety_filter.margin: must be >= 0 (metres), got {margin}")
        if not 0 < rate <= 1:
            raise ValueError(f"env.safety_filter.rate: must be in (0, 1], got {rate}")
        self.margin, self.rate = float(margin), float(rate)
        self.steps = self.interventions = 0

    @staticmethod
    def check(action_def: ActionDefinition) -> None:
        """ValueError unless the filter can act on ``action_def`` (wheel speeds only)."""
        if not isinstance(action_def, WheelSpeeds):
            raise ValueError(
                f"env.safety_filter: needs the wheel_speeds action, got {type(action_def).__name__}"
            )

    def reach(self, kinematics: Kinematics, dt: float) -> float:
        """Distance [m] from the robot's disc beyond which no obstacle or wall changes an
        action: ``margin + top speed * dt / rate``."""
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
        velocity = kinematics.forward(kinematics.wheel_limit * corners)
        top_speed = float(np.hypot(velocity[:, 0], velocity[:, 1]).max())
        return self.margin + top_speed * dt / self.rate

    def constraints(self, x: float, y: float, world: World, dt: float) -> list[Constraint]:
        """The constraints of the module docstring at position (x, y) [m], step ``dt`` [s]."""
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

    def __call__(
        self,
        pose: Pose,
        action: np.ndarray,
        world: World,
        kinematics: Kinematics,
        action_def: ActionDefinition,
        dt: float,
    ) -> np.ndarray:
        """``action`` (3,) itself if it keeps every constraint at ``pose``, else the closest
        allowed action, float64 (3,) (float32 would round the wheel speeds off the allowed
        set)."""
        assert isinstance(action_def, WheelSpeeds)
        self.steps += 1
        limit = kinematics.wheel_limit
        fraction = action_def.wheel_fraction(np.asarray(action, dtype=float).reshape(3))
        vx_b, vy_b, omega = (float(v) for v in kinematics.forward(limit * fraction))
        x, y, theta = pose
        c, s = math.cos(theta), math.sin(theta)
        vx, vy = c * vx_b - s * vy_b, s * vx_b + c * vy_b
        constraints = self.constraints(x, y, world, dt)
        if all(nx * vx + ny * vy >= b - _SLACK for nx, ny, b in constraints):
            return action
        self.interventions += 1
        allowed = _closest_allowed(vx, vy, constraints)
        ux, uy = allowed if allowed is not None else (0.0, 0.0)
        wheels = kinematics.inverse_one(c * ux + s * uy, -s * ux + c * uy, omega)
        filtered = action_def.action_for(kinematics.fraction_within_limit(wheels))
        return np.clip(filtered, -1.0, 1.0)

    @staticmethod
    def change(action_def: ActionDefinition, action: np.ndarray, filtered: np.ndarray) -> float:
        """How far the filter moved ``action`` (3,) to ``filtered`` (3,): the Euclidean
        distance of their wheel speeds as fractions of the limit (0 for the action itself;
        :attr:`~omniexp.env.transition.Transition.intervention`)."""
        if filtered is action:
            return 0.0
        assert isinstance(action_def, WheelSpeeds)
        before = action_def.wheel_fraction(np.asarray(action, dtype=float).reshape(3))
        return math.dist(before.tolist(), action_def.wheel_fraction(filtered).tolist())

    def record(self) -> dict[str, float]:
        """Settings and counts, as an evaluation record keeps them."""
        return {
            "margin": self.margin,
            "rate": self.rate,
            "steps": self.steps,
            "interventions": self.interventions,
        }


def add_filter_arguments(parser: argparse.ArgumentParser, shape: bool = False) -> None:
    """``--safety-filter`` / ``--no-safety-filter`` (exclusive): ``args.safety_filter`` True
    (the filter, default shape unless ``shape``'s flags say otherwise), False (none, also for
    a run trained with one) or None (the run's own, ``env.safety_filter``). ``shape``: also
    ``--safety-margin`` [m] and ``--safety-rate``, None unless given."""
    shield = parser.add_mutually_exclusive_group()
    shield.add_argument(
        "--safety-filter",
        action="store_const",
        const=True,
        default=None,
        help="keep whatever acts off obstacles and walls (omniexp/env/safety.py)",
    )
    shield.add_argument(
        "--no-safety-filter",
        dest="safety_filter",
        action="store_const",
        const=False,
        help="without the filter a run was trained with (env.safety_filter.enabled)",
    )
    if shape:
        default = SafetyFilter()
        parser.add_argument(
            "--safety-margin",
            type=float,
            help=f"with --safety-filter: its clearance [m] ({default.margin})",
        )
        parser.add_argument(
            "--safety-rate",
            type=float,
            help=f"with --safety-filter: its share of a gap per step ({default.rate})",
        )
