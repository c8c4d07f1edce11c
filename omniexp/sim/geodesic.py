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

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from omniexp.sim.world import World

#: 16-connected grid steps (di, dj), one of each opposite pair (the graph is undirected):
#: the 8 neighbours and the knight's moves, whose paths are at most ~2.7% longer than straight
#: ones in any direction (8 neighbours alone: ~8%).
_STEPS = ((0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))


def in_sight(world: World, points: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Whether the robot's disc can move straight from each of points (M, 2) [m] to ``goal``
    (2,) (or goals (M, 2)) without touching an obstacle, the points inside the map; (M,).
    There the path distance is the Euclidean one."""
    goal = np.broadcast_to(np.asarray(goal, dtype=float)[..., :2], points.shape)
    clear = world.segment_clearance(points, goal) >= 0.0
    return clear & world.contains(points, world.robot_radius)


class PathDistanceField:
    """Path distance [m] to ``goal`` (x, y) [m] on ``world``, sampled at (N,) points.

    Args:
        world: map size, obstacles and robot radius.
        goal: (x, y) [m] of the goal; its own clearance is not checked.
        resolution: grid spacing [m] behind obstacles (> 0).
    """

    def __init__(self, world: World, goal: np.ndarray, resolution: float = 0.05) -> None:
        if not resolution > 0:
            raise ValueError(f"reward.terms.progress.resolution: must be > 0 [m], got {resolution}")
        self.world = world
        self.goal = np.asarray(goal, dtype=float)[:2].copy()
        self.h = float(resolution)
        nx = math.ceil(world.width / self.h) + 1
        ny = math.ceil(world.height / self.h) + 1
        self._xs = np.arange(nx) * self.h
        self._ys = np.arange(ny) * self.h
        self.grid = self._solve(nx, ny)  # (ny, nx) [m]

    def _free(self, points: np.ndarray) -> np.ndarray:
        """Whether robot centres at points (M, 2) touch no obstacle and cross no wall."""
        w = self.world
        inside = w.contains(points, w.robot_radius)
        return inside & (w.obstacle_clearance(points) >= 0.0)

    def visible(self, points: np.ndarray) -> np.ndarray:
        """Whether the straight segment from points (M, 2) to the goal is free; (M,)."""
        return in_sight(self.world, points, self.goal)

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
        euclid = np.hypot(xy[:, 0] - self.goal[0], xy[:, 1] - self.goal[1])
        out = euclid.copy()
        hidden = ~self.visible(xy)
        if hidden.any():
            out[hidden] = self._interpolate(xy[hidden])
        return out

    def _interpolate(self, xy: np.ndarray) -> np.ndarray:
        ny, nx = self.grid.shape
        fx = np.clip(xy[:, 0] / self.h, 0.0, nx - 1.000001)
        fy = np.clip(xy[:, 1] / self.h, 0.0, ny - 1.000001)
        i, j = fy.astype(int), fx.astype(int)
        ty, tx = fy - i, fx - j
        g = self.grid
        return (
            g[i, j] * (1 - ty) * (1 - tx)
            + g[i, j + 1] * (1 - ty) * tx
            + g[i + 1, j] * ty * (1 - tx)
            + g[i + 1, j + 1] * ty * tx
        )
