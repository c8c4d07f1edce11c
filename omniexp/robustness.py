"""A trained policy from start poses it was not evaluated from (superseded by
``python -m omniexp.evaluate``, which runs the test protocol; kept for the commands of
docs/results.md that use it).

``python -m omniexp.robustness <run dir> [<run dir> ...] [--starts N] [--policy best|last]``
rebuilds each run's env and agent from its ``resolved_config.yaml`` and ``checkpoints/last.pt``
and drives the chosen policy greedily (no noise) from ``N`` start poses drawn uniformly over
the free map (the exploring-start distribution, seeded by ``--seed``: every run of one layout
sees the same starts), to the run's own target. ``--policy best`` (the default) is the policy
a ``trainer.final_policy=best`` run reports; it was selected on the one episode from
``env.start``, so these episodes are the check that it is not a lucky trajectory.

Per run it writes ``robustness.json`` (the summary and one row per episode) and prints a
table row; the last line is the mean over runs (runs, e.g. seeds, are the unit).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from omniexp.build import ConfigError, make_env
from omniexp.config import register_resolvers
from omniexp.env.rollout import run_episode
from omniexp.evaluate import load_policy
from omniexp.runfiles import config_file
from omniexp.train.checkpoint import CheckpointError

POLICIES = ("best", "last")
#: "within goal": the precision targets of docs/results.md (m, deg).
GOAL_POSITION, GOAL_ORIENTATION_DEG = 0.02, 1.0


def robustness(run_dir: Path, starts: int, which: str, seed: int) -> dict[str, Any]:
    """Greedy episodes of one run's policy from ``starts`` random start poses: the summary
    (rates in [0, 1], errors in m and deg) with the episodes under ``"episodes"``."""
    cfg = OmegaConf.load(config_file(run_dir))
    assert isinstance(cfg, DictConfig)
    env = make_env(cfg, evaluation=True)
    env.random_start_prob = 1.0
    env.reset(seed=seed)  # later resets draw their start poses from this stream
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    assert obs_shape is not None and act_shape is not None
    policy = load_policy(run_dir, cfg, obs_shape[0], act_shape[0], which)
    episodes = []
    for _ in range(starts):
        result = run_episode(env, policy)
        m = result.metrics
        safe = not (m["collision"] or m["out_of_map"])
        episodes.append(
            {
                "start": [round(float(v), 4) for v in result.path[0]],
                "final_position_error": m["final_position_error"],
                "orientation_error_deg": m["orientation_error_deg"],
                # the pose_reached termination rule ended it (not distance_increase etc.)
                "pose_reached": bool(safe and "pose_reached" in m["termination"].split(",")),
                "within_goal": bool(
                    safe
                    and m["final_position_error"] <= GOAL_POSITION
                    and m["orientation_error_deg"] <= GOAL_ORIENTATION_DEG
                ),
                "collision": m["collision"],
                "out_of_map": m["out_of_map"],
                "episode_length": m["episode_length"],
            }
        )
    errors = np.array([e["final_position_error"] for e in episodes])
    angles = np.array([e["orientation_error_deg"] for e in episodes])
    return {
        "policy": which,
        "starts": starts,
        "seed": seed,
        "pose_reached": float(np.mean([e["pose_reached"] for e in episodes])),
        "within_goal": float(np.mean([e["within_goal"] for e in episodes])),
        "collision_or_out": float(np.mean([e["collision"] or e["out_of_map"] for e in episodes])),
        "median_position_error": float(np.median(errors)),
        "median_orientation_error_deg": float(np.median(angles)),
        "episodes": episodes,
    }


COLUMNS = (
    "pose_reached",
    "within_goal",
    "collision_or_out",
    "median_position_error",
    "median_orientation_error_deg",
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m omniexp.robustness", description=__doc__)
    parser.add_argument("run_dirs", type=Path, nargs="+")
    parser.add_argument("--starts", type=int, default=20, help="random start poses per run")
    parser.add_argument("--policy", default="best", help="best | last")
    parser.add_argument("--seed", type=int, default=12345, help="seed of the start poses")
    args = parser.parse_args(argv)
    if args.starts < 1:
        print(f"error: --starts: must be >= 1, got {args.starts}", file=sys.stderr)
        return 2
    if args.policy not in POLICIES:
        print(
            f"error: --policy: must be one of {'|'.join(POLICIES)}, got {args.policy!r}",
            file=sys.stderr,
        )
        return 2
    register_resolvers()
    torch.set_num_threads(1)
    summaries = []
    print("| run | " + " | ".join(COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for run_dir in args.run_dirs:
        try:
            summary = robustness(run_dir, args.starts, args.policy, args.seed)
        except (ConfigError, CheckpointError, OSError, ValueError) as exc:
            print(f"error: {run_dir}: {str(exc).splitlines()[0]}", file=sys.stderr)
            return 2
        (run_dir / "robustness.json").write_text(json.dumps(summary, indent=1) + "\n")
        summaries.append(summary)
        print(f"| {run_dir} | " + " | ".join(f"{summary[c]:.4g}" for c in COLUMNS) + " |")
    mean = {c: float(np.mean([s[c] for s in summaries])) for c in COLUMNS}
    print(
        f"| mean over {len(summaries)} runs | "
        + " | ".join(f"{mean[c]:.4g}" if math.isfinite(mean[c]) else "-" for c in COLUMNS)
        + " |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
