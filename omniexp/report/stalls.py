"""``python -m omniexp.report.stalls RUN... [--policy P] [--episodes N] [--seed S] [--draw DIR]``:
where and why a policy stalls.

A stall is an episode that the step limit ends away from the target (farther than the run's
``trainer.goal_position_tol``; the ones at the position but off in heading are another
failure, ``report.gain``'s). The greedy policy is driven again on the episodes
``omniexp.evaluate`` would draw (``--episodes`` from ``--seed``, default the run's test set)
and, per stall, the table gives:

* ``stuck from``: the first step after which the robot moves less than 5 cm in 50 steps;
* the robot's distance to the target at the end [m];
* ``passage``: the width [m] of the gap between the two obstacles nearest to the robot's
  final position, surface to surface (the robot is ``2 * body_radius`` across);
* ``flips``: the share of the last 100 steps in which a wheel speed changes sign (a robot
  chattering in place: near 1);
* with the run's ``checkpoints/last.pt``: its online critic's Q (the min of TD3's two) of
  the greedy action at the start and at the stall, and the best of 4096 uniform random
  actions at the stall (near the greedy one's: the critic sees no way out either).

``--draw DIR`` saves per stall the critic's value of the greedy action over a 4 m square
around the stall (the heading held at the stall's), with the obstacles and the path.

``--training`` reads the run's TensorBoard events instead (``train/length``,
``train/final_position_error``) and gives, per ``--parts`` equal stretches of the run's
env steps, the share of its training episodes that stalled (the step limit ended them
farther than ``trainer.goal_position_tol`` from the target) and the share of the robot-steps
they took: how much of the data a stalled robot fills the buffer with.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from omniexp.agents.search import QFunction, critic_q
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy, run_episode
from omniexp.env.tasks import Task
from omniexp.errors import USER_ERRORS
from omniexp.report.draw import add_draw_options, check_draw_options, run_draw
from omniexp.report.load import ReportError, run_folders

STILL_WINDOW, STILL_DISTANCE = 50, 0.05  # [steps], [m]
FLIP_WINDOW = 100  # [steps]
RANDOM_ACTIONS = 4096
MAP_POINTS = 61  # value map positions per side (4 m: 6.7 cm apart)


@dataclass(frozen=True)
class Stall:
    """One stalled episode: see the module docstring for the fields."""

    episode: int
    layout_seed: int
    stuck_from: int
    distance: float
    passage: float
    flips: float
    robot_diameter: float
    q_start: float | None = None
    q_stall: float | None = None
    q_best_random: float | None = None


def stuck_from(path: np.ndarray) -> int:
    """The first step t after which the robot moves < 5 cm over the next 50 steps (path
    (T + 1, 3)); the last step if it never does."""
    if len(path) <= STILL_WINDOW:
        return len(path) - 1
    moved = np.hypot(*(path[STILL_WINDOW:, :2] - path[:-STILL_WINDOW, :2]).T)
    still = np.flatnonzero(moved < STILL_DISTANCE)
    return int(still[0]) if len(still) else len(path) - 1


def passage_width(obstacles: np.ndarray, xy: np.ndarray) -> float:
    """Surface-to-surface gap [m] between the two obstacles (K, 3) nearest to the point xy
    (2,) (by their surfaces); inf with fewer than two."""
    if len(obstacles) < 2:
        return float("inf")
    gaps = np.hypot(*(obstacles[:, :2] - xy).T) - obstacles[:, 2]
    a, b = obstacles[np.argsort(gaps)[:2]]
    return float(np.hypot(*(a[:2] - b[:2])) - a[2] - b[2])


def flip_rate(wheel_speeds: np.ndarray) -> float:
    """Share of the last 100 steps (T, 3) in which some wheel speed changes sign."""
    w = np.sign(wheel_speeds[-FLIP_WINDOW:])
    if len(w) < 2:
        return 0.0
    return float((w[1:] != w[:-1]).any(axis=1).mean())


def _q(q: QFunction, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    obs = np.repeat(np.asarray(obs, dtype=np.float32)[None], len(actions), axis=0)
    return q(obs, actions.astype(np.float32))


def find_stalls(
    env: OmniPoseEnv, policy: Policy, tasks: Sequence[Task], tol: float, q: QFunction | None
) -> list[tuple[Stall, np.ndarray, Task]]:
    """The stalls among ``tasks`` with their paths (T + 1, 3)."""
    rng = np.random.default_rng(0)
    out = []
    for i, task in enumerate(tasks):
        result = run_episode(env, policy, {"task": task})
        m = result.metrics
        if m["termination"] != "truncated" or m["final_position_error"] <= tol:
            continue
        path = result.path
        t0 = stuck_from(path)
        values: dict[str, float] = {}
        if q is not None:
            start_obs, _ = env.reset(options={"task": task})
            stall_obs, _ = env.reset(options={"task": replace(task, start=path[t0].copy())})
            values["q_start"] = float(_q(q, start_obs, policy(start_obs)[None])[0])
            values["q_stall"] = float(_q(q, stall_obs, policy(stall_obs)[None])[0])
            random_actions = rng.uniform(-1.0, 1.0, (RANDOM_ACTIONS, len(policy(stall_obs))))
            values["q_best_random"] = float(_q(q, stall_obs, random_actions).max())
        stall = Stall(
            episode=i,
            layout_seed=int(task.layout_seed),
            stuck_from=t0,
            distance=float(m["final_position_error"]),
            passage=passage_width(task.obstacles, path[-1, :2]),
            flips=flip_rate(result.wheel_speeds),
            robot_diameter=2 * env.world.robot_radius,
            **values,
        )
        out.append((stall, path, task))
    return out


def draw_value_map(
    env: OmniPoseEnv, policy: Policy, q: QFunction, task: Task, path: np.ndarray, out: Path
) -> None:
    """The critic's value of the greedy action on a 4 m square around the stall
    (:data:`MAP_POINTS` per side, the stall's heading), obstacles, path and target; a PNG at
    ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sx, sy, heading = path[stuck_from(path)]
    xs = np.linspace(sx - 2, sx + 2, MAP_POINTS)
    ys = np.linspace(sy - 2, sy + 2, MAP_POINTS)
    world = env.task_distribution.world(task.obstacles)
    values = np.full((len(ys), len(xs)), np.nan)
    for a, y in enumerate(ys):
        for b, x in enumerate(xs):
            xy = np.array([[x, y]])
            if world.out_of_map(xy)[0] or world.obstacle_clearance(xy)[0] < 0:
                continue
            obs, _ = env.reset(options={"task": replace(task, start=np.array([x, y, heading]))})
            values[a, b] = _q(q, obs, policy(obs)[None])[0]
    fig, ax = plt.subplots(figsize=(5, 5))
    image = ax.imshow(values, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]))
    for ox, oy, r in task.obstacles:
        ax.add_patch(plt.Circle((ox, oy), r, fill=False, color="w"))
    ax.plot(path[:, 0], path[:, 1], "r-", lw=1)
    ax.plot(*task.target[:2], "r*", ms=12)
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.set_title(f"Q of the greedy action at heading {np.degrees(heading):.0f} deg")
    fig.colorbar(image, ax=ax, fraction=0.046)
    fig.savefig(out, dpi=80, bbox_inches="tight")
    plt.close(fig)


def run_stalls(
    run_dir: Path,
    policy_name: str,
    episodes: int | None,
    seed: int | None,
    draw: Path | None,
    safety_filter: bool | None = None,
) -> list[Stall]:
    """The stalls of one run on the draw (see the module docstring)."""
    import torch

    from omniexp.agents.networks import actor_policy
    from omniexp.evaluate import load_actor, load_agent, select_actor

    torch.set_num_threads(1)
    cfg, env, tasks = run_draw(run_dir, episodes, seed, safety_filter)
    t = cfg.trainer
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]  # type: ignore[index]
    q = None
    if (run_dir / "checkpoints" / "last.pt").is_file():
        agent, state = load_agent(run_dir, cfg, obs_dim, act_dim)
        actor, q = select_actor(agent, state, policy_name, run_dir), critic_q(agent)
    else:
        actor = load_actor(run_dir, cfg, obs_dim, act_dim, policy_name)
    policy = actor_policy(actor)
    found = find_stalls(env, policy, tasks, float(t.get("goal_position_tol", 0.02)), q)
    if draw is not None and q is not None:
        (draw / run_dir.name).mkdir(parents=True, exist_ok=True)
        for stall, path, task in found:
            out = draw / run_dir.name / f"stall_{stall.episode:04d}.png"
            draw_value_map(env, policy, q, task, path, out)
    return [stall for stall, _, _ in found]


@dataclass(frozen=True)
class TrainingStalls:
    """One stretch [``start``, ``end``) of env steps of a run's training episodes."""

    start: int
    end: int
    episodes: int
    stalled: int
    steps: float  # robot-steps of the stretch's episodes
    stalled_steps: float


def training_stalls(run_dir: Path, parts: int = 4) -> list[TrainingStalls]:
    """The stalled training episodes of ``run_dir`` per ``parts`` stretches of its budget,
    from ``tb/`` (every event kept, not TensorBoard's sample)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    if not (run_dir / "resolved_config.yaml").is_file():
        raise ReportError(f"{run_dir}: no resolved_config.yaml")
    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    events = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0})
    events.Reload()
    tags = set(events.Tags().get("scalars", []))
    if not {"train/length", "train/final_position_error"} <= tags:
        raise ReportError(f"{run_dir / 'tb'}: no train/length events")
    steps = np.array([e.step for e in events.Scalars("train/length")])
    length = np.array([e.value for e in events.Scalars("train/length")])
    error = np.array([e.value for e in events.Scalars("train/final_position_error")])
    stalled = (length >= int(cfg.env.max_episode_steps)) & (
        error > float(cfg.trainer.get("goal_position_tol", 0.02))
    )
    edges = np.linspace(0, int(cfg.trainer.total_steps), parts + 1).round().astype(int)
    out = []
    for start, end in itertools.pairwise(edges):
        m = (steps > start) & (steps <= end)  # an episode counts where it ended
        out.append(
            TrainingStalls(
                int(start),
                int(end),
                int(m.sum()),
                int((m & stalled).sum()),
                float(length[m].sum()),
                float(length[m & stalled].sum()),
            )
        )
    return out


def _print_training(rows: list[tuple[Path, TrainingStalls]]) -> None:
    print("| run | env steps | episodes | stalled | share of episodes | share of robot-steps |")
    print("|---|---|---:|---:|---:|---:|")
    for d, r in rows:
        share = r.stalled / r.episodes if r.episodes else float("nan")
        steps = r.stalled_steps / r.steps if r.steps else float("nan")
        print(
            f"| {d} | {r.start}-{r.end} | {r.episodes} | {r.stalled} | {share:.1%} | {steps:.1%} |"
        )


def _cell(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.stalls", description="Where and why a policy stalls."
    )
    parser.add_argument("paths", nargs="+", help="run folders")
    add_draw_options(parser)
    parser.add_argument("--draw", type=Path, default=None, help="value map PNGs here")
    parser.add_argument(
        "--training", action="store_true", help="stalled training episodes (from tb/)"
    )
    parser.add_argument("--parts", type=int, default=4, help="stretches of the budget (4)")
    args = parser.parse_args(argv)
    try:
        check_draw_options(args)
        if args.parts < 1:
            raise ReportError(f"--parts: must be >= 1, got {args.parts}")
        run_dirs = run_folders(args.paths)
        if args.training:
            _print_training([(d, r) for d in run_dirs for r in training_stalls(d, args.parts)])
            return 0
        rows = [
            (d, s)
            for d in run_dirs
            for s in run_stalls(
                d, args.policy, args.episodes, args.seed, args.draw, args.safety_filter
            )
        ]
    except (ReportError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(
        "| run | episode | layout | stuck from | distance [m] | passage [m] | flips | "
        "Q start | Q stall | best random Q |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for d, s in rows:
        print(
            f"| {d} | {s.episode} | {s.layout_seed} | {s.stuck_from} | {s.distance:.2f} | "
            f"{s.passage:.2f} | {s.flips:.2f} | {_cell(s.q_start, 1)} | "
            f"{_cell(s.q_stall, 1)} | {_cell(s.q_best_random, 1)} |"
        )
    if rows:
        widths = np.array([s.passage for _, s in rows])
        robot = np.array([s.robot_diameter for _, s in rows])
        print(
            f"{len(rows)} stalls in {len(run_dirs)} runs; passage median {np.median(widths):.2f} m;"
            f" narrower than the robot: {np.mean(widths < robot):.0%}, than twice the robot:"
            f" {np.mean(widths < 2 * robot):.0%}"
        )
    else:
        print(f"no stalls in {len(run_dirs)} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
