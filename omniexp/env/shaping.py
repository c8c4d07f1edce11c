"""Reward terms beyond the paper's Eq. 8-9, for the learning-quality work.

They follow the minimum-time formulation: progress toward the target pose is paid as it is
made, reaching the pose (within a tolerance) pays a bonus and ends the episode through the
``pose_reached`` termination rule. None of them is used by the ``paper`` presets.
"""

from __future__ import annotations

import math

import numpy as np

from omniexp.env.rewards import RewardTerm
from omniexp.env.transition import Transition, TransitionBatch
from omniexp.sim.geodesic import PathDistanceField, in_sight, path_field, sight_margin
from omniexp.sim.world import World


class PoseProgress(RewardTerm):
    """``k_d (d_prev - d) + k_theta (|e_prev| - |e|)``: progress in position [m] and in
    wrapped orientation error e [rad] over one step (Ng et al. 1999 shaping, gamma = 1).

    ``distance``: how d is measured. ``euclidean`` (the straight line to the target) or
    ``path``: the shortest collision-free path of the robot's centre around the obstacles
    (:class:`~omniexp.sim.geodesic.PathDistanceField`, grid spacing ``resolution`` [m] where
    the target is out of sight; equal to the straight line where it is in sight). The
    straight line has local minima in front of obstacles that block it, where every way round
    first pays negative progress; the path distance falls along the way round.

    ``crash_progress``: whether the step that ends in a collision or off the map pays its
    position progress (true, as the straight distance always does). False: it pays none, so
    the path distance is never read at a pose inside an obstacle or beyond the map (a
    relabelled copy of that step needs no distance field, ``agent.her.line_of_sight``).

    ``clearance`` [m]: the margin the path keeps from obstacles and the map's edge (0: it
    grazes them). Where the robot is closer than that the path distance rises toward the
    obstacle, so progress no longer pays most for skimming it; passages narrower than the
    robot plus twice the margin count as closed.
    """

    DISTANCES = ("euclidean", "path")

    def __init__(
        self,
        k_d: float = 10.0,
        k_theta: float = 2.0,
        distance: str = "euclidean",
        resolution: float = 0.1,
        crash_progress: bool = True,
        clearance: float = 0.0,
    ) -> None:
        for key, value in (("k_d", k_d), ("k_theta", k_theta)):
            if not value >= 0:
                raise ValueError(f"reward.{key}: must be >= 0, got {value}")
        if distance not in self.DISTANCES:
            raise ValueError(
                f"reward.terms.progress.distance: must be one of {', '.join(self.DISTANCES)}, "
                f"got {distance!r}"
            )
        if not resolution > 0:
            raise ValueError(f"reward.terms.progress.resolution: must be > 0 [m], got {resolution}")
        if not clearance >= 0:
            raise ValueError(f"reward.terms.progress.clearance: must be >= 0 [m], got {clearance}")
        self.clearance = float(clearance)
        self.k_d, self.k_theta = float(k_d), float(k_theta)
        self.distance, self.resolution = distance, float(resolution)
        self.crash_progress = bool(crash_progress)

    def field(self, world: World, target: np.ndarray) -> PathDistanceField:
        """The path distance field to ``target``'s position on ``world`` (shared cache)."""
        return path_field(world, target, self.resolution, self.clearance)

    def path_progress(self, world: World | None, points: np.ndarray, target: np.ndarray) -> float:
        """d_prev - d [m] for the path distance from points (2, 2) (before, after) to
        ``target``: the straight distances where both see it, without building a field (each
        point's sight is tested once)."""
        if world is None:
            raise ValueError(
                "reward.terms.progress.distance=path: the transition carries no map (world)"
            )
        seen = in_sight(world, points, target, sight_margin(world, target, self.clearance))
        if seen.all():
            d_prev, d = np.hypot(points[:, 0] - target[0], points[:, 1] - target[1])
        else:
            d_prev, d = self.field(world, target).distances(points, seen)
        return float(d_prev - d)

    def _position_progress(self, t: Transition) -> float:
        if not self.crash_progress and (t.collided or t.out_of_map):
            return 0.0
        if self.distance == "euclidean":
            return t.prev_distance - t.distance
        points = np.stack([t.prev_pose[:2], t.pose[:2]])
        return self.path_progress(t.world, points, t.target)

    def __call__(self, t: Transition) -> float:
        prev_error = abs(t.prev_orientation_error)
        return self.k_d * self._position_progress(t) + self.k_theta * (
            prev_error - abs(t.orientation_error)
        )

    def batch(self, t: TransitionBatch) -> np.ndarray:
        crashed = (t.collided | t.out_of_map) if not self.crash_progress else None
        if self.distance == "euclidean":
            position = t.prev_distance - t.distance
        else:
            if t.worlds is None:
                raise ValueError(
                    "reward.terms.progress.distance=path: the transitions carry no maps (worlds)"
                )
            position = np.zeros(len(t))
            for i, world in enumerate(t.worlds.worlds):
                if crashed is not None and crashed[i]:
                    continue
                points = np.stack([t.prev_pose[i, :2], t.pose[i, :2]])
                position[i] = self.path_progress(world, points, t.target[i])
        if crashed is not None:
            position = np.where(crashed, 0.0, position)
        prev_error = np.abs(t.prev_orientation_error)
        return self.k_d * position + self.k_theta * (prev_error - np.abs(t.orientation_error))


class PoseReachedBonus(RewardTerm):
    """``value`` on the step position and orientation are both within tolerance."""

    def __init__(
        self, value: float = 100.0, position_tol: float = 0.01, orientation_tol_deg: float = 0.5
    ) -> None:
        if not position_tol > 0:
            raise ValueError(f"reward.position_tol: must be > 0, got {position_tol}")
        if not orientation_tol_deg > 0:
            raise ValueError(f"reward.orientation_tol_deg: must be > 0, got {orientation_tol_deg}")
        self.value = float(value)
        self.position_tol = float(position_tol)
        self.orientation_tol = math.radians(orientation_tol_deg)

    def __call__(self, t: Transition) -> float:
        reached = (
            t.distance <= self.position_tol and abs(t.orientation_error) <= self.orientation_tol
        )
        return self.value if reached else 0.0

    def batch(self, t: TransitionBatch) -> np.ndarray:
        reached = (t.distance <= self.position_tol) & (
            np.abs(t.orientation_error) <= self.orientation_tol
        )
        return np.where(reached, self.value, 0.0)


class LogPoseProgress(RewardTerm):
    """``k_logd ln((d_prev + eps_d) / (d + eps_d)) + k_logtheta ln((|e_prev| + eps_theta) /
    (|e| + eps_theta))``: progress in log-distance [m] and log-orientation error [rad].

    Halving the error pays the same at every scale, so the last centimetres and degrees are
    worth as much as the first metres (the linear :class:`PoseProgress` pays ~0 there). It
    is a difference of potentials, so oscillating about the target earns nothing.
    """

    def __init__(
        self,
        k_logd: float = 0.0,
        k_logtheta: float = 0.0,
        eps_d: float = 0.005,
        eps_theta_deg: float = 0.25,
    ) -> None:
        for key, value in (("k_logd", k_logd), ("k_logtheta", k_logtheta)):
            if not value >= 0:
                raise ValueError(f"reward.{key}: must be >= 0, got {value}")
        for key, value in (("eps_d", eps_d), ("eps_theta_deg", eps_theta_deg)):
            if not value > 0:
                raise ValueError(f"reward.{key}: must be > 0, got {value}")
        self.k_logd, self.k_logtheta = float(k_logd), float(k_logtheta)
        self.eps_d, self.eps_theta = float(eps_d), math.radians(eps_theta_deg)

    def __call__(self, t: Transition) -> float:
        prev_error = abs(t.prev_orientation_error)
        position = math.log((t.prev_distance + self.eps_d) / (t.distance + self.eps_d))
        orientation = math.log(
            (prev_error + self.eps_theta) / (abs(t.orientation_error) + self.eps_theta)
        )
        return self.k_logd * position + self.k_logtheta * orientation

    def batch(self, t: TransitionBatch) -> np.ndarray:
        prev_error = np.abs(t.prev_orientation_error)
        position = np.log((t.prev_distance + self.eps_d) / (t.distance + self.eps_d))
        orientation = np.log(
            (prev_error + self.eps_theta) / (np.abs(t.orientation_error) + self.eps_theta)
        )
        return self.k_logd * position + self.k_logtheta * orientation
