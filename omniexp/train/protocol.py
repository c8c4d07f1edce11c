"""The evaluation protocol: greedy episodes on a fixed set of tasks, summarised as rates.

A run evaluates on two sets drawn once from their own seeds (omniexp/env/tasks.py): the
*validation* set at every periodic evaluation (``trainer.final_policy=best`` selects on it and
on nothing else) and the disjoint *test* set at the end (``metrics.json`` ``test_*``).
``python -m omniexp.evaluate`` runs the same episodes from outside a run.

An episode is *within goal* when it ends at most ``goal_position_tol`` [m] and
``goal_orientation_tol_deg`` [deg] from the target pose, without collision and inside the map.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.rollout import Policy, run_episode
from omniexp.env.tasks import Task


@dataclass(frozen=True)
class Tolerance:
    """What "within goal" means: position [m] and orientation [deg]."""

    position: float = 0.02
    orientation_deg: float = 1.0


#: Summary keys (``metrics.json`` has them as ``test_<key>``, evaluations as ``val_<key>``).
SUMMARY_KEYS = (
    "within_goal_rate",
    "success_rate",
    "collision_rate",
    "out_of_map_rate",
    "position_error_median",
    "position_error_p95",
    "orientation_error_deg_median",
    "orientation_error_deg_p95",
    "episodes",
)


def episode_row(task: Task, metrics: dict[str, Any], tol: Tolerance) -> dict[str, Any]:
    """One episode's record: its task, where it ended and how."""
    safe = not (metrics["collision"] or metrics["out_of_map"])
    return {
        **task.to_dict(),
        "final_position_error": float(metrics["final_position_error"]),
        "orientation_error_deg": float(metrics["orientation_error_deg"]),
        "within_goal": bool(
            safe
            and metrics["final_position_error"] <= tol.position
            and metrics["orientation_error_deg"] <= tol.orientation_deg
        ),
        "success": bool(metrics["success"]),
        "collision": bool(metrics["collision"]),
        "out_of_map": bool(metrics["out_of_map"]),
        "episode_length": int(metrics["episode_length"]),
        "termination": str(metrics["termination"]),
    }


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Rates in [0, 1] and error quantiles [m, deg] over episode rows (:data:`SUMMARY_KEYS`)."""
    if not rows:
        return {key: math.nan for key in SUMMARY_KEYS} | {"episodes": 0}
    pos = np.array([r["final_position_error"] for r in rows])
    ori = np.array([r["orientation_error_deg"] for r in rows])

    def rate(key: str) -> float:
        return float(np.mean([bool(r[key]) for r in rows]))

    return {
        "within_goal_rate": rate("within_goal"),
        "success_rate": rate("success"),
        "collision_rate": rate("collision"),
        "out_of_map_rate": rate("out_of_map"),
        "position_error_median": float(np.median(pos)),
        "position_error_p95": float(np.percentile(pos, 95)),
        "orientation_error_deg_median": float(np.median(ori)),
        "orientation_error_deg_p95": float(np.percentile(ori, 95)),
        "episodes": len(rows),
    }


def run_set(
    env: OmniPoseEnv, policy: Policy, tasks: Sequence[Task], tol: Tolerance
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Greedy episodes of ``policy`` on ``tasks`` (in order) in ``env``: (summary, rows).
    Draws from no RNG."""
    rows = [
        episode_row(task, run_episode(env, policy, options={"task": task}).metrics, tol)
        for task in tasks
    ]
    return summarize(rows), rows


def validation_score(summary: dict[str, float]) -> float:
    """Lower is better: 1 - within-goal rate; ties broken by the unsafe rate, the median
    position error [m] and the median orientation error [deg] / 100, each capped at 1 and
    scaled so that together they stay below one episode's step of the rate."""
    unsafe = summary["collision_rate"] + summary["out_of_map_rate"]
    tie = (
        min(1.0, unsafe)
        + min(1.0, summary["position_error_median"])
        + min(1.0, summary["orientation_error_deg_median"] / 100.0)
    )
    step = 1.0 / max(summary["episodes"], 1)
    return (1.0 - summary["within_goal_rate"]) + 0.99 * step * tie / 3.0
