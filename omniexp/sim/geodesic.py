"""The shortest collision-free path length from any point of a map to one goal point.

:class:`PathDistanceField` is the distance a robot's centre has to travel to reach the goal
without its disc touching an obstacle or crossing a wall (the configuration space: obstacles
grown by the robot radius, the map shrunk by it). Where the straight segment to the goal is
free it is the Euclidean distance, exactly; behind obstacles it is read from a grid of
spacing ``resolution`` on which the distances are the shortest 16-connected paths that leave
the visible region from a grid node seen from the goal (Dijkstra, :mod:`scipy.sparse.csgraph`).
The grid path overestimates the true one by at most ~3% of its part behind obstacles.

Points no grid path reaches (inside an obstacle, beyond a passage narrower than the robot)
take the value of the nearest reached node plus the distance to it, so the field is finite
and continuous everywhere and still falls toward the goal.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from omniexp.sim.world import World

#: 16-connected grid steps (di, dj), one of each opposite pair (the graph is undirected):
#: the 8 neighbours and the knight's moves, whose paths are at most ~2.7% longer than straight
#: ones in any direction (8 neighbours alone: ~8%).
_STEPS = ((0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))
#: How far [m] :meth:`PathDistanceField.direction` looks for the node its path leaves through.
LOOKAHEAD = 1.5


def in_sight(
    world: World, points: np.ndarray, goal: np.ndarray, margin: float | np.ndarray = 0.0
) -> np.ndarray:
    """Whether the robot's disc can move straight from each of points (M, 2) [m] to ``goal``
    (2,) (or goals (M, 2)) keeping ``margin`` [m] (scalar or (M,)) from every obstacle, the
    points at least ``margin`` inside the map; (M,). There the path distance is the
    Euclidean one."""
    goal = np.broadcast_to(np.asarray(goal, dtype=float)[..., :2], points.shape)
    clear = world.segment_clearance(points, goal) >= margin
    return clear & world.contains(points, world.robot_radius + np.asarray(margin))


def sight_margin(world: World, goal: np.ndarray, clearance: float) -> np.ndarray:
    """The margin [m] a path to ``goal`` (x, y) (or goals (M, 2)) keeps from obstacles and the
    map's edge: ``clearance``, less where the goal itself is closer to one (a path cannot
    keep more than its end does); float array of shape goal's minus its last axis."""
    goal = np.asarray(goal, dtype=float)[..., :2]
    if clearance <= 0:
        return np.zeros(goal.shape[:-1])
    own = world.clearance(goal)
    # a hair below the goal's own gap, so that a segment ending there, whose clearance is
    # that gap computed another way, is not out of sight by rounding
    return np.clip(own - 1e-9, 0.0, clearance)


class PathDistanceField:
    """Path distance [m] to ``goal`` (x, y) [m] on ``world``, sampled at (N,) points.

    Args:
        world: map size, obstacles and robot radius.
        goal: (x, y) [m] of the goal; its own clearance is not checked.
        resolution: grid spacing [m] behind obstacles (> 0).
        clearance: margin [m] (>= 0) the path keeps from obstacles and the map's edge
            (:func:`sight_margin`: less if the goal is closer). Points within it of an
            obstacle count as behind it, where the field rises toward the obstacle.
    """

    def __init__(
        self, world: World, goal: np.ndarray, resolution: float = 0.05, clearance: float = 0.0
    ) -> None:
        if not resolution > 0:
            raise ValueError(f"reward.terms.progress.resolution: must be > 0 [m], got {resolution}")
        if not clearance >= 0:
            raise ValueError(f"reward.terms.progress.clearance: must be >= 0 [m], got {clearance}")
        self.world = world
        self.goal = np.asarray(goal, dtype=float)[:2].copy()
        self.margin = float(sight_margin(world, self.goal, clearance))
        self.h = float(resolution)
        nx = math.ceil(world.width / self.h) + 1
        ny = math.ceil(world.height / self.h) + 1
        self._xs = np.arange(nx) * self.h
        self._ys = np.arange(ny) * self.h
        self.grid = self._solve(nx, ny)  # (ny, nx) [m]

    def _free(self, points: np.ndarray) -> np.ndarray:
        """Whether robot discs at points (M, 2) keep the margin from obstacles and walls."""
        w = self.world
        inside = w.contains(points, w.robot_radius + self.margin)
        return inside & (w.obstacle_clearance(points) >= self.margin)

    def visible(self, points: np.ndarray) -> np.ndarray:
        """Whether the straight segment from points (M, 2) to the goal keeps the margin; (M,)."""
        return in_sight(self.world, points, self.goal, self.margin)

    def _solve(self, nx: int, ny: int) -> np.ndarray:
        gx, gy = np.meshgrid(self._xs, self._ys)
        points = np.stack([gx.ravel(), gy.ravel()], axis=1)
        free = self._free(points)
        euclid = np.hypot(points[:, 0] - self.goal[0], points[:, 1] - self.goal[1])
        seen = free & self.visible(points)
        index = np.arange(nx * ny).reshape(ny, nx)
        free2 = free.reshape(ny, nx)
        rows, cols, weights = [], [], []
        for di, dj in _STEPS:
            a = index[max(0, -di) : ny - max(0, di), max(0, -dj) : nx - max(0, dj)]
            b = index[max(0, di) : ny + min(0, di), max(0, dj) : nx + min(0, dj)]
            ok = free2.ravel()[a.ravel()] & free2.ravel()[b.ravel()]
            if abs(di) + abs(dj) == 3:  # a knight's move: its midpoint must be free too
                mid = 0.5 * (points[a.ravel()[ok]] + points[b.ravel()[ok]])
                ok[np.flatnonzero(ok)] = self._free(mid)
            rows.append(a.ravel()[ok])
            cols.append(b.ravel()[ok])
            weights.append(np.full(int(ok.sum()), self.h * math.hypot(di, dj)))
        source = nx * ny  # a virtual node joined to every visible node by its exact distance
        seen_nodes = np.flatnonzero(seen)
        rows.append(np.full(len(seen_nodes), source))
        cols.append(seen_nodes)
        weights.append(np.maximum(euclid[seen_nodes], 1e-12))  # 0 would drop the edge
        graph = coo_matrix(
            (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
            shape=(source + 1, source + 1),
        ).tocsr()
        dist = dijkstra(graph, directed=False, indices=source)[:-1]
        dist[seen] = euclid[seen]
        grid = dist.reshape(ny, nx)
        reached = np.isfinite(grid)
        self._reached = reached
        if not reached.all():
            if not reached.any():
                return euclid.reshape(ny, nx)
            gap, (iy, ix) = ndimage.distance_transform_edt(~reached, return_indices=True)
            grid = np.where(reached, grid, grid[iy, ix] + gap * self.h)
        return grid

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """Path distances [m] at points (N, 2): Euclidean where the goal is in sight, the
        grid's bilinear interpolation elsewhere; (N,)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return self.distances(xy, self.visible(xy))

    def distances(self, xy: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """:meth:`__call__` at points (N, 2) whose sight of the goal, (N,) bool, is known."""
        euclid = np.hypot(xy[:, 0] - self.goal[0], xy[:, 1] - self.goal[1])
        hidden = ~np.asarray(seen, dtype=bool)
        if hidden.any():
            euclid[hidden] = self._interpolate(xy[hidden])
        return euclid

    def direction(self, xy: np.ndarray) -> np.ndarray:
        """Unit vectors (N, 2) along which the shortest path leaves points (N, 2): straight to
        the goal where it is in sight (at the goal itself (0, 0)); elsewhere toward the grid
        node within :data:`LOOKAHEAD` in straight sight that minimises the distance to it plus
        the node's path distance (any-angle, not the grid's 16 directions), or, where no node
        is in sight (inside an obstacle), down the grid's interpolated slope."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        delta = self.goal - xy
        norm = np.hypot(delta[:, 0], delta[:, 1])
        out = np.where(norm[:, None] > 0, delta / np.maximum(norm, 1e-300)[:, None], 0.0)
        for m in np.flatnonzero(~self.visible(xy)).tolist():
            out[m] = self.route(xy[m])[0]
        return out

    def via(self, point: np.ndarray) -> tuple[np.ndarray, float] | None:
        """The grid node (2,) [m] within :data:`LOOKAHEAD` of ``point`` (2,) and in straight
        sight of it through which the path to the goal is shortest, and that path's length
        [m]; ``None`` if no reached node is in sight."""
        h, (ny, nx) = self.h, self.grid.shape
        span = int(LOOKAHEAD / h) + 1
        i0, j0 = math.floor(point[1] / h + 0.5), math.floor(point[0] / h + 0.5)
        rows = slice(max(0, i0 - span), min(ny, i0 + span + 1))
        cols = slice(max(0, j0 - span), min(nx, j0 + span + 1))
        gx, gy = np.meshgrid(self._xs[cols], self._ys[rows])
        nodes = np.stack([gx.ravel(), gy.ravel()], axis=1)
        reached = self._reached[rows, cols].ravel()
        gap = np.hypot(nodes[:, 0] - point[0], nodes[:, 1] - point[1])
        near = reached & (gap <= LOOKAHEAD) & (gap > 0)
        if not near.any():
            return None
        nodes, gap = nodes[near], gap[near]
        cost = gap + self.grid[rows, cols].ravel()[near]
        starts = np.broadcast_to(point, nodes.shape)
        clear = self.world.segment_clearance(starts, nodes) >= self.margin
        if not clear.any():
            return None
        best = int(np.flatnonzero(clear)[np.argmin(cost[clear])])
        return nodes[best], float(cost[best])

    def route(self, point: np.ndarray) -> tuple[np.ndarray, float]:
        """The unit direction (2,) in which the shortest path leaves a point (2,) [m] out of
        the goal's sight, and the path's length [m]: through :meth:`via`'s node, or where
        none is in sight (inside an obstacle) down the grid's slope, at its interpolated
        length."""
        found = self.via(point)
        if found is not None:
            step, length = found[0] - point, found[1]
        else:
            step, length = -self._gradient(point[None])[0], float(self._interpolate(point[None])[0])
        size = math.hypot(float(step[0]), float(step[1]))
        if size == 0:
            step = self.goal - point
            size = math.hypot(float(step[0]), float(step[1]))
        return (step / size if size > 0 else np.zeros(2)), length

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Grid cell (row i, column j) of points (M, 2) and their fractions (ty, tx) in it."""
        ny, nx = self.grid.shape
        fx = np.clip(xy[:, 0] / self.h, 0.0, nx - 1.000001)
        fy = np.clip(xy[:, 1] / self.h, 0.0, ny - 1.000001)
        i, j = fy.astype(int), fx.astype(int)
        return i, j, fy - i, fx - j

    def _gradient(self, xy: np.ndarray) -> np.ndarray:
        """Gradient (M, 2) [m/m] of the bilinear interpolation at points (M, 2)."""
        i, j, ty, tx = self._cells(xy)
        g = self.grid
        ddx = (g[i, j + 1] - g[i, j]) * (1 - ty) + (g[i + 1, j + 1] - g[i + 1, j]) * ty
        ddy = (g[i + 1, j] - g[i, j]) * (1 - tx) + (g[i + 1, j + 1] - g[i, j + 1]) * tx
        return np.stack([ddx, ddy], axis=1) / self.h

    def _interpolate(self, xy: np.ndarray) -> np.ndarray:
        i, j, ty, tx = self._cells(xy)
        g = self.grid
        return (
            g[i, j] * (1 - ty) * (1 - tx)
            + g[i, j + 1] * (1 - ty) * tx
            + g[i + 1, j] * ty * (1 - tx)
            + g[i + 1, j + 1] * ty * tx
        )


class FieldCache:
    """The last ``size`` :class:`PathDistanceField` built, by map, goal (x, y) and grid
    spacing, so that reward terms and states asking for the same one share it."""

    def __init__(self, size: int = 64) -> None:
        self.size = int(size)
        self._fields: OrderedDict[tuple[object, ...], PathDistanceField] = OrderedDict()

    def __len__(self) -> int:
        return len(self._fields)

    def clear(self) -> None:
        self._fields.clear()

    def get(
        self, world: World, goal: np.ndarray, resolution: float, clearance: float = 0.0
    ) -> PathDistanceField:
        """The field to ``goal``'s (x, y) [m] on ``world``, built on first use."""
        x, y = (float(v) for v in np.asarray(goal, dtype=float)[:2])
        key: tuple[object, ...] = (world.width, world.height, world.robot_radius)
        key += (world.obstacles.tobytes(), x, y, float(resolution), float(clearance))
        field = self._fields.get(key)
        if field is None:
            field = PathDistanceField(world, np.array([x, y]), resolution, clearance)
            self._fields[key] = field
            if len(self._fields) > self.size:
                self._fields.popitem(last=False)
        else:
            self._fields.move_to_end(key)
        return field


#: The fields of this process: the robots' current episodes, plus evaluation episodes.
PATH_FIELDS = FieldCache(64)


def path_field(
    world: World, goal: np.ndarray, resolution: float, clearance: float = 0.0
) -> PathDistanceField:
    """``PATH_FIELDS.get``: the shared field to ``goal``'s (x, y) [m] on ``world``."""
    return PATH_FIELDS.get(world, goal, resolution, clearance)
