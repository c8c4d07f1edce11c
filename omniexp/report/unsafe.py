"""``python -m omniexp.report.unsafe RUN... [--policy P] [--episodes N] [--seed S]...
[--safety-filter | --no-safety-filter]``: where a policy's episodes end unsafe, and whether a
passage was the cause.

The greedy policy is driven again on the episodes ``omniexp.evaluate`` would draw
(``--episodes`` from each ``--seed``, default the run's test set) and, per episode that ends
in a collision or off the map, the table gives:

* ``kind``: ``collision`` or ``exit``, and for an exit the edge the robot left;
* ``step``: the step that ended it;
* ``clearance``: the gap [m] between the robot's disc and the nearest obstacle surface at
  its last pose (<= 0 for a collision);
* ``passage``: the width [m] of the gap the robot was in, surface to surface: for an exit,
  between that nearest obstacle and the edge the robot left; for a collision, between the
  obstacle hit and the nearest other surface (another obstacle or an edge of the map).
  The robot is ``2 * body_radius`` across;
* ``between``: what bounds the passage on the far side, ``edge`` or ``obstacle`` (the policy
  senses obstacles; the edge only with ``state.sense_walls``);
* ``widest``: the margin [m] the task's widest path from start to target keeps from every
  obstacle and edge (:func:`omniexp.sim.widest.widest_path_clearance`, to about 0.02 m). A
  squeeze into a passage narrower than the robot on a task whose widest path keeps 0.2 m
  was the policy's choice, not the task's demand.

The last line counts the unsafe ends by kind and says how many were *squeezes*: beside an
obstacle (clearance < :data:`BESIDE` m) in a passage narrower than :data:`NARROW` m, and how
many of those passages the robot does not fit through at all, and the narrowest widest path
among the tasks.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy, run_episode
from omniexp.env.tasks import Task
from omniexp.errors import USER_ERRORS
from omniexp.report.draw import add_draw_options, check_draw_options, run_draw
from omniexp.report.load import ReportError, run_folders
from omniexp.sim.widest import widest_path_clearance

EDGES = ("left", "right", "bottom", "top")
BESIDE = 0.5  # [m] clearance to an obstacle that counts as beside it
NARROW = 1.0  # [m] a passage narrower than this is a squeeze for a 0.25 m robot


@dataclass(frozen=True)
class UnsafeEnd:
    """One episode that ended in a collision or off the map (see the module docstring)."""

    seed: int | None
    episode: int
    layout_seed: int
    kind: str  # "collision" | "exit"
    edge: str | None  # the edge an exit left
    step: int
    clearance: float
    passage: float
    robot_diameter: float
    between: str = "edge"  # what bounds the passage: "edge" | "obstacle"
    widest: float = float("nan")  # [m] the margin of the task's widest path

    @property
    def squeeze(self) -> bool:
        return self.clearance < BESIDE and self.passage < NARROW


def edge_gaps(x: float, y: float, width: float, height: float) -> np.ndarray:
    """A point's distance [m] to the left, right, bottom and top edges (4,)."""
    return np.array([x, width - x, y, height - y])


def surface_gaps(obstacles: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The distance [m] from the point xy (2,) to each obstacle's surface (K,)."""
    return np.hypot(*(obstacles[:, :2] - xy).T) - obstacles[:, 2]


def exit_passage(
    obstacles: np.ndarray, xy: np.ndarray, edge: int, size: tuple[float, float]
) -> float:
    """The gap [m] between the obstacle nearest to xy and map edge ``edge`` (an EDGES index);
    inf without obstacles."""
    if not len(obstacles):
        return float("inf")
    x, y, r = obstacles[int(np.argmin(surface_gaps(obstacles, xy)))]
    return float(edge_gaps(x, y, *size)[edge] - r)


def collision_passage(
    obstacles: np.ndarray, xy: np.ndarray, size: tuple[float, float]
) -> tuple[float, str]:
    """The gap [m] between the obstacle nearest to xy (the one hit) and the nearest other
    surface, and which that is: ``edge`` (of the map) or ``obstacle``."""
    k = int(np.argmin(surface_gaps(obstacles, xy)))
    x, y, r = obstacles[k]
    others = np.delete(obstacles, k, axis=0)
    gap, between = float(edge_gaps(x, y, *size).min() - r), "edge"
    if len(others):
        to_other = float(surface_gaps(others, np.array([x, y])).min() - r)
        if to_other < gap:
            gap, between = to_other, "obstacle"
    return gap, between


def find_unsafe(
    env: OmniPoseEnv, policy: Policy, tasks: Sequence[Task], seed: int | None = None
) -> list[UnsafeEnd]:
    """The unsafe ends among ``tasks`` (drawn from ``seed``, for the table)."""
    world = env.world
    size = (float(world.width), float(world.height))
    radius = float(world.robot_radius)
    out = []
    for i, task in enumerate(tasks):
        result = run_episode(env, policy, {"task": task})
        m = result.metrics
        if not (m["collision"] or m["out_of_map"]):
            continue
        xy = result.path[-1, :2]
        obstacles = np.asarray(task.obstacles, dtype=float).reshape(-1, 3)
        gaps = surface_gaps(obstacles, xy) - radius
        clearance = float(gaps.min()) if len(gaps) else float("inf")
        if m["collision"]:
            kind, edge = "collision", None
            passage, between = collision_passage(obstacles, xy, size)
        else:
            side = int(np.argmin(edge_gaps(float(xy[0]), float(xy[1]), *size)))
            kind, edge = "exit", EDGES[side]
            passage, between = exit_passage(obstacles, xy, side, size), "edge"
        out.append(
            UnsafeEnd(
                seed=seed,
                episode=i,
                layout_seed=int(task.layout_seed),
                kind=kind,
                edge=edge,
                step=int(m["episode_length"]),
                clearance=clearance,
                passage=passage,
                robot_diameter=2 * radius,
                between=between,
                # env.world is the task's since run_episode reset the env onto it
                widest=widest_path_clearance(env.world, task.start, task.target),
            )
        )
    return out


def run_unsafe(
    run_dir: Path,
    policy_name: str,
    episodes: int | None,
    seed: int | None,
    safety_filter: bool | None = None,
) -> tuple[list[UnsafeEnd], int]:
    """The unsafe ends of one run on one draw (see the module docstring), and the number of
    episodes driven."""
    import torch

    from omniexp.agents.networks import actor_policy
    from omniexp.evaluate import load_actor

    torch.set_num_threads(1)
    cfg, env, tasks = run_draw(run_dir, episodes, seed, safety_filter)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]  # type: ignore[index]
    actor = load_actor(run_dir, cfg, obs_dim, act_dim, policy_name)
    return find_unsafe(env, actor_policy(actor), tasks, seed), len(tasks)


def summary(ends: Sequence[UnsafeEnd], runs: int, episodes: int) -> str:
    """The last line: unsafe ends by kind, the squeezes among them, the impassable ones."""
    if not ends:
        return f"no unsafe ends in {episodes} episodes of {runs} runs"
    parts = []
    for kind in ("collision", "exit"):
        of_kind = [e for e in ends if e.kind == kind]
        squeezes = [e for e in of_kind if e.squeeze]
        tight = sum(e.passage < e.robot_diameter for e in squeezes)
        edge = sum(e.between == "edge" for e in squeezes)
        parts.append(
            f"{len(of_kind)} {kind}s ({len(squeezes)} squeezes, {tight} of them narrower "
            f"than the robot, {edge} bounded by the edge)"
        )
    widths = np.array([e.passage for e in ends if e.squeeze])
    median = f"; squeeze passage median {np.median(widths):.2f} m" if len(widths) else ""
    known = [e.widest for e in ends if not np.isnan(e.widest)]
    widest = f"; the tasks' widest paths keep >= {min(known):.2f} m" if known else ""
    return (
        f"{len(ends)} unsafe ends in {episodes} episodes of {runs} runs: "
        + ", ".join(parts)
        + median
        + widest
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.unsafe",
        description="Where a policy's episodes end unsafe, and whether a passage was the cause.",
    )
    parser.add_argument("paths", nargs="+", help="run folders")
    add_draw_options(parser, several=True)
    args = parser.parse_args(argv)
    try:
        check_draw_options(args)
        run_dirs = run_folders(args.paths)
        rows, total = [], 0
        for d in run_dirs:
            for seed in args.seed:
                found, driven = run_unsafe(d, args.policy, args.episodes, seed, args.safety_filter)
                rows += [(d, e) for e in found]
                total += driven
    except (ReportError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        "| run | draw | episode | layout | kind | step | clearance [m] | passage [m] | between "
        "| widest path [m] |"
    )
    print("|---|---:|---:|---:|---|---:|---:|---:|---|---:|")
    for d, e in rows:
        kind = e.kind if e.edge is None else f"exit ({e.edge})"
        draw = "test set" if e.seed is None else str(e.seed)
        print(
            f"| {d} | {draw} | {e.episode} | {e.layout_seed} | {kind} | {e.step} | "
            f"{e.clearance:.2f} | {e.passage:.2f} | {e.between} | {e.widest:.2f} |"
        )
    print(summary([e for _, e in rows], len(run_dirs), total))
    return 0


if __name__ == "__main__":
    sys.exit(main())
