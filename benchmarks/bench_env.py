"""Simulator speed: one env step (kinematics, collision, reward terms, termination rules,
observation, info) and the batched kinematics.

    python benchmarks/bench_env.py                     # ~30 s
    python benchmarks/bench_env.py --rounds 3 --out /tmp/env.json

Targets (issue 2): one ``OmniPoseEnv.step`` of the paper's setup <= 20 us; the batched
``Kinematics.step`` >= 5 million robot-steps/s at N = 1024. Prints the figures and the
ratios to target, writes JSON (default ``benchmarks/results/env.json``). Timings are the
median over rounds of a fixed amount of work; the machine is shared, so the load average is
recorded too.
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

import gymnasium as gym
import numpy as np

import omniexp  # noqa: F401  (registers the env id)
from omniexp.env.actions import Heading
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.states import GoalRelativeState
from omniexp.sim.kinematics import Kinematics

STEP_TARGET_US = 20.0
BATCH_TARGET = 5e6  # robot-steps/s at N = 1024


def time_env_steps(env: gym.Env[Any, Any], steps: int, seed: int = 0) -> tuple[float, float]:
    """Mean (wall, CPU) time [us] of ``env.step`` over ``steps`` random actions.

    Episodes are 500 steps at most (or end early on a collision); ``reset`` happens outside
    the timed blocks, so the figure is the step alone, rewards and rules included.
    """
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
    step = env.step
    wall = cpu = 0.0
    done_steps = 0
    while done_steps < steps:
        env.reset(seed=seed)
        block = actions[done_steps : done_steps + 500]
        t0, c0 = time.perf_counter(), time.process_time()
        n = 0
        for a in block:
            n += 1
            _, _, terminated, truncated, _ = step(a)
            if terminated or truncated:
                break
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        done_steps += n
    return wall / done_steps * 1e6, cpu / done_steps * 1e6


def time_call(fn: Callable[[], object], min_time: float = 0.2) -> tuple[float, float]:
    """(wall, CPU) seconds per call of ``fn``, from a loop of at least ``min_time`` s."""
    n = 1
    while True:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall >= min_time:
            return wall / n, cpu / n
        n *= 2


def kinematics_rate(n: int) -> dict[str, float]:
    """Batched ``Kinematics.step`` on N robots: us per call and robot-steps/s (wall, CPU)."""
    kin = Kinematics()
    rng = np.random.default_rng(0)
    poses = rng.uniform(0, 10, (n, 3))
    wheels = rng.uniform(-kin.wheel_limit, kin.wheel_limit, (n, 3))
    wall, cpu = time_call(lambda: kin.step(poses, wheels, 0.1))
    return {
        "wall_us_per_call": wall * 1e6,
        "cpu_us_per_call": cpu * 1e6,
        "wall_robot_steps_per_s": n / wall,
        "cpu_robot_steps_per_s": n / cpu,
    }


def median_dict(rows: list[dict[str, float]]) -> dict[str, float]:
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per round")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/env.json"))
    args = parser.parse_args()

    envs: dict[str, Callable[[], gym.Env[Any, Any]]] = {
        "paper (pose, wheel_speeds, R1-R6, distance_increase, 4 obstacles)": OmniPoseEnv,
        "goal_relative state, normalised": lambda: OmniPoseEnv(
            state=GoalRelativeState(normalize=True)
        ),
        "heading action (previous method)": lambda: OmniPoseEnv(action=Heading()),
        "paper via gymnasium.make (checker + order wrappers)": lambda: gym.make(
            "omniexp/OmniPose-v0"
        ),
    }
    env_us: dict[str, dict[str, float]] = {}
    for name, make in envs.items():
        env = make()
        time_env_steps(env, 2_000)  # warm-up
        rounds = [time_env_steps(env, args.steps, seed=r) for r in range(args.rounds)]
        env_us[name] = {
            "wall_median_us": statistics.median(w for w, _ in rounds),
            "wall_min_us": min(w for w, _ in rounds),
            "cpu_median_us": statistics.median(c for _, c in rounds),
        }
    reset_us = time_call(OmniPoseEnv().reset)[1] * 1e6
    kin = Kinematics()
    step_one_us = time_call(lambda: kin.step_one((2.0, 2.0, 0.1), (1.0, 2.0, 3.0), 0.1))[1] * 1e6
    batched = {
        str(n): median_dict([kinematics_rate(n) for _ in range(args.rounds)])
        for n in (1, 1024, 10_000)
    }

    paper = next(iter(env_us.values()))
    step_cpu, step_wall = paper["cpu_median_us"], paper["wall_median_us"]
    rate_cpu = batched["1024"]["cpu_robot_steps_per_s"]
    rate_wall = batched["1024"]["wall_robot_steps_per_s"]
    result = {
        "env_step_us": env_us,
        "env_reset_cpu_us": reset_us,
        "kinematics_step_one_cpu_us": step_one_us,
        "kinematics_batched": batched,
        "targets": {"env_step_us": STEP_TARGET_US, "robot_steps_per_s_n1024": BATCH_TARGET},
        "ratio_to_target": {
            "env_step_cpu": STEP_TARGET_US / step_cpu,
            "env_step_wall": STEP_TARGET_US / step_wall,
            "batched_n1024_cpu": rate_cpu / BATCH_TARGET,
            "batched_n1024_wall": rate_wall / BATCH_TARGET,
        },
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpu_count": os.cpu_count(),
            "load_average": os.getloadavg(),
        },
    }

    print("env step [us]: CPU median | wall median (min) over rounds")
    for name, v in env_us.items():
        print(
            f"  {v['cpu_median_us']:6.2f} | {v['wall_median_us']:6.2f} ({v['wall_min_us']:6.2f})"
            f"  {name}"
        )
    print(f"env reset {reset_us:.2f} us CPU; Kinematics.step_one {step_one_us:.2f} us CPU")
    print("batched Kinematics.step: CPU | wall")
    for n, v in batched.items():
        print(
            f"  N = {n:>6}: {v['cpu_us_per_call']:9.2f} | {v['wall_us_per_call']:9.2f} us/call, "
            f"{v['cpu_robot_steps_per_s'] / 1e6:7.2f} | "
            f"{v['wall_robot_steps_per_s'] / 1e6:7.2f} M robot-steps/s"
        )
    print(
        f"ratio to target (>= 1 meets it): env step <= {STEP_TARGET_US:.0f} us: "
        f"{STEP_TARGET_US / step_cpu:.2f}x CPU, {STEP_TARGET_US / step_wall:.2f}x wall; "
        f"N = 1024 >= {BATCH_TARGET / 1e6:.0f} M/s: {rate_cpu / BATCH_TARGET:.2f}x CPU, "
        f"{rate_wall / BATCH_TARGET:.2f}x wall"
    )
    print(f"load average {os.getloadavg()} on {os.cpu_count()} cores (CPU time is the fair")
    print("figure on a shared machine; wall time includes waiting for a core)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
