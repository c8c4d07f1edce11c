"""Speed of the batched vector env (issue 14 item 2): ``OmniPoseVectorEnv.step``.

    python benchmarks/bench_vector_env.py                 # ~1 min
    python benchmarks/bench_vector_env.py --rounds 3 --out /tmp/vector_env.json

Goals: >= 1 M robot-steps/s at N = 1024 with the reward terms and termination rules (the
paper's setup, random actions, autoresets included), and >= 20 k env-steps/s (robot
transitions) at N = 64 with a torch actor (the paper's 32-256-32 tanh network) choosing
Gaussian-noisy actions. The random-task workload (goal_obstacles state, shaped reward,
pose_reached, a new layout, start and target each episode) and the paper's setup with every
term and rule by the per-robot fallback (what a term without a batched form costs) are
reported beside, not against a goal. Prints the CPU, the figures (CPU time and wall time:
the machine may be shared) and the ratios to the goals; writes JSON (default
``benchmarks/results/vector_env.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from omniexp.agents.networks import Actor
from omniexp.env.omni_pose_env import OmniPoseEnv, paper_rewards, paper_terminations
from omniexp.env.rewards import CollisionPenalty, OutOfMapPenalty, RewardTerm
from omniexp.env.shaping import PoseProgress, PoseReachedBonus
from omniexp.env.states import GoalObstaclesState
from omniexp.env.terminations import OnCollision, OnOutOfMap, PoseReached, TerminationRule
from omniexp.env.transition import Transition
from omniexp.env.vector_env import OmniPoseVectorEnv

ENV_GOAL = 1e6  # robot-steps/s at N = 1024, reward and termination
ACTOR_GOAL = 2e4  # env-steps/s at N = 64, actor + noise


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def random_task_env() -> OmniPoseEnv:
    """The any-pose workload: random start, target and layout each episode."""
    return OmniPoseEnv(
        state=GoalObstaclesState(),
        rewards={
            "collision": CollisionPenalty(-100.0),
            "out_of_map": OutOfMapPenalty(-100.0),
            "progress": PoseProgress(),
            "pose_reached": PoseReachedBonus(),
        },
        terminations={
            "collision": OnCollision(),
            "out_of_map": OnOutOfMap(),
            "pose_reached": PoseReached(0.01, 0.5),
        },
        task={"start": "random", "target": "random", "layout": "random"},
    )


class ScalarTerm(RewardTerm):
    """A term seen without its batched form: the vector env's per-robot fallback."""

    def __init__(self, term: RewardTerm) -> None:
        self.term = term

    def __call__(self, t: Transition) -> float:
        return self.term(t)


class ScalarRule(TerminationRule):
    """A rule seen without its batched form: the per-robot fallback."""

    def __init__(self, rule: TerminationRule) -> None:
        self.rule = rule

    def __call__(self, t: Transition) -> bool:
        return self.rule(t)


def fallback_env() -> OmniPoseEnv:
    """The paper's setup with every reward term and rule by the per-robot fallback."""
    return OmniPoseEnv(
        rewards={k: ScalarTerm(v) for k, v in paper_rewards().items()},
        terminations={k: ScalarRule(v) for k, v in paper_terminations().items()},
    )


def timed(fn: Callable[[], int]) -> tuple[float, float, int]:
    """(CPU s, wall s, transitions) of one call of ``fn`` (which returns its transitions)."""
    c0, t0 = time.process_time(), time.perf_counter()
    n = fn()
    return time.process_time() - c0, time.perf_counter() - t0, n


def env_rate(make: Callable[[], OmniPoseEnv], n: int, steps: int, seed: int) -> dict[str, float]:
    """Robot-steps/s of ``steps`` vector steps of N robots on uniform random actions."""
    vec = OmniPoseVectorEnv(n, env=make())
    vec.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    for a in actions[:20]:  # warm-up
        vec.step(a)

    ends = 0

    def run() -> int:
        nonlocal ends
        for a in actions:
            _, _, terminated, truncated, _ = vec.step(a)
            ends += int(terminated.sum() + truncated.sum())
        return steps * n

    cpu, wall, transitions = timed(run)
    return {
        "cpu_robot_steps_per_s": transitions / cpu,
        "wall_robot_steps_per_s": transitions / wall,
        "episodes_ended": float(ends),
    }


def actor_rate(n: int, steps: int, seed: int, sigma: float = 0.3) -> dict[str, float]:
    """Env-steps/s of N robots acting by a torch actor plus N(0, sigma) noise, clipped."""
    vec = OmniPoseVectorEnv(n)
    obs, _ = vec.reset(seed=seed)
    torch.manual_seed(seed)
    actor = Actor(int(obs.shape[1]), 3)
    rng = np.random.default_rng(seed)

    def run(k: int) -> int:
        nonlocal obs
        for _ in range(k):
            with torch.no_grad():
                a = actor(torch.from_numpy(obs)).numpy()
            a = np.clip(a + sigma * rng.standard_normal(a.shape, dtype=np.float32), -1.0, 1.0)
            obs, _, _, _, _ = vec.step(a)
        return k * n

    run(50)  # warm-up
    cpu, wall, transitions = timed(lambda: run(steps))
    return {"cpu_env_steps_per_s": transitions / cpu, "wall_env_steps_per_s": transitions / wall}


def median_dict(rows: list[dict[str, float]]) -> dict[str, float]:
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=1000, help="vector steps at N = 1024")
    parser.add_argument("--actor-steps", type=int, default=2000, help="vector steps at N = 64")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the actor")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/vector_env.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    rounds = range(args.rounds)
    paper = median_dict([env_rate(OmniPoseEnv, 1024, args.steps, seed=r) for r in rounds])
    tasks = median_dict([env_rate(random_task_env, 1024, args.steps, seed=r) for r in rounds])
    fallback_steps = max(1, args.steps // 10)
    fallback = median_dict([env_rate(fallback_env, 1024, fallback_steps, seed=r) for r in rounds])
    acting = median_dict([actor_rate(64, args.actor_steps, seed=r) for r in rounds])
    ratios = {
        "n1024_env_cpu": paper["cpu_robot_steps_per_s"] / ENV_GOAL,
        "n1024_env_wall": paper["wall_robot_steps_per_s"] / ENV_GOAL,
        "n64_actor_cpu": acting["cpu_env_steps_per_s"] / ACTOR_GOAL,
        "n64_actor_wall": acting["wall_env_steps_per_s"] / ACTOR_GOAL,
    }
    result: dict[str, Any] = {
        "n1024_paper": paper,
        "n1024_random_tasks": tasks,
        "n1024_paper_per_robot_fallback": fallback,
        "n64_actor_noise": acting,
        "goals": {"n1024_robot_steps_per_s": ENV_GOAL, "n64_env_steps_per_s": ACTOR_GOAL},
        "ratio_to_goal": ratios,
        "machine": {
            "cpu": cpu_name(),
            "cpu_count": os.cpu_count(),
            "load_average": os.getloadavg(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
        },
    }
    print(f"CPU: {cpu_name()} ({os.cpu_count()} cores, load average {os.getloadavg()})")
    print("OmniPoseVectorEnv.step, median of rounds: CPU | wall")
    for name, row, key in (
        ("N = 1024, paper (R1-R6, 3 rules), random actions", paper, "robot_steps_per_s"),
        ("N = 1024, random tasks (goal_obstacles, shaped)", tasks, "robot_steps_per_s"),
        ("N = 1024, paper, terms and rules by the fallback", fallback, "robot_steps_per_s"),
        ("N = 64, torch actor + Gaussian noise", acting, "env_steps_per_s"),
    ):
        print(f"  {row['cpu_' + key] / 1e6:6.3f} | {row['wall_' + key] / 1e6:6.3f} M/s  {name}")
    print(
        f"ratio to goal (>= 1 meets it): N = 1024 >= {ENV_GOAL / 1e6:.0f} M/s: "
        f"{ratios['n1024_env_cpu']:.2f}x CPU, {ratios['n1024_env_wall']:.2f}x wall; "
        f"N = 64 actor >= {ACTOR_GOAL / 1e3:.0f} k/s: {ratios['n64_actor_cpu']:.2f}x CPU, "
        f"{ratios['n64_actor_wall']:.2f}x wall"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
