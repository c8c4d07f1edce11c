"""The world: a rectangular map with circular obstacles (paper section 4.1).

Coordinates are metres, the map spans ``[0, width] x [0, height]``. Obstacles are an array of
shape ``(K, 3)`` holding ``(x, y, radius)``. The robot is a disc of ``robot_radius``; it
collides when its disc overlaps an obstacle and leaves the map when its disc crosses a wall.

Collision is checked along the straight segment a step travels (Eq. 7 translates along a
straight line during a step), so no step, however fast, passes through an obstacle unseen.
The map is convex, so checking the end point suffices for the walls.

The batched methods take point arrays (N, 2); :meth:`World.collides_one` and
:meth:`World.out_of_map_one` are the same tests on floats for the single-robot env step.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Extra free space [m] kept around the start and the target when obstacles are sampled.
DEFAULT_CLEARANCE = 0.5


class LayoutError(ValueError):
    """An obstacle layout that cannot be built from the requested parameters."""


@dataclass(frozen=True)
class World:
    """Map bounds, obstacles and robot size.

    Args:
        width, height: map size [m], > 0.
        obstacles: array (K, 3) of (x, y, radius) [m].
        robot_radius: the robot's body radius [m], > 0.
    """

    width: float = 10.0
    height: float = 10.0
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    robot_radius: float = 0.125

    def __post_init__(self) -> None:
        for attr, key in (
            ("width", "env.width"),
            ("height", "env.height"),
            ("robot_radius", "env.kinematics.body_radius"),
        ):
            value = getattr(self, attr)
            if not value > 0:
                raise ValueError(f"{key}: must be > 0, got {value}")
        obstacles = np.asarray(self.obstacles, dtype=float).reshape(-1, 3)
        if not np.isfinite(obstacles).all() or (obstacles[:, 2] <= 0).any():
            raise LayoutError(
                "env.obstacles.explicit: every obstacle needs finite x, y and a radius > 0, "
                f"got {obstacles.tolist()}"
            )
        object.__setattr__(self, "obstacles", obstacles)
        reach = [(float(x), float(y), float(r) + self.robot_radius) for x, y, r in obstacles]
        object.__setattr__(self, "_reach", tuple(reach))

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (N, 2) lie inside the map shrunk by ``margin`` [m]; shape (N,)."""
        x, y = xy[..., 0], xy[..., 1]
        return (
            (x >= margin) & (x <= self.width - margin) & (y >= margin) & (y <= self.height - margin)
        )

    def out_of_map(self, xy: np.ndarray) -> np.ndarray:
        """Whether the robot disc centred at xy (N, 2) crosses a wall; shape (N,)."""
        return ~self.contains(xy, self.robot_radius)

    def obstacle_clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance [m] from robot discs at xy (N, 2) to the nearest obstacle surface; (N,).

        Negative means overlap; +inf without obstacles.
        """
        if len(self.obstacles) == 0:
            return np.full(xy.shape[:-1], np.inf)
        delta = xy[..., None, :] - self.obstacles[:, :2]
        gap = np.linalg.norm(delta, axis=-1) - self.obstacles[:, 2] - self.robot_radius
        return gap.min(axis=-1)

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Gap [m] between robot discs at xy (..., 2) and the nearest obstacle surface or map
        edge; shape xy's minus its last axis, negative where a disc overlaps one."""
        x, y = xy[..., 0], xy[..., 1]
        walls = np.minimum(np.minimum(x, self.width - x), np.minimum(y, self.height - y))
        return np.minimum(walls - self.robot_radius, self.obstacle_clearance(xy))

    def swept_collision(self, start_xy: np.ndarray, end_xy: np.ndarray) -> np.ndarray:
        """Whether the robot disc moving on segments start -> end (N, 2) touches an obstacle."""
        if len(self.obstacles) == 0:
            return np.zeros(start_xy.shape[:-1], dtype=bool)
        dist = self._segment_distances(start_xy, end_xy)
        return (dist < self.obstacles[:, 2] + self.robot_radius).any(axis=-1)

    def segment_clearance(self, start_xy: np.ndarray, end_xy: np.ndarray) -> np.ndarray:
        """Gap [m] between the nearest obstacle surface and the robot disc moved along the
        segments start -> end (N, 2); (N,). Negative: the straight line is blocked (what
        :meth:`swept_collision` reports as a collision); +inf without obstacles."""
        if len(self.obstacles) == 0:
            return np.full(start_xy.shape[:-1], np.inf)
        dist = self._segment_distances(start_xy, end_xy)
        return (dist - self.obstacles[:, 2] - self.robot_radius).min(axis=-1)

    def _segment_distances(self, start_xy: np.ndarray, end_xy: np.ndarray) -> np.ndarray:
        """Distance [m] from each obstacle centre to each segment start -> end; (N, K)."""
        seg = (end_xy - start_xy)[..., None, :]  # (N, 1, 2)
        rel = self.obstacles[:, :2] - start_xy[..., None, :]  # (N, K, 2)
        seg_len2 = (seg**2).sum(-1)
        t = np.clip((rel * seg).sum(-1) / np.where(seg_len2 > 0, seg_len2, 1.0), 0.0, 1.0)
        closest = seg * t[..., None]
        return np.linalg.norm(rel - closest, axis=-1)

    def collides_one(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """:meth:`swept_collision` for one segment (x0, y0) -> (x1, y1) on floats."""
        sx, sy = x1 - x0, y1 - y0
        seg_len2 = sx * sx + sy * sy
        for ox, oy, reach in self._reach:  # type: ignore[attr-defined]
            rx, ry = ox - x0, oy - y0
            t = (rx * sx + ry * sy) / seg_len2 if seg_len2 > 0 else 0.0
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            if math.hypot(rx - t * sx, ry - t * sy) < reach:
                return True
        return False

    def segment_clearance_one(self, x0: float, y0: float, x1: float, y1: float) -> float:
        """:meth:`segment_clearance` for one segment (x0, y0) -> (x1, y1) on floats [m]."""
        sx, sy = x1 - x0, y1 - y0
        seg_len2 = sx * sx + sy * sy
        clear = math.inf
        for ox, oy, reach in self._reach:  # type: ignore[attr-defined]
            rx, ry = ox - x0, oy - y0
            t = (rx * sx + ry * sy) / seg_len2 if seg_len2 > 0 else 0.0
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            clear = min(clear, math.hypot(rx - t * sx, ry - t * sy) - reach)
        return clear

    def out_of_map_one(self, x: float, y: float) -> bool:
        """:meth:`out_of_map` for one robot centre (x, y) on floats."""
        m = self.robot_radius
        return not (m <= x <= self.width - m and m <= y <= self.height - m)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (what ``layout.json`` holds)."""
        return {
            "width": self.width,
            "height": self.height,
            "robot_radius": self.robot_radius,
            "obstacles": [
                {"x": float(x), "y": float(y), "radius": float(r)} for x, y, r in self.obstacles
            ],
        }

    def save(self, path: str | Path) -> None:
        """Write the layout as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> World:
        """Inverse of :meth:`to_dict`."""
        obstacles = np.array(
            [[o["x"], o["y"], o["radius"]] for o in data.get("obstacles", [])], dtype=float
        )
        return cls(
            width=float(data["width"]),
            height=float(data["height"]),
            obstacles=obstacles.reshape(-1, 3),
            robot_radius=float(data["robot_radius"]),
        )


def sample_obstacles(
    *,
    count: int,
    diameter_range: tuple[float, float],
    width: float,
    height: float,
    keep_free: list[tuple[float, float]],
    free_radius: float,
    layout_seed: int,
    max_tries: int = 10_000,
) -> np.ndarray:
    """Rejection-sample ``count`` non-overlapping circular obstacles, shape (count, 3).

    Diameters are uniform in ``diameter_range`` (paper: (1.5, 2.5)). Obstacles lie fully
    inside the map, do not overlap one another, and keep a disc of ``free_radius`` [m] around
    each point in ``keep_free`` (start and target) clear. Deterministic in ``layout_seed``.

    Raises:
        LayoutError: when ``max_tries`` draws did not place every obstacle.
    """
    if count < 0:
        raise LayoutError(f"env.obstacles.count: must be >= 0, got {count}")
    low, high = diameter_range
    if not 0 < low <= high:
        raise LayoutError(
            f"env.obstacles.diameter_range: need 0 < low <= high, got [{low}, {high}]"
        )
    rng = np.random.default_rng(layout_seed)
    placed: list[tuple[float, float, float]] = []
    tries = 0
    while len(placed) < count:
        tries += 1
        if tries > max_tries:
            raise LayoutError(
                f"env.obstacles: could not place {count} obstacles of diameter {low}-{high} m "
                f"on a {width}x{height} m map after {max_tries} tries "
                f"(placed {len(placed)}); lower env.obstacles.count or the diameters"
            )
        radius = rng.uniform(low, high) / 2.0
        if 2 * radius >= min(width, height):
            continue
        x = rng.uniform(radius, width - radius)
        y = rng.uniform(radius, height - radius)
        if any(np.hypot(x - fx, y - fy) < radius + free_radius for fx, fy in keep_free):
            continue
        if any(np.hypot(x - ox, y - oy) < radius + orad for ox, oy, orad in placed):
            continue
        placed.append((x, y, radius))
    return np.array(placed, dtype=float).reshape(-1, 3)


class WorldBatch:
    """The worlds of N robots on one map size, obstacles padded to K per robot.

    Robot i's obstacles fill rows ``obstacles[i, :counts[i]]`` (x, y, radius) [m]; padding
    rows never collide (reach -inf) and are never sensed. The batched tests below repeat
    :meth:`World.collides_one` and :meth:`World.out_of_map_one` operation for operation on
    arrays (N,), so each robot's flags equal its scalar world's.

    Args:
        worlds: the N robots' worlds; same width, height and robot radius.
    """

    def __init__(self, worlds: list[World]) -> None:
        if not worlds:
            raise ValueError("num_envs: need at least one robot")
        first = worlds[0]
        self.width, self.height = float(first.width), float(first.height)
        self.robot_radius = float(first.robot_radius)
        self.worlds: list[World] = []
        k = max(len(w.obstacles) for w in worlds)
        self._alloc(len(worlds), k)
        for i, world in enumerate(worlds):
            self.worlds.append(world)
            self.set(i, world)

    def _alloc(self, n: int, k: int) -> None:
        self.obstacles = np.zeros((n, k, 3))  # (N, K, 3) x, y, radius [m]
        self.reach = np.full((n, k), -np.inf)  # (N, K) radius + robot radius [m]
        self.valid = np.zeros((n, k), dtype=bool)  # (N, K) real (not padding) rows
        self.counts = np.zeros(n, dtype=np.int64)  # (N,) obstacles per robot

    def __len__(self) -> int:
        return len(self.worlds)

    def set(self, i: int, world: World) -> None:
        """Make ``world`` robot i's (its obstacles; the map size must match)."""
        if (world.width, world.height, world.robot_radius) != (
            self.width,
            self.height,
            self.robot_radius,
        ):
            raise ValueError("WorldBatch: every robot's map and radius must be the same")
        self.worlds[i] = world
        obstacles = world.obstacles
        k = len(obstacles)
        if k > self.obstacles.shape[1]:  # more obstacles than any so far: re-pad everyone
            worlds = self.worlds
            self._alloc(len(worlds), k)
            for j, w in enumerate(worlds):
                if j != i:
                    self._fill(j, w.obstacles)
        self._fill(i, obstacles)

    def _fill(self, i: int, obstacles: np.ndarray) -> None:
        k = len(obstacles)
        self.obstacles[i] = 0.0
        self.obstacles[i, :k] = obstacles
        self.reach[i] = -np.inf
        self.reach[i, :k] = [float(r) + self.robot_radius for r in obstacles[:, 2].tolist()]
        self.valid[i] = False
        self.valid[i, :k] = True
        self.counts[i] = k

    def collides(
        self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray
    ) -> np.ndarray:
        """Whether each robot's disc moving (x0, y0) -> (x1, y1), arrays (N,) [m], touches one
        of its obstacles; bool (N,). The arithmetic of :meth:`World.collides_one`."""
        if self.obstacles.shape[1] == 0:
            return np.zeros(x0.shape, dtype=bool)
        return np.less(self.segment_distances(x0, y0, x1, y1), self.reach).any(axis=1)

    def segment_distances(
        self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray
    ) -> np.ndarray:
        """Distance [m] from each of a robot's obstacle centres (padding rows included) to its
        segment (x0, y0) -> (x1, y1), arrays (N,); (N, K). Less :attr:`reach`: the swept
        disc's clearance (+inf on padding rows)."""
        sx, sy = (x1 - x0)[:, None], (y1 - y0)[:, None]
        seg_len2 = sx * sx + sy * sy
        rx = self.obstacles[:, :, 0] - x0[:, None]
        ry = self.obstacles[:, :, 1] - y0[:, None]
        moving = seg_len2 > 0
        t = np.where(moving, (rx * sx + ry * sy) / np.where(moving, seg_len2, 1.0), 0.0)
        t = np.clip(t, 0.0, 1.0)
        return np.hypot(rx - t * sx, ry - t * sy)

    def out_of_map(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each robot's disc centred at (x, y), arrays (N,) [m], crosses a wall."""
        m = self.robot_radius
        return ~((m <= x) & (x <= self.width - m) & (m <= y) & (y <= self.height - m))
