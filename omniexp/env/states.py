"""State definitions: what the agent observes of the robot and the target.

Each maps a pose (x [m], y [m], theta [rad], unwrapped) and the target pose to a float32
vector and declares its gymnasium Box. Angles are wrapped to [-pi, pi] before they are
observed. The paper's states leave obstacles out (Eq. 5), so a run with them trains on one
fixed layout; :class:`GoalObstaclesState` senses the nearest obstacles, for any layout.

``normalize=True`` (off in the paper presets) rescales positions to [-1, 1] by the map size
and angles by pi, so the networks see inputs of order 1.

:meth:`StateDefinition.observe_batch` observes N robots at once (the vector env), each on its
own world; a state without a batched ``_raw_batch`` falls back to :meth:`observe_floats` per
robot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from omniexp.sim.angles import wrap, wrap_angle
from omniexp.sim.geodesic import in_sight, path_field
from omniexp.sim.world import World, WorldBatch

#: Positions are observed clipped to the map grown by this margin [m].
POSITION_MARGIN = 1.0
#: The path's detour (path distance - straight distance) is observed as tanh(detour / this) [m].
DETOUR_SCALE = 1.0


class StateDefinition:
    """Base class. Subclasses set ``names`` and implement :meth:`_raw` and :meth:`_bounds`.

    :meth:`_raw` works on floats (the env's single-robot step is scalar Python); the result
    is shifted and scaled (``normalize``), clipped to the space and cast to float32.
    :meth:`_raw_batch` (optional) is the same on arrays of N robots.
    """

    names: tuple[str, ...] = ()

    def __init__(self, normalize: bool = False) -> None:
        self.normalize = bool(normalize)
        self._low = np.zeros(self.dim, dtype=np.float32)
        self._high = np.ones(self.dim, dtype=np.float32)
        self._offset = np.zeros(self.dim)
        self._scale = np.ones(self.dim)
        self._set_affine()

    def _set_affine(self) -> None:
        """Per-entry (offset, scale, low, high) as floats, for :meth:`observe_floats`."""
        self._affine = tuple(
            zip(
                self._offset.tolist(),
                self._scale.tolist(),
                self._low.astype(float).tolist(),
                self._high.astype(float).tolist(),
                strict=True,
            )
        )

    @property
    def dim(self) -> int:
        """Length of the observation vector."""
        return len(self.names)

    def sense(self, world: World) -> None:
        """Observe ``world``'s obstacles from now on (states that sense them); the bounds stay."""

    def bind(self, world: World) -> spaces.Box:
        """Fix the bounds for a world; returns the observation space."""
        self.sense(world)
        low, high = self._bounds(world)
        if self.normalize:
            self._offset = (high + low) / 2.0
            self._scale = (high - low) / 2.0
            low, high = -np.ones(self.dim), np.ones(self.dim)
        self._low, self._high = low.astype(np.float32), high.astype(np.float32)
        self._set_affine()
        return spaces.Box(self._low, self._high, dtype=np.float32)

    def raw(self, pose: Sequence[float], target: Sequence[float]) -> np.ndarray:
        """The un-normalised state vector, float64 (dim,), in world units (entries as
        ``names``) of a pose and target (x [m], y [m], theta [rad]) each, before the affine
        map and clip of :meth:`affine`."""
        x, y, theta = (float(v) for v in pose)
        tx, ty, ttheta = (float(v) for v in target)
        return np.array(self._raw(x, y, theta, (tx, ty, ttheta)), dtype=float)

    def affine(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(offset, scale, low, high), float64 (dim,) each, of the bound definition: the
        observation is ``float32(clip((raw - offset) / scale, low, high))`` of :meth:`raw`
        (offset 0, scale 1 and the raw bounds without ``normalize``)."""
        return (
            self._offset.astype(float),
            self._scale.astype(float),
            self._low.astype(float),
            self._high.astype(float),
        )

    def observe(self, pose: Sequence[float], target: Sequence[float]) -> np.ndarray:
        """Observation, float32 of shape (dim,), of a pose and target (x, y, theta) each."""
        x, y, theta = (float(v) for v in pose)
        tx, ty, ttheta = (float(v) for v in target)
        return self.observe_floats(x, y, theta, (tx, ty, ttheta))

    def observe_floats(
        self, x: float, y: float, theta: float, target: tuple[float, float, float]
    ) -> np.ndarray:
        """:meth:`observe` with the pose as floats and the target as a tuple of floats."""
        out = []
        for v, (off, scale, low, high) in zip(
            self._raw(x, y, theta, target), self._affine, strict=True
        ):
            v = (v - off) / scale
            out.append(low if v < low else high if v > high else v)
        return np.array(out, dtype=np.float32)

    def observe_batch(self, pose: np.ndarray, target: np.ndarray, worlds: WorldBatch) -> np.ndarray:
        """Observations of N robots, float32 (N, dim): pose and target (N, 3) each (x [m],
        y [m], theta [rad]), robot i on ``worlds.worlds[i]``. Equal to :meth:`observe` per
        robot up to the rounding of numpy's ufuncs (last bits of atan2, hypot, tanh).

        Without a batched :meth:`_raw_batch`: :meth:`observe_floats` per robot, each after
        :meth:`sense` of its world (so this definition is left sensing the last robot's).
        """
        x, y, theta = pose[:, 0], pose[:, 1], pose[:, 2]
        raw = self._raw_batch(x, y, theta, target, worlds)
        if raw is None:
            out = np.empty((len(pose), self.dim), dtype=np.float32)
            targets = target.tolist()
            for i, (xi, yi, ti) in enumerate(pose.tolist()):
                self.sense(worlds.worlds[i])
                tx, ty, tt = targets[i]
                out[i] = self.observe_floats(xi, yi, ti, (tx, ty, tt))
            return out
        v = (raw - self._offset) / self._scale
        return np.clip(v, self._low.astype(float), self._high.astype(float)).astype(np.float32)

    def _raw(
        self, x: float, y: float, theta: float, target: tuple[float, float, float]
    ) -> list[float]:
        raise NotImplementedError

    def _raw_batch(
        self,
        x: np.ndarray,
        y: np.ndarray,
        theta: np.ndarray,
        target: np.ndarray,
        worlds: WorldBatch,
    ) -> np.ndarray | None:
        """:meth:`_raw` for N robots, float64 (N, dim); ``None``: no batched form."""
        return None

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


def _xy_bounds(world: World) -> tuple[list[float], list[float]]:
    m = POSITION_MARGIN
    return [-m, -m], [world.width + m, world.height + m]


class XYState(StateDefinition):
    """The previous method [16], Eq. 3: (x, y)."""

    names = ("x", "y")

    def _raw(
        self, x: float, y: float, theta: float, target: tuple[float, float, float]
    ) -> list[float]:
        return [x, y]

    def _raw_batch(
        self,
        x: np.ndarray,
        y: np.ndarray,
        theta: np.ndarray,
        target: np.ndarray,
        worlds: WorldBatch,
    ) -> np.ndarray | None:
        return np.stack([x, y], axis=1)

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        low, high = _xy_bounds(world)
        return np.array(low), np.array(high)


class PoseState(StateDefinition):
    """The paper, Eq. 5: (x, y, wrap(theta))."""

    names = ("x", "y", "theta")

    def _raw(
        self, x: float, y: float, theta: float, target: tuple[float, float, float]
    ) -> list[float]:
        return [x, y, wrap(theta)]

    def _raw_batch(
        self,
        x: np.ndarray,
        y: np.ndarray,
        theta: np.ndarray,
        target: np.ndarray,
        worlds: WorldBatch,
    ) -> np.ndarray | None:
        return np.stack([x, y, wrap_angle(theta)], axis=1)

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        low, high = _xy_bounds(world)
        return np.array([*low, -math.pi]), np.array([*high, math.pi])


class PoseSinCosState(StateDefinition):
    """(x, y, sin theta, cos theta): continuous in theta, no wrap discontinuity."""

    names = ("x", "y", "sin_theta", "cos_theta")

    def _raw(
        self, x: float, y: float, theta: float, target: tuple[float, float, float]
    ) -> list[float]:
        return [x, y, math.sin(theta), math.cos(theta)]

    def _raw_batch(
        self,
        x: np.ndarray,
        y: np.ndarray,
        theta: np.ndarray,
        target: np.ndarray,
        worlds: WorldBatch,
    ) -> np.ndarray | None:
        return np.stack([x, y, np.sin(theta), np.cos(theta)], axis=1)

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        low, high = _xy_bounds(world)
        return np.array([*low, -1.0, -1.0]), np.array([*high, 1.0, 1.0])


class GoalRelativeState(StateDefinition):
    """Target offset in the robot frame (dx_body, dy_body) [m], wrap(theta_t - theta), and
    the absolute position (x, y) so that a fixed obstacle layout stays learnable.

    ``fine_position_scale`` [m] > 0 appends tanh(dx_body / s), tanh(dy_body / s), and
    ``fine_orientation_scale_deg`` > 0 appends tanh(dtheta / s): the same offsets at a
    resolution fit for the last centimetres and degrees (normalised, a 1 cm offset is
    otherwise 0.0007 of the input range). Both 0 (default): the five entries only.
    """

    base_names: tuple[str, ...] = ("dx_body", "dy_body", "dtheta", "x", "y")

    def __init__(
        self,
        normalize: bool = False,
        fine_position_scale: float = 0.0,
        fine_orientation_scale_deg: float = 0.0,
    ) -> None:
        for key, value in (
            ("fine_position_scale", fine_position_scale),
            ("fine_orientation_scale_deg", fine_orientation_scale_deg),
        ):
            if not value >= 0:
                raise ValueError(f"state.{key}: must be >= 0 (0 = off), got {value}")
        self.fine_position_scale = float(fine_position_scale)
        self.fine_orientation_scale = math.radians(fine_orientation_scale_deg)
        fine: tuple[str, ...] = ()
        if self.fine_position_scale > 0:
            fine += ("dx_fine", "dy_fine")
        if self.fine_orientation_scale > 0:
            fine += ("dtheta_fine",)
        self.names = self.base_names + fine + self.extra_names()
        super().__init__(normalize)

    def extra_names(self) -> tuple[str, ...]:
        """Names of the entries a subclass appends after the goal entries."""
        return ()

    def _raw(
        self, x: float, y: float, theta: float, target: tuple[float, float, float]
    ) -> list[float]:
        dx, dy = target[0] - x, target[1] - y
        c, s = math.cos(theta), math.sin(theta)
        dx_body, dy_body = c * dx + s * dy, -s * dx + c * dy
        dtheta = wrap(target[2] - theta)
        out = [dx_body, dy_body, dtheta, x, y]
        if self.fine_position_scale > 0:
            out += [
                math.tanh(dx_body / self.fine_position_scale),
                math.tanh(dy_body / self.fine_position_scale),
            ]
        if self.fine_orientation_scale > 0:
            out.append(math.tanh(dtheta / self.fine_orientation_scale))
        return out

    def _raw_batch(
        self,
        x: np.ndarray,
        y: np.ndarray,
        theta: np.ndarray,
        target: np.ndarray,
        worlds: WorldBatch,
    ) -> np.ndarray | None:
        return np.stack(self._goal_columns(x, y, theta, target), axis=1)

    def _goal_columns(
        self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, target: np.ndarray
    ) -> list[np.ndarray]:
        """The goal entries of :meth:`_raw` as N-robot columns (N,) each."""
        dx, dy = target[:, 0] - x, target[:, 1] - y
        c, s = np.cos(theta), np.sin(theta)
        dx_body, dy_body = c * dx + s * dy, -s * dx + c * dy
        dtheta = np.asarray(wrap_angle(target[:, 2] - theta))
        out: list[np.ndarray] = [dx_body, dy_body, dtheta, x, y]
        if self.fine_position_scale > 0:
            out += [
                np.tanh(dx_body / self.fine_position_scale),
                np.tanh(dy_body / self.fine_position_scale),
            ]
        if self.fine_orientation_scale > 0:
            out.append(np.tanh(dtheta / self.fine_orientation_scale))
        return out

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        reach = math.hypot(world.width, world.height) + POSITION_MARGIN
        low, high = _xy_bounds(world)
        n_fine = len(self.names) - len(self.base_names) - len(self.extra_names())
        return (
            np.array([-reach, -reach, -math.pi, *low] + [-1.0] * n_fine),
            np.array([reach, reach, math.pi, *high] + [1.0] * n_fine),
        )


def _sensed(gap: float, ux: float, uy: float, c: float, s: float, rng: float) -> list[float]:
    """A surface's (dx, dy, near) for a robot with heading (c, s) = (cos, sin theta): the
    robot-frame vector of length max(gap, 0) [m] along the world direction (ux, uy) and the
    proximity 1 - length / ``rng``; zeros beyond ``rng`` [m]."""
    if gap > rng:
        return [0.0, 0.0, 0.0]
    length = max(gap, 0.0)
    return [length * (c * ux + s * uy), length * (-s * ux + c * uy), 1.0 - length / rng]


def _sensed_batch(
    gap: np.ndarray, ux: np.ndarray, uy: np.ndarray, c: np.ndarray, s: np.ndarray, rng: float
) -> np.ndarray:
    """:func:`_sensed` on arrays of one shape (headings broadcast to it): shape + (3,)."""
    seen = gap <= rng
    length = np.where(seen, np.maximum(gap, 0.0), 0.0)
    return np.stack(
        [
            np.where(seen, length * (c * ux + s * uy), 0.0),
            np.where(seen, length * (-s * ux + c * uy), 0.0),
            np.where(seen, 1.0 - length / rng, 0.0),
        ],
        axis=-1,
    )


class GoalObstaclesState(GoalRelativeState):
    """:class:`GoalRelativeState` plus range sensing of the ``n_obstacles`` nearest obstacles
    (not in the paper, whose Eq. 5 leaves obstacles out of the state).

    Per obstacle, nearest first: the vector to its nearest surface point in the robot frame,
    of length min(gap, ``sensing_range``) [m] (gap = clearance between the discs), and the
    proximity max(0, 1 - gap / ``sensing_range``). Missing obstacles read (0, 0, 0).

    ``sense_walls``: three more entries, the same for the nearest edge of the map (gap = the
    robot disc's clearance to it; (0, 0, 0) beyond ``sensing_range``). The goal-relative
    entries give the robot's (x, y) but not its heading, so without them the direction of a
    wall in the robot frame, where the wheel speeds act, is not observed.

    ``sense_ahead``: one more entry, ``ahead_clear``: the clearance [m] left to the nearest
    obstacle by the robot's disc moved straight towards the target's position, along at most
    ``sensing_range`` of that line, over ``sensing_range`` and clipped to [-1, 1] (1: free
    within range, or no obstacle; < 0: the straight line is blocked, as through a gap
    narrower than the robot). The obstacle entries say where the nearest surfaces are but
    not the obstacles' sizes, so they do not say whether the robot fits between two.

    ``path_direction``: three more entries from a planner, the robot-frame unit vector
    (path_dx, path_dy) along which the shortest collision-free path to the target's position
    leaves the robot, and its detour tanh((path - straight) / :data:`DETOUR_SCALE`) in
    [0, 1] (:func:`~omniexp.sim.geodesic.path_field`, grid spacing ``path_resolution`` [m]).
    Where the target is in sight, and where the robot's disc overlaps an obstacle or the
    map's edge (the episode ends there), they are the straight direction and 0, which need
    no field. This senses the whole layout, not only the nearest obstacles.
    """

    def __init__(
        self,
        normalize: bool = False,
        n_obstacles: int = 2,
        sensing_range: float = 2.0,
        fine_position_scale: float = 0.0,
        fine_orientation_scale_deg: float = 0.0,
        sense_walls: bool = False,
        path_direction: bool = False,
        path_resolution: float = 0.1,
        sense_ahead: bool = False,
    ) -> None:
        if n_obstacles < 1:
            raise ValueError(f"state.n_obstacles: must be >= 1, got {n_obstacles}")
        if not sensing_range > 0:
            raise ValueError(f"state.sensing_range: must be > 0, got {sensing_range}")
        if not path_resolution > 0:
            raise ValueError(f"state.path_resolution: must be > 0 [m], got {path_resolution}")
        self.n_obstacles, self.sensing_range = int(n_obstacles), float(sensing_range)
        self.sense_walls, self.sense_ahead = bool(sense_walls), bool(sense_ahead)
        self.path_direction, self.path_resolution = bool(path_direction), float(path_resolution)
        self._world: World | None = None
        self._obstacles: list[tuple[float, float, float]] = []
        self._robot_radius = 0.0
        self._map = (0.0, 0.0)  # width, height [m]
        super().__init__(normalize, fine_position_scale, fine_orientation_scale_deg)

    def extra_names(self) -> tuple[str, ...]:
        names = tuple(
            f"obstacle{i}_{k}" for i in range(self.n_obstacles) for k in ("dx", "dy", "near")
        )
        names += ("wall_dx", "wall_dy", "wall_near") if self.sense_walls else ()
        names += ("path_dx", "path_dy", "path_detour") if self.path_direction else ()
        return names + (("ahead_clear",) if self.sense_ahead else ())

    def sense(self, world: World) -> None:
        self._world = world
        self._obstacles = [(float(x), float(y), float(r)) for x, y, r in world.obstacles.tolist()]
        self._robot_radius = float(world.robot_radius)
        self._map = (float(world.width), float(world.height))

    def _raw(
        self, x: float, y: float, theta: float, target: tuple[float, float, float]
    ) -> list[float]:
        out = super()._raw(x, y, theta, target)
        c, s = math.cos(theta), math.sin(theta)
        sensed = []
        for ox, oy, radius in self._obstacles:
            dx, dy = ox - x, oy - y
            dist = math.hypot(dx, dy)
            gap = dist - radius - self._robot_radius
            sensed.append((gap, dx / max(dist, 1e-9), dy / max(dist, 1e-9)))
        sensed.sort()
        rng = self.sensing_range
        for i in range(self.n_obstacles):
            out += _sensed(*sensed[i], c, s, rng) if i < len(sensed) else [0.0, 0.0, 0.0]
        if self.sense_walls:
            width, height = self._map
            r = self._robot_radius
            # left, right, bottom, top: clearance [m] and the outward unit vector
            wall = min(
                (x - r, -1.0, 0.0),
                (width - x - r, 1.0, 0.0),
                (y - r, 0.0, -1.0),
                (height - y - r, 0.0, 1.0),
                key=lambda edge: edge[0],
            )
            out += _sensed(*wall, c, s, rng)
        if self.path_direction:
            if self._world is None:
                raise ValueError("state.path_direction: the state has sensed no map (world)")
            path = self._path(self._world, np.array([[x, y]]), np.array([target]))
            ux, uy, detour = path[0].tolist()
            out += [c * ux + s * uy, -s * ux + c * uy, detour]
        if self.sense_ahead:
            out.append(self._ahead(x, y, target))
        return out

    def _ahead(self, x: float, y: float, target: Sequence[float]) -> float:
        """``ahead_clear`` of the robot at (x, y) [m] towards ``target`` (x, y, ...)."""
        rng = self.sensing_range
        sx, sy = float(target[0]) - x, float(target[1]) - y
        length = math.hypot(sx, sy)
        if length > rng:
            sx, sy = sx * rng / length, sy * rng / length
        world = self._world
        clear = math.inf if world is None else world.segment_clearance_one(x, y, x + sx, y + sy)
        return max(-1.0, min(1.0, clear / rng))

    def _path(self, world: World, xy: np.ndarray, target: np.ndarray) -> np.ndarray:
        """World-frame (ux, uy, detour) of the path to each target (M, 3) from points (M, 2)
        on one ``world``; (M, 3)."""
        delta = target[:, :2] - xy
        straight = np.hypot(delta[:, 0], delta[:, 1])
        out = np.zeros((len(xy), 3))
        out[:, :2] = np.where(
            straight[:, None] > 0, delta / np.maximum(straight, 1e-300)[:, None], 0.0
        )
        free = world.contains(xy, world.robot_radius) & (world.obstacle_clearance(xy) >= 0.0)
        for m in np.flatnonzero(free & ~in_sight(world, xy, target[:, :2])).tolist():
            direction, length = path_field(world, target[m], self.path_resolution).route(xy[m])
            out[m, :2] = direction
            out[m, 2] = math.tanh(max(length - float(straight[m]), 0.0) / DETOUR_SCALE)
        return out

    def _raw_batch(
        self,
        x: np.ndarray,
        y: np.ndarray,
        theta: np.ndarray,
        target: np.ndarray,
        worlds: WorldBatch,
    ) -> np.ndarray | None:
        out = self._goal_columns(x, y, theta, target)
        c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
        obstacles = worlds.obstacles  # (N, K, 3); padding rows are not sensed
        dx, dy = obstacles[:, :, 0] - x[:, None], obstacles[:, :, 1] - y[:, None]
        dist = np.hypot(dx, dy)
        gap = np.where(worlds.valid, dist - obstacles[:, :, 2] - worlds.robot_radius, np.inf)
        ux, uy = dx / np.maximum(dist, 1e-9), dy / np.maximum(dist, 1e-9)
        order = np.argsort(gap, axis=1, kind="stable")[:, : self.n_obstacles]
        gap, ux, uy = (np.take_along_axis(a, order, axis=1) for a in (gap, ux, uy))
        sensed = _sensed_batch(gap, ux, uy, c, s, self.sensing_range)  # (N, <= n_obstacles, 3)
        missing = self.n_obstacles - sensed.shape[1]  # fewer obstacles than sensed slots
        columns = np.stack(out, axis=1)
        flat = sensed.reshape(len(x), -1)
        parts = [columns, flat, np.zeros((len(x), 3 * missing))]
        if self.sense_walls:
            parts.append(self._walls_batch(x, y, c[:, 0], s[:, 0], worlds))
        if self.path_direction:
            parts.append(self._path_batch(x, y, c[:, 0], s[:, 0], target, worlds))
        if self.sense_ahead:
            parts.append(self._ahead_batch(x, y, target, worlds)[:, None])
        return np.concatenate(parts, axis=1)

    def _ahead_batch(
        self, x: np.ndarray, y: np.ndarray, target: np.ndarray, worlds: WorldBatch
    ) -> np.ndarray:
        """``ahead_clear`` of N robots, (N,), as :meth:`_ahead`."""
        rng = self.sensing_range
        sx, sy = target[:, 0] - x, target[:, 1] - y
        length = np.hypot(sx, sy)
        shrink = np.where(length > rng, rng / np.maximum(length, 1e-300), 1.0)
        gap = worlds.segment_distances(x, y, x + sx * shrink, y + sy * shrink) - worlds.reach
        return np.clip(gap.min(axis=1, initial=np.inf) / rng, -1.0, 1.0)

    def _path_batch(
        self,
        x: np.ndarray,
        y: np.ndarray,
        c: np.ndarray,
        s: np.ndarray,
        target: np.ndarray,
        worlds: WorldBatch,
    ) -> np.ndarray:
        """(path_dx, path_dy, path_detour) of N robots, (N, 3), as :meth:`_raw`."""
        xy = np.stack([x, y], axis=1)
        path = np.concatenate(
            [self._path(w, xy[i : i + 1], target[i : i + 1]) for i, w in enumerate(worlds.worlds)]
        )
        ux, uy = path[:, 0], path[:, 1]
        return np.stack([c * ux + s * uy, -s * ux + c * uy, path[:, 2]], axis=1)

    def _walls_batch(
        self, x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray, worlds: WorldBatch
    ) -> np.ndarray:
        """The nearest map edge's (dx, dy, near) of N robots, (N, 3), as :meth:`_raw`."""
        r = worlds.robot_radius
        gaps = np.stack([x - r, worlds.width - x - r, y - r, worlds.height - y - r], axis=1)
        nearest = np.argmin(gaps, axis=1)  # the first of equal gaps, as min() in _raw
        gap = gaps[np.arange(len(x)), nearest]
        ux = np.array([-1.0, 1.0, 0.0, 0.0])[nearest]
        uy = np.array([0.0, 0.0, -1.0, 1.0])[nearest]
        return _sensed_batch(gap, ux, uy, c, s, self.sensing_range)

    def _bounds(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        low, high = super()._bounds(world)
        rng = self.sensing_range
        per_low, per_high = [-rng, -rng, 0.0], [rng, rng, 1.0]
        sensed = self.n_obstacles + int(self.sense_walls)
        path = self.path_direction
        path_low, path_high = ([-1.0, -1.0, 0.0], [1.0, 1.0, 1.0]) if path else ([], [])
        ahead_low, ahead_high = ([-1.0], [1.0]) if self.sense_ahead else ([], [])
        return (
            np.concatenate([low, per_low * sensed, path_low, ahead_low]),
            np.concatenate([high, per_high * sensed, path_high, ahead_high]),
        )
