"""One episode of a policy in the env (greedy evaluation, the reference controller) and the
metrics ``metrics.json`` reports for it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from omniexp.env.omni_pose_env import OmniPoseEnv

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class EpisodeResult:
    """One episode: its path (T + 1, 3), wheel speeds (T, 3) [rad/s], per-term reward sums
    and the scalar metrics (see :func:`episode_metrics`)."""

    path: np.ndarray
    wheel_speeds: np.ndarray
    reward_terms: dict[str, float]
    metrics: dict[str, Any] = field(default_factory=dict)


def run_episode(
    env: OmniPoseEnv, policy: Policy, options: dict[str, Any] | None = None
) -> EpisodeResult:
    """Roll out ``policy`` (obs -> action) from the start pose until the episode ends;
    ``options`` go to ``env.reset`` (e.g. ``{"task": task}``)."""
    obs, info = env.reset(options=options)
    min_distance = info["distance"]
    total, length = 0.0, 0
    wheels: list[np.ndarray] = []
    terms: dict[str, float] = {}
    done = False
    collision = out_of_map = terminated = False
    termination: list[str] = []
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        length += 1
        wheels.append(np.asarray(info["wheel_speeds"], dtype=float))
        for name, value in info["reward_terms"].items():
            terms[name] = terms.get(name, 0.0) + value
        min_distance = min(min_distance, info["distance"])
        collision, out_of_map = info["collision"], info["out_of_map"]
        termination = info["termination"]
        done = terminated or truncated
    path = env.path
    wheel_arr = np.array(wheels).reshape(-1, 3)
    final_error = float(info["distance"])
    safe = not (collision or out_of_map)
    metrics = {
        "final_position_error": final_error,
        "min_distance": float(min_distance),
        "orientation_error_deg": abs(float(info["orientation_error_deg"])),
        "final_orientation_deg": math.degrees(
            math.atan2(math.sin(path[-1, 2]), math.cos(path[-1, 2]))
        ),
        "success": bool(safe and final_error <= env.d0),
        "collision": bool(collision),
        "out_of_map": bool(out_of_map),
        "terminated": bool(terminated),
        "termination": ",".join(termination) if termination else "truncated",
        "episode_length": length,
        "path_length": float(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum()),
        "wheel_speed_change": float(np.abs(np.diff(wheel_arr, axis=0)).mean())
        if length > 1
        else 0.0,
        "return": float(total),
    }
    return EpisodeResult(path=path, wheel_speeds=wheel_arr, reward_terms=terms, metrics=metrics)
