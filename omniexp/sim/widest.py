"""How much room a task leaves: the clearance of the widest path between two points.

:func:`widest_path_clearance` is the largest margin [m] that some path of the robot's centre
from a start to a goal keeps between the robot's disc and every obstacle and map edge along
the whole way (a *maximin* or bottleneck path). It tells whether a task forces the robot
through a tight passage: a policy that squeezes into a gap narrower than its body on a task
whose widest path keeps 0.3 m chose the squeeze. The margin is found on a grid of spacing
``resolution`` (8-connected nodes, bisected on the margin with :func:`scipy.ndimage.label`),
so it is exact to about one grid spacing, and never above the start's or goal's own margin.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from omniexp.sim.world import World

#: 8-connectivity for :func:`scipy.ndimage.label`.
_EIGHT = np.ones((3, 3), dtype=bool)


def widest_path_clearance(
    world: World, start: np.ndarray, goal: np.ndarray, resolution: float = 0.02, tol: float = 1e-3
) -> float:
    """The margin [m] the widest path from ``start`` to ``goal`` ((x, y, ...) [m]) keeps from
    obstacles and edges (see the module docstring), to within ``resolution`` [m] (> 0) plus
    ``tol`` [m] (> 0, the bisection's); ``-inf`` if no grid path keeps a margin >= 0 (the
    robot does not fit through)."""
    if not resolution > 0 or not tol > 0:
        raise ValueError(
            f"widest path: resolution and tol must be > 0 [m], got {resolution} and {tol}"
        )
    ends = np.array([np.asarray(start, dtype=float)[:2], np.asarray(goal, dtype=float)[:2]])
    xs = np.arange(0.0, world.width + 0.5 * resolution, resolution)
    ys = np.arange(0.0, world.height + 0.5 * resolution, resolution)
    gx, gy = np.meshgrid(xs, ys)
    field = world.clearance(np.stack([gx, gy], axis=-1))  # (ny, nx)
    nodes = [
        (int(np.clip(round(y / resolution), 0, len(ys) - 1)),
         int(np.clip(round(x / resolution), 0, len(xs) - 1)))
        for x, y in ends
    ]  # fmt: skip
    cap = float(world.clearance(ends).min())

    def joined(margin: float) -> bool:
        labels, _ = ndimage.label(field >= margin, structure=_EIGHT)
        a, b = (int(labels[n]) for n in nodes)
        return a != 0 and a == b

    low, high = 0.0, min(cap, float(min(field[n] for n in nodes)))
    if high < 0 or not joined(low):
        return float("-inf")
    while high - low > tol:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if joined(mid) else (low, mid)
    return min(low, cap)
