"""``python -m omniexp.report.failures RUN_OR_SWEEP... [--by line|distance|edge|room|all]
[--episodes FILE]``:
where a policy's test episodes fail.

Each run's test episodes (``test_episodes.jsonl``, or the ``episodes`` of an
``omniexp.evaluate`` record given by ``--episodes``) are split by a property of the task
alone, known before the episode runs:

* ``line``: whether the straight line from start to target is blocked, i.e. the robot's disc
  moved along it would touch an obstacle (:meth:`World.segment_clearance` < 0), or passes
  an obstacle by less than ``--near`` metres, or is clear;
* ``distance``: the start-target distance [m], in 2 m bins;
* ``edge``: how near the map's edge the episode begins or ends: the smaller of the start's
  and the target's distance to the nearest edge [m], in the bins of ``EDGE_BINS``;
* ``room``: the margin [m] the task's widest path from start to target keeps from every
  obstacle and edge (:func:`omniexp.sim.widest.widest_path_clearance`; never more than the
  start's or target's own), in the bins of ``ROOM_BINS``: one and two robot diameters;
* ``all``: one group, every episode (a record's overall rates with their CI over runs).

Per group: its episodes (pooled over runs, and their share), then the within-goal,
collision, left-map and stalled (ended by the step limit, not within goal) rates, and the
part of the stalled ones that end at the position but off in heading (within the run's
``trainer.goal_position_tol``, not its orientation tolerance: a policy cycling around the
target heading), as the mean over runs of each run's rate in that group, with a 95%
bootstrap CI over runs (seeds are the unit). A run with no episode in a group does not count
for it. ``--out FILE.json`` keeps the table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from omniexp.build import make_env
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.report.load import ReportError, run_folders
from omniexp.report.stats import bootstrap_ci
from omniexp.runfiles import read_resolved_config
from omniexp.sim.widest import widest_path_clearance

GROUPINGS = ("line", "distance", "edge", "room", "all")
DISTANCE_BIN = 2.0  # [m]
EDGE_BINS = (0.75, 1.5)  # [m]
EDGE_GROUPS = (
    f"< {EDGE_BINS[0]:g} m",
    f"{EDGE_BINS[0]:g}-{EDGE_BINS[1]:g} m",
    f">= {EDGE_BINS[1]:g} m",
)
ROOM_BINS = (0.25, 0.5)  # [m] one and two diameters of the paper's robot
ROOM_GROUPS = (
    f"< {ROOM_BINS[0]:g} m",
    f"{ROOM_BINS[0]:g}-{ROOM_BINS[1]:g} m",
    f">= {ROOM_BINS[1]:g} m",
)
#: the first column's heading per grouping
HEADINGS = {
    "line": "straight line start-target",
    "distance": "start-target distance",
    "edge": "start or target from the map's edge",
    "room": "margin of the widest path start-target",
    "all": "episodes",
}
OUTCOMES = ("within_goal", "collision", "out_of_map", "stalled", "off_heading")


def read_episodes(run_dir: Path, name: str | None) -> tuple[list[dict[str, Any]], bool]:
    """A run's test episodes and whether their layouts come from the random-layout generator
    whatever the run's task says (an ``omniexp.evaluate --layouts`` record)."""
    if name is None:
        path = run_dir / "test_episodes.jsonl"
        if not path.is_file():
            raise ReportError(f"{run_dir}: no test_episodes.jsonl (a run with a test set)")
        lines = path.read_text().splitlines()
        return [json.loads(line) for line in lines if line.strip()], False
    path = run_dir / name
    if not path.is_file():
        raise ReportError(f"--episodes: {path} does not exist")
    record = json.loads(path.read_text())
    if "episodes" not in record:
        raise ReportError(f"--episodes: {path} has no 'episodes' (an omniexp.evaluate record)")
    return list(record["episodes"]), bool(record.get("layouts"))


def episode_obstacles(env: OmniPoseEnv, row: dict[str, Any], generated: bool) -> np.ndarray:
    """The obstacles (K, 3) episode ``row`` ran on: the random-layout generator's layout
    ``row['layout_seed']``, or the run's own fixed layout."""
    if generated or env.task_distribution.layout == "random":
        return env.task_distribution.layout_obstacles(int(row["layout_seed"]))
    return env.world.obstacles


def line_clearance(env: OmniPoseEnv, row: dict[str, Any], generated: bool) -> float:
    """Gap [m] between the obstacles and the robot moved straight from start to target."""
    world = env.task_distribution.world(episode_obstacles(env, row, generated))
    start = np.asarray(row["start"][:2], dtype=float)[None]
    target = np.asarray(row["target"][:2], dtype=float)[None]
    return float(world.segment_clearance(start, target)[0])


def edge_distance(env: OmniPoseEnv, row: dict[str, Any]) -> float:
    """The smaller of the start's and the target's distance [m] to the map's nearest edge."""
    width, height = env.world.width, env.world.height
    return min(min(x, y, width - x, height - y) for x, y in (row["start"][:2], row["target"][:2]))


def edge_group(distance: float) -> str:
    """The ``EDGE_GROUPS`` name of an edge distance [m]."""
    return EDGE_GROUPS[sum(distance >= bound for bound in EDGE_BINS)]


#: widest-path margins [m] already computed, by task (obstacles, start, target): the runs of
#: a set share their episodes
_ROOM: dict[tuple[bytes, tuple[float, ...], tuple[float, ...]], float] = {}


def room(env: OmniPoseEnv, row: dict[str, Any], generated: bool) -> float:
    """The margin [m] of the widest path from episode ``row``'s start to its target."""
    obstacles = np.ascontiguousarray(episode_obstacles(env, row, generated), dtype=float)
    key = (obstacles.tobytes(), tuple(row["start"][:2]), tuple(row["target"][:2]))
    if key not in _ROOM:
        world = env.task_distribution.world(obstacles)
        _ROOM[key] = widest_path_clearance(world, np.array(key[1]), np.array(key[2]))
    return _ROOM[key]


def room_group(margin: float) -> str:
    """The ``ROOM_GROUPS`` name of a widest path's margin [m]."""
    return ROOM_GROUPS[sum(margin >= bound for bound in ROOM_BINS)]


def group_of(by: str, env: OmniPoseEnv, row: dict[str, Any], generated: bool, near: float) -> str:
    if by == "all":
        return "all"
    if by == "room":
        return room_group(room(env, row, generated))
    if by == "edge":
        return edge_group(edge_distance(env, row))
    if by == "line":
        gap = line_clearance(env, row, generated)
        return "blocked" if gap < 0 else f"clear by < {near:g} m" if gap < near else "clear"
    distance = math.dist(row["start"][:2], row["target"][:2])
    low = DISTANCE_BIN * math.floor(distance / DISTANCE_BIN)
    return f"{low:g}-{low + DISTANCE_BIN:g} m"


def outcomes(row: dict[str, Any], position_tol: float) -> dict[str, bool]:
    """One episode's outcome flags; ``position_tol`` [m] is the goal's position tolerance."""
    stalled = row.get("termination") == "truncated" and not row["within_goal"]
    return {
        "within_goal": bool(row["within_goal"]),
        "collision": bool(row["collision"]),
        "out_of_map": bool(row["out_of_map"]),
        "stalled": stalled,
        "off_heading": stalled and float(row["final_position_error"]) <= position_tol,
    }


def run_groups(
    run_dir: Path, by: str, episodes: str | None, near: float
) -> dict[str, list[dict[str, bool]]]:
    """One run's episodes' outcomes by group."""
    config = read_resolved_config(run_dir)
    if config is None:
        raise ReportError(f"{run_dir}: no readable resolved_config.yaml (a run folder)")
    env = make_env(OmegaConf.create(config), evaluation=True)
    rows, generated = read_episodes(run_dir, episodes)
    position_tol = float(config["trainer"]["goal_position_tol"])
    groups: dict[str, list[dict[str, bool]]] = {}
    for row in rows:
        group = group_of(by, env, row, generated, near)
        groups.setdefault(group, []).append(outcomes(row, position_tol))
    return groups


def group_order(by: str, name: str) -> tuple[float, str]:
    """Sort key of group ``name`` of grouping ``by``: clear before blocked, bins by value."""
    if by == "all":
        return (0.0, name)
    if by == "edge":
        return (float(EDGE_GROUPS.index(name)), name)
    if by == "room":
        return (float(ROOM_GROUPS.index(name)), name)
    if by == "line":
        return (["clear", "blocked"].index(name) if name in ("clear", "blocked") else 0.5, name)
    return (float(name.split("-")[0]), name)


def failure_table(
    run_dirs: Sequence[Path], by: str = "line", episodes: str | None = None, near: float = 0.3
) -> list[dict[str, Any]]:
    """One row per group: ``group``, ``episodes``, ``share``, ``runs`` and per outcome its
    mean over runs and ``<outcome>_ci`` (low, high)."""
    per_run = [run_groups(d, by, episodes, near) for d in run_dirs]
    total = sum(len(v) for groups in per_run for v in groups.values())
    names = sorted({g for groups in per_run for g in groups}, key=lambda n: group_order(by, n))
    table = []
    for name in names:
        cells = [groups[name] for groups in per_run if groups.get(name)]
        count = sum(len(c) for c in cells)
        row: dict[str, Any] = {
            "group": name,
            "episodes": count,
            "share": count / total,
            "runs": len(cells),
        }
        for outcome in OUTCOMES:
            rates = np.array([np.mean([e[outcome] for e in c]) for c in cells])
            row[outcome] = float(rates.mean())
            row[f"{outcome}_ci"] = bootstrap_ci([rates])
        table.append(row)
    return table


def markdown(table: list[dict[str, Any]], by: str) -> str:
    lines = [
        f"| {HEADINGS[by]} | episodes (share) | runs | within goal [95% CI] | collision | left map "
        "| stalled | of which at the position, off heading |",
        "|---|---:|---:|---|---|---|---|---|",
    ]

    def pct(row: dict[str, Any], key: str) -> str:
        low, high = row[f"{key}_ci"]
        ci = "" if math.isnan(low) else f" [{100 * low:.1f}, {100 * high:.1f}]"
        return f"{100 * row[key]:.1f}%{ci}"

    for row in table:
        cells = [pct(row, k) for k in OUTCOMES]
        lines.append(
            f"| {row['group']} | {row['episodes']} ({100 * row['share']:.0f}%) | {row['runs']} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.failures",
        description="Split runs' test episodes by a property of the task and report the "
        "outcome rates per group (mean over runs, 95%% CI).",
    )
    parser.add_argument("paths", nargs="+", help="run folders or folders holding them")
    add_episode_options(parser, by="line")
    parser.add_argument("--out", type=Path, help="also write the table as JSON here")
    return parser.parse_args(argv)


def add_episode_options(parser: argparse.ArgumentParser, by: str, pooled: bool = False) -> None:
    """``--episodes`` (which record of each run; ``pooled``: one or more), ``--by`` (default
    ``by``) and ``--near``."""
    parser.add_argument(
        "--episodes",
        nargs="+" if pooled else None,
        help="each run's omniexp.evaluate record to read instead of test_episodes.jsonl, "
        "e.g. evaluation_fresh_seed20261231.json" + (" (several: pooled)" if pooled else ""),
    )
    parser.add_argument("--by", choices=GROUPINGS, default=by, help="the episodes' groups")
    parser.add_argument(
        "--near", type=float, default=0.3, help="[m] --by line: 'clear by less than' this"
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if not args.near > 0:
            raise ReportError(f"--near: must be > 0 (metres), got {args.near}")
        run_dirs = run_folders(args.paths)
        if args.out is not None and args.out.exists():
            raise ReportError(f"--out: {args.out} exists; choose another file")
        table = failure_table(run_dirs, args.by, args.episodes, args.near)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(table, args.by))
    print(f"{len(run_dirs)} runs, {sum(r['episodes'] for r in table)} episodes")
    if args.out is not None:
        record = {"by": args.by, "runs": [str(d) for d in run_dirs], "groups": table}
        args.out.write_text(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
