"""``python -m omniexp.report.gain RUN... [--policy P] [--targets 8] [--angles 0.5 1 2]``:
the closed-loop gain of a policy at the target pose.

For each of a run's first ``--targets`` test episodes, the robot is put exactly at the target
position with its heading ``d`` degrees off (d = -angles ... +angles), the greedy policy takes
one step on the episode's layout, and m = (heading error after) / (heading error before) is
read. Near d = 0, |m| < 1 means the error shrinks (m < 0: it overshoots, the sign flips every
step); |m| > 1 means it grows until |m| comes back to 1, where the policy settles into a
period-2 cycle around the target orientation: the episodes that end at the position but a
degree or two off in orientation. Per run: the median of m over the targets at each d.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from omniexp.build import make_env
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy
from omniexp.env.tasks import Task, episode_set
from omniexp.errors import USER_ERRORS
from omniexp.report.load import ReportError, expand_paths, find_run_dirs
from omniexp.sim.angles import wrap


def heading_multipliers(
    env: OmniPoseEnv, policy: Policy, tasks: Sequence[Task], angles_deg: Sequence[float]
) -> np.ndarray:
    """m per task and signed offset: (len(tasks), 2 * len(angles)), offsets ordered
    -angles[::-1] then +angles [deg]. Each entry is one greedy step from the target position
    with the heading error d (target heading - heading)."""
    offsets = [-a for a in reversed(angles_deg)] + list(angles_deg)
    out = np.empty((len(tasks), len(offsets)))
    for i, task in enumerate(tasks):
        tx, ty, ttheta = (float(v) for v in task.target)
        for j, d in enumerate(offsets):
            start = np.array([tx, ty, ttheta - math.radians(d)])
            obs, _ = env.reset(options={"task": replace(task, start=start)})
            env.step(policy(obs))
            after = math.degrees(wrap(ttheta - float(env.path[-1][2])))
            out[i, j] = after / d
    return out


def run_gain(run_dir: Path, policy_name: str, targets: int, angles: Sequence[float]) -> np.ndarray:
    """The median m over ``targets`` test targets of one run, per signed offset."""
    from omniexp.evaluate import load_policy

    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    env = make_env(cfg, evaluation=True)
    t = cfg.trainer
    tasks = episode_set(
        env.task_distribution, env.configured_task, int(t.test_seed), targets, "test"
    )
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    assert obs_shape is not None and act_shape is not None
    policy = load_policy(run_dir, cfg, obs_shape[0], act_shape[0], policy_name)
    return np.median(heading_multipliers(env, policy, tasks, angles), axis=0)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.gain",
        description="The heading-error multiplier of one greedy step at the target pose.",
    )
    parser.add_argument("paths", nargs="+", help="run folders (with checkpoints/last.pt)")
    parser.add_argument("--policy", default="last", help="last | last_target | best")
    parser.add_argument("--targets", type=int, default=8, help="test targets per run (8)")
    parser.add_argument(
        "--angles", type=float, nargs="+", default=[0.5, 1.0, 2.0], help="[deg] (0.5 1 2)"
    )
    args = parser.parse_args(argv)
    try:
        if args.targets < 1 or not all(a > 0 for a in args.angles):
            raise ReportError("--targets: must be >= 1; --angles: must be > 0 [deg]")
        run_dirs = [d for root in expand_paths(args.paths) for d in find_run_dirs(root)]
        if not run_dirs:
            raise ReportError(f"{' '.join(args.paths)}: no run folders")
        angles = sorted(args.angles)
        rows = [(d, run_gain(d, args.policy, args.targets, angles)) for d in run_dirs]
    except (ReportError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    offsets = [-a for a in reversed(angles)] + angles
    print("| run | " + " | ".join(f"m at {d:+g} deg" for d in offsets) + " |")
    print("|---|" + "---:|" * len(offsets))
    for run_dir, m in rows:
        print(f"| {run_dir} | " + " | ".join(f"{v:+.2f}" for v in m) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
