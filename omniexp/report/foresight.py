"""``python -m omniexp.report.foresight RUN... [--policy P] [--episodes N] [--seed S...]
[--steps K] [--samples M] [--no-search] [--out FILE]``: whether a run's critic foresees the
collisions and exits its actor drives into, and whether following the critic would avert them.

The greedy policy is driven on the episodes ``omniexp.evaluate`` would draw (``--episodes``
from each ``--seed``, pooled; default the run's test set). The critic's *search* at a state
(:class:`omniexp.agents.search.CriticSearch`) rates M + 1 candidate actions with the run's
online critic (the min of TD3's twins): the greedy action, M/2 uniform in [-1, 1]^act_dim
and M/2 Gaussian around the greedy one (std 0.2, clipped), drawn from a fixed seed. Its
*gap* is the best candidate's Q minus the greedy action's, >= 0: how much better than the
actor's choice the critic rates some action.

Per run the table gives:

* ``unsafe``: the episodes that end in a collision or off the map;
* the median gap over the last ``--steps`` steps before each such end, and the share of
  those steps whose gap exceeds the 90th percentile of the *control*: the steps of the
  episodes that end within goal while the robot is farther than 0.5 m from the target
  (every 5th one), where the same search beats the actor by what it beats it by anywhere;
* ``rescued``: each unsafe episode replayed from ``--steps`` steps before its end with the
  search choosing every action from there on (the argmax of its candidates): the share that
  then ends within goal, and the share that is no longer unsafe (within goal or stalled).

* ``Q of the last action``: the critic's rating of the action that ended the episode (the
  actor's, at the last step), median over the collisions and over the exits apart. Near
  the price of the end (``reward.r1`` / ``reward.r2``, -100 by default) the critic saw the
  end in the state it was in; near the control's ratings it did not (e.g. an edge that the
  state does not place in the robot's frame).

``--no-search`` measures the outcomes and the last action's rating alone (the gap, control
and rescue columns are "–"): the cost of an evaluation rather than of 1025 critic calls per
searched step (CPU time on 2026-12-25: 70–103 s per 1000 any-pose episodes, against
15–20 min per 2000 with the search). ``--steps`` and ``--samples`` set the search and are
refused with it.

A large gap before the end and a high rescue rate mean that the critic knows a way out that
the actor does not take (the actor's optimisation fails); a gap like the control's and no
rescue mean that the critic does not see the end coming (its values are wrong there).
Needs a deterministic actor (TD3 / DDPG) and the run's critic: its ``checkpoints/last.pt``,
or a collected summary's ``actors.pt`` that holds the critic.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from omniexp.agents.search import CriticSearch
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy, run_episode
from omniexp.env.tasks import Task
from omniexp.errors import USER_ERRORS
from omniexp.report.draw import add_draw_options, check_draw_options, run_draw
from omniexp.report.load import ReportError, run_folders
from omniexp.train.protocol import Tolerance, episode_row

CONTROL_DISTANCE = 0.5  # [m] control steps are farther than this from the target
CONTROL_EVERY = 5  # every 5th such step
CONTROL_QUANTILE = 0.9


@dataclass(frozen=True)
class Foresight:
    """One run's figures (see the module docstring); NaN where there is nothing to measure."""

    episodes: int
    unsafe: int
    gap_before_end: float  # median over the last K steps of the unsafe episodes
    control_gap: float  # median over the control steps
    control_gap_p90: float
    above_control: float  # share of the steps before an unsafe end with a gap > control p90
    rescued_within_goal: float  # share of the unsafe episodes
    rescued_safe: float
    collisions: int = 0
    exits: int = 0
    last_q_collision: float = float("nan")  # median Q of the action that ended a collision
    last_q_exit: float = float("nan")  # ... that left the map


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def _visited(env: OmniPoseEnv, policy: Policy, task: Task) -> tuple[list[np.ndarray], dict]:
    """The observations the greedy policy meets on ``task`` (one per action) and the
    episode's metrics."""
    seen: list[np.ndarray] = []

    def recording(obs: np.ndarray) -> np.ndarray:
        seen.append(np.array(obs, dtype=np.float32))
        return policy(obs)

    return seen, run_episode(env, recording, {"task": task}).metrics


def _replay(
    env: OmniPoseEnv, policy: Policy, search: CriticSearch, task: Task, switch: int
) -> dict:
    """The episode's metrics when the greedy policy acts for ``switch`` steps and the search's
    best candidate from then on."""
    steps = 0

    def switched(obs: np.ndarray) -> np.ndarray:
        nonlocal steps
        steps += 1
        greedy = policy(obs)
        return greedy if steps <= switch else search.rate(obs, greedy)[1]

    return run_episode(env, switched, {"task": task}).metrics


def _far_from_target(env: OmniPoseEnv, task: Task, seen: list[np.ndarray]) -> list[bool]:
    """Per observation ``seen`` of the episode just run on ``task``: whether the robot was
    farther than :data:`CONTROL_DISTANCE` from the target (read from the env's path)."""
    path = env.path[: len(seen)]
    target = np.asarray(task.target[:2], dtype=float)
    return (np.hypot(*(path[:, :2] - target).T) > CONTROL_DISTANCE).tolist()


def _share(flags: list[bool]) -> float:
    return sum(flags) / len(flags) if flags else float("nan")


def measure(
    env: OmniPoseEnv,
    policy: Policy,
    search: CriticSearch,
    tasks: Sequence[Task],
    tol: Tolerance,
    steps: int,
    searched: bool = True,
) -> Foresight:
    """The figures of ``policy`` and ``search`` on ``tasks`` (see the module docstring);
    without the gap, control and rescue figures (NaN) unless ``searched``."""
    before: list[float] = []
    control: list[float] = []
    unsafe: list[tuple[Task, int]] = []
    last_q: dict[bool, list[float]] = {True: [], False: []}  # by collision
    for task in tasks:
        seen, metrics = _visited(env, policy, task)
        row = episode_row(task, metrics, tol)
        if row["collision"] or row["out_of_map"]:
            unsafe.append((task, len(seen)))
            if searched:
                before += [search.rate(o, policy(o))[0] for o in seen[-steps:]]
            last = seen[-1][None]
            last_q[bool(row["collision"])].append(float(search.q(last, policy(seen[-1])[None])[0]))
        elif row["within_goal"] and searched:
            far = [o for o, f in zip(seen, _far_from_target(env, task, seen), strict=True) if f]
            control += [search.rate(o, policy(o))[0] for o in far[::CONTROL_EVERY]]
    p90 = float(np.quantile(control, CONTROL_QUANTILE)) if control else float("nan")
    outcomes = [
        episode_row(task, _replay(env, policy, search, task, max(length - steps, 0)), tol)
        for task, length in (unsafe if searched else [])
    ]
    return Foresight(
        episodes=len(tasks),
        unsafe=len(unsafe),
        gap_before_end=_median(before),
        control_gap=_median(control),
        control_gap_p90=p90,
        above_control=float(np.mean(np.array(before) > p90)) if before and control else np.nan,
        rescued_within_goal=_share([r["within_goal"] for r in outcomes]),
        rescued_safe=_share([not (r["collision"] or r["out_of_map"]) for r in outcomes]),
        collisions=len(last_q[True]),
        exits=len(last_q[False]),
        last_q_collision=_median(last_q[True]),
        last_q_exit=_median(last_q[False]),
    )


def run_foresight(
    run_dir: Path,
    policy_name: str,
    episodes: int | None,
    seeds: Sequence[int | None],
    steps: int,
    samples: int,
    safety_filter: bool | None = None,
    searched: bool = True,
) -> Foresight:
    """Load the run's actor and critic and measure them on the draws of ``seeds`` (see the
    module docstring)."""
    import torch

    from omniexp.evaluate import load_policy_and_critic

    torch.set_num_threads(1)
    cfg, env, tasks = run_draw(run_dir, episodes, seeds[0], safety_filter)
    for seed in seeds[1:]:
        tasks += run_draw(run_dir, episodes, seed)[2]
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]  # type: ignore[index]
    policy, q = load_policy_and_critic(run_dir, cfg, obs_dim, act_dim, policy_name)
    t = cfg.trainer
    tol = Tolerance(
        float(t.get("goal_position_tol", 0.02)), float(t.get("goal_orientation_tol_deg", 1.0))
    )
    search = CriticSearch(q, act_dim, samples)
    return measure(env, policy, search, tasks, tol, steps, searched)


def _pct(value: float) -> str:
    return "–" if np.isnan(value) else f"{value:.0%}"


def _num(value: float) -> str:
    return "–" if np.isnan(value) else f"{value:.2f}"


def markdown(rows: list[tuple[Path, Foresight]], steps: int) -> str:
    """The table of the module docstring."""
    lines = [
        f"| run | episodes | unsafe | gap, last {steps} steps (median) | control gap (median, "
        "p90) | steps above control p90 | rescued: within goal | rescued: safe | Q of the "
        "last action: collisions (n) | exits (n) |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|",
    ]
    for d, f in rows:
        lines.append(
            f"| {d} | {f.episodes} | {f.unsafe} | {_num(f.gap_before_end)} | "
            f"{_num(f.control_gap)}, {_num(f.control_gap_p90)} | {_pct(f.above_control)} | "
            f"{_pct(f.rescued_within_goal)} | {_pct(f.rescued_safe)} | "
            f"{_num(f.last_q_collision)} ({f.collisions}) | {_num(f.last_q_exit)} ({f.exits}) |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.foresight",
        description="Whether the critic foresees the actor's collisions and exits.",
    )
    parser.add_argument("paths", nargs="+", help="run folders or summaries (with the critic)")
    add_draw_options(parser, several=True)
    parser.add_argument("--steps", type=int, default=None, help="steps before an unsafe end (10)")
    parser.add_argument("--samples", type=int, default=None, help="search candidates (1024)")
    parser.add_argument(
        "--no-search",
        dest="searched",
        action="store_false",
        help="only the outcomes and the last action's rating (no gap, control or rescue)",
    )
    parser.add_argument("--out", type=Path, default=None, help="also write the rows as JSON")
    args = parser.parse_args(argv)
    try:
        check_draw_options(args)
        for key, low, default in (("steps", 1, 10), ("samples", 2, 1024)):
            value = getattr(args, key)
            if value is not None and not args.searched:
                raise ReportError(f"--{key}: sets the search, which --no-search skips; give one")
            if value is not None and value < low:
                raise ReportError(f"--{key}: must be >= {low}, got {value}")
            setattr(args, key, default if value is None else value)
        rows = [
            (
                d,
                run_foresight(
                    d,
                    args.policy,
                    args.episodes,
                    args.seed,
                    args.steps,
                    args.samples,
                    args.safety_filter,
                    args.searched,
                ),
            )
            for d in run_folders(args.paths)
        ]
    except (ReportError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(rows, args.steps))
    if args.out is not None:
        args.out.write_text(json.dumps({str(d): asdict(f) for d, f in rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
