"""``python -m omniexp.report.gain RUN... [--policy P] [--targets 8] [--angles 0.5 1 2]``:
the closed-loop gain of a policy at the target pose.

For each of a run's first ``--targets`` test episodes, the robot is put exactly at the target
position with its heading ``d`` degrees off (d = -angles ... +angles), the greedy policy takes
one step on the episode's layout, and m = (heading error after) / (heading error before) is
read. Near d = 0, |m| < 1 means the error shrinks (m < 0: it overshoots, the sign flips every
step); |m| > 1 means it grows until |m| comes back to 1, where the policy settles into a
period-2 cycle around the target orientation: the episodes that end at the position but a
degree or two off in orientation. Per run: the median of m over the targets at each d.

``--critic`` adds a row per run that asks whether the actor or its critic is off: along the
pure-rotation direction of the action space, the actions from the actor's ``-0.3`` to
``+0.3`` (61 points) are scored by the run's online critic (the min of TD3's two), and the m of
the best-scored one is read the same way. A critic m near 0 beside an actor m far from it: the
actor has not found its critic's maximum; a critic m far from 0: the critic itself cannot tell
the step that lands on the target heading from its neighbours.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from omniexp.agents.search import QFunction, critic_q
from omniexp.build import make_env
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy
from omniexp.env.tasks import Task, episode_set
from omniexp.errors import USER_ERRORS
from omniexp.report.load import ReportError, run_folders
from omniexp.sim.angles import wrap

"""obs (n, obs_dim), actions (n, act_dim) -> Q (n,)."""

SWEEP = np.linspace(-0.3, 0.3, 61)
"""Offsets along the unit pure-rotation direction of the action space scored by ``--critic``."""


def _offsets(angles_deg: Sequence[float]) -> list[float]:
    return [-a for a in reversed(angles_deg)] + list(angles_deg)


def _at_target(env: OmniPoseEnv, task: Task, d: float) -> np.ndarray:
    """Reset onto the target position with heading error ``d`` [deg]; the observation."""
    tx, ty, ttheta = (float(v) for v in task.target)
    start = np.array([tx, ty, ttheta - math.radians(d)])
    obs, _ = env.reset(options={"task": replace(task, start=start)})
    return obs


def _step_multiplier(env: OmniPoseEnv, task: Task, d: float, action: np.ndarray) -> float:
    """m of one step with ``action`` from heading error ``d`` [deg] at the target."""
    _at_target(env, task, d)
    env.step(action)
    return math.degrees(wrap(float(task.target[2]) - float(env.path[-1][2]))) / d


def heading_multipliers(
    env: OmniPoseEnv, policy: Policy, tasks: Sequence[Task], angles_deg: Sequence[float]
) -> np.ndarray:
    """m per task and signed offset: (len(tasks), 2 * len(angles)), offsets ordered
    -angles[::-1] then +angles [deg]. Each entry is one greedy step from the target position
    with the heading error d (target heading - heading)."""
    offsets = _offsets(angles_deg)
    out = np.empty((len(tasks), len(offsets)))
    for i, task in enumerate(tasks):
        for j, d in enumerate(offsets):
            out[i, j] = _step_multiplier(env, task, d, policy(_at_target(env, task, d)))
    return out


def rotation_direction(env: OmniPoseEnv) -> np.ndarray:
    """The unit action (3,) that turns the robot in place (positive: counter-clockwise)."""
    wheels = np.array(env.kinematics.inverse_one(0.0, 0.0, 1.0)) / env.kinematics.wheel_limit
    return wheels / np.linalg.norm(wheels)


def critic_multipliers(
    env: OmniPoseEnv,
    policy: Policy,
    q: QFunction,
    tasks: Sequence[Task],
    angles_deg: Sequence[float],
) -> np.ndarray:
    """Like :func:`heading_multipliers`, for the action the critic ``q`` scores best among the
    actor's action plus :data:`SWEEP` times :func:`rotation_direction` (clipped to [-1, 1])."""
    u = rotation_direction(env)
    offsets = _offsets(angles_deg)
    out = np.empty((len(tasks), len(offsets)))
    for i, task in enumerate(tasks):
        for j, d in enumerate(offsets):
            obs = _at_target(env, task, d)
            actions = np.clip(policy(obs)[None] + SWEEP[:, None] * u[None], -1.0, 1.0)
            scores = q(np.repeat(obs[None], len(SWEEP), axis=0), actions.astype(np.float32))
            out[i, j] = _step_multiplier(env, task, d, actions[int(np.argmax(scores))])
    return out


def run_gain(
    run_dir: Path, policy_name: str, targets: int, angles: Sequence[float], critic: bool = False
) -> np.ndarray:
    """The median m over ``targets`` test targets of one run, per signed offset: (offsets,),
    or with ``critic`` (2, offsets): the policy's row, then its critic's best action's."""
    from omniexp.agents.networks import actor_policy
    from omniexp.evaluate import load_agent, select_actor

    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    assert isinstance(cfg, DictConfig)
    env = make_env(cfg, evaluation=True)
    t = cfg.trainer
    tasks = episode_set(
        env.task_distribution, env.configured_task, int(t.test_seed), targets, "test"
    )
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    assert obs_shape is not None and act_shape is not None
    agent, state = load_agent(run_dir, cfg, obs_shape[0], act_shape[0])
    q = critic_q(agent) if critic else None
    policy = actor_policy(select_actor(agent, state, policy_name, run_dir))
    m = np.median(heading_multipliers(env, policy, tasks, angles), axis=0)
    if q is None:
        return m
    return np.stack([m, np.median(critic_multipliers(env, policy, q, tasks, angles), axis=0)])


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
    parser.add_argument(
        "--critic", action="store_true", help="add the m of the critic's best rotation"
    )
    args = parser.parse_args(argv)
    try:
        if args.targets < 1 or not all(a > 0 for a in args.angles):
            raise ReportError("--targets: must be >= 1; --angles: must be > 0 [deg]")
        run_dirs = run_folders(args.paths)
        angles = sorted(args.angles)
        rows = [(d, run_gain(d, args.policy, args.targets, angles, args.critic)) for d in run_dirs]
    except (ReportError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    offsets = [-a for a in reversed(angles)] + angles
    print("| run | action | " + " | ".join(f"m at {d:+g} deg" for d in offsets) + " |")
    print("|---|---|" + "---:|" * len(offsets))
    for run_dir, m in rows:
        for label, row in zip(("actor", "critic's best"), np.atleast_2d(m), strict=False):
            print(f"| {run_dir} | {label} | " + " | ".join(f"{v:+.2f}" for v in row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
