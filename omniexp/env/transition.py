"""The record of one environment step that reward terms and termination rules read."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from omniexp.sim.world import World, WorldBatch


@dataclass(frozen=True, slots=True)
class Transition:
    """What one step did, in world units (m, rad). Poses are (x, y, theta), theta unwrapped.

    Attributes:
        prev_pose, pose: pose before and after the step, shape (3,).
        target: target pose, shape (3,).
        prev_distance, distance: distance [m] from robot centre to target before / after.
        orientation_error: wrap(theta_target - theta) after the step [rad], in [-pi, pi].
        orientation_change: wrap(theta - theta_prev) over the step [rad].
        collided: the robot's disc touched an obstacle during the step.
        out_of_map: the robot's disc crossed a wall.
        in_region: distance <= d0 after the step.
        region_entered_before: the robot had been inside d0 before this step.
        wheel_speeds: the wheel speeds actually applied [rad/s], shape (3,).
        step: index of this step in the episode, from 1.
        world: the episode's map (terms that need its obstacles read them here; ``None``
            where the record was built without one).
        intervention: how far the safety filter moved the action, ``|a - filter(a)|`` (the
            Euclidean norm over the 3 normalised wheel speeds, each in [-1, 1]); 0 where it
            passed the action unchanged or the env has none (``env.safety_filter``).
    """

    prev_pose: np.ndarray
    pose: np.ndarray
    target: np.ndarray
    prev_distance: float
    distance: float
    orientation_error: float
    orientation_change: float
    collided: bool
    out_of_map: bool
    in_region: bool
    region_entered_before: bool
    wheel_speeds: np.ndarray
    step: int
    world: World | None = None
    intervention: float = 0.0

    @property
    def prev_orientation_error(self) -> float:
        """wrap(theta_target - theta_prev) before the step [rad], in [-pi, pi]."""
        delta = float(self.target[2] - self.prev_pose[2])
        return math.atan2(math.sin(delta), math.cos(delta))


@dataclass(frozen=True, slots=True)
class TransitionBatch:
    """N robots' :class:`Transition` s as a struct of arrays (the vector env's step).

    Attributes are :class:`Transition`'s, each with a leading robot axis: poses and
    ``target`` / ``wheel_speeds`` shape (N, 3), floats (N,) float64, flags (N,) bool,
    ``step`` (N,) int64. :meth:`transition` gives robot i's scalar record, :meth:`transitions`
    all of them (the fallback of terms and rules without a batched form). The arrays are
    not to be changed once built. ``worlds``: the robots' maps (robot i's is
    ``worlds.worlds[i]``), ``None`` where the batch was built without them.
    ``intervention``: (N,) float64, the safety filter's change per robot (``None``: none).
    """

    prev_pose: np.ndarray
    pose: np.ndarray
    target: np.ndarray
    prev_distance: np.ndarray
    distance: np.ndarray
    orientation_error: np.ndarray
    orientation_change: np.ndarray
    collided: np.ndarray
    out_of_map: np.ndarray
    in_region: np.ndarray
    region_entered_before: np.ndarray
    wheel_speeds: np.ndarray
    step: np.ndarray
    worlds: WorldBatch | None = None
    intervention: np.ndarray | None = None
    _scalar: list[Transition] = field(default_factory=list, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.distance)

    @property
    def prev_orientation_error(self) -> np.ndarray:
        """wrap(theta_target - theta_prev) before the step [rad], (N,), in [-pi, pi]."""
        delta = self.target[:, 2] - self.prev_pose[:, 2]
        return np.arctan2(np.sin(delta), np.cos(delta))

    def transitions(self) -> list[Transition]:
        """Every robot's :meth:`transition`, built once per batch (the fallbacks share it)."""
        if not self._scalar:
            self._scalar.extend(self.transition(i) for i in range(len(self)))
        return self._scalar

    def transition(self, i: int) -> Transition:
        """Robot i's step as the scalar :class:`Transition` (Python floats and bools)."""
        return Transition(
            prev_pose=self.prev_pose[i].copy(),
            pose=self.pose[i].copy(),
            target=self.target[i].copy(),
            prev_distance=float(self.prev_distance[i]),
            distance=float(self.distance[i]),
            orientation_error=float(self.orientation_error[i]),
            orientation_change=float(self.orientation_change[i]),
            collided=bool(self.collided[i]),
            out_of_map=bool(self.out_of_map[i]),
            in_region=bool(self.in_region[i]),
            region_entered_before=bool(self.region_entered_before[i]),
            wheel_speeds=self.wheel_speeds[i].copy(),
            step=int(self.step[i]),
            world=None if self.worlds is None else self.worlds.worlds[i],
            intervention=0.0 if self.intervention is None else float(self.intervention[i]),
        )
