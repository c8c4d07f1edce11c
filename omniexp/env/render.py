"""Figure-3-style pictures: map, obstacles, target region, target pose, robot frames, path."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from omniexp.sim.world import World


def _frame(ax: Axes, pose: np.ndarray, length: float, alpha: float = 1.0) -> None:
    """Draw the robot's local frame: body x axis red, body y axis blue (as in Figure 3)."""
    x, y, th = pose
    c, s = np.cos(th), np.sin(th)
    ax.plot([x, x + length * c], [y, y + length * s], color="tab:red", lw=2, alpha=alpha)
    ax.plot([x, x - length * s], [y, y + length * c], color="tab:blue", lw=2, alpha=alpha)


def draw_episode(
    ax: Axes,
    world: World,
    start: np.ndarray,
    target: np.ndarray,
    d0: float,
    paths: Sequence[np.ndarray] | np.ndarray,
    labels: Sequence[str] | None = None,
    frame_every: int = 25,
) -> None:
    """Draw one map and one or more paths (each (T, 3) poses) onto ``ax``."""
    if isinstance(paths, np.ndarray):
        paths = [paths]
    ax.add_patch(Rectangle((0, 0), world.width, world.height, fill=False, lw=1.5, color="black"))
    for ox, oy, r in world.obstacles:
        ax.add_patch(Circle((ox, oy), r, facecolor="gold", edgecolor="darkgoldenrod", alpha=0.9))
    ax.add_patch(Circle((target[0], target[1]), d0, fill=False, color="red", lw=1.5, ls="--"))
    length = max(world.width, world.height) * 0.04
    _frame(ax, target, length * 1.2, alpha=0.35)
    ax.plot(*start[:2], marker="s", color="gray", ms=6)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, path in enumerate(paths):
        path = np.asarray(path)
        color = "deeppink" if len(paths) == 1 else colors[i % len(colors)]
        label = labels[i] if labels else None
        ax.plot(path[:, 0], path[:, 1], color=color, lw=1.5, label=label)
        for pose in path[:: max(frame_every, 1)]:
            _frame(ax, pose, length)
        _frame(ax, path[-1], length)
        ax.add_patch(Circle(tuple(path[-1, :2]), world.robot_radius, fill=False, color=color))
    ax.set_xlim(-0.2, world.width + 0.2)
    ax.set_ylim(-0.2, world.height + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if labels:
        ax.legend(loc="upper left", fontsize=7)


def episode_figure(
    world: World,
    start: np.ndarray,
    target: np.ndarray,
    d0: float,
    paths: Sequence[np.ndarray] | np.ndarray,
    title: str = "",
    labels: Sequence[str] | None = None,
) -> Figure:
    """A standalone figure of :func:`draw_episode` (close it after use)."""
    fig = Figure(figsize=(5, 5), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    draw_episode(ax, world, start, target, d0, paths, labels=labels)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def figure_to_rgb(fig: Figure) -> np.ndarray:
    """Rasterise a figure to uint8 RGB (H, W, 3)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def render_rgb(
    world: World, start: np.ndarray, target: np.ndarray, d0: float, path: np.ndarray
) -> np.ndarray:
    """RGB array (H, W, 3) of the current episode, for ``render_mode='rgb_array'``."""
    return figure_to_rgb(episode_figure(world, start, target, d0, path))
