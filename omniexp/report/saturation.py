"""``python -m omniexp.report.saturation RUN... [--policy P] [--episodes 30] [--seed S]``:
how deep a policy's actions sit in its tanh, and how much critic gradient passes there.

The actor's action is tanh(u), u (act_dim,) its pre-activation (TD3 / DDPG: the last linear
layer's output; SAC: the mean of its Gaussian). Where |u| > 3, the tanh's slope 1 - tanh(u)^2
is below 0.01: the deterministic policy gradient dQ/da (1 - tanh(u)^2) that reaches the
actor's weights is a hundredth of the critic's, or less. The greedy policy is driven on the
first ``--episodes`` episodes of a draw (default: the run's test set), and for every visited
state the table gives:

* ``saturated outputs``: the share of the act_dim outputs with |u| > 3;
* ``saturated states``: the share of states where at least one output is;
* the median |u| per output;
* with the run's ``checkpoints/last.pt`` (TD3 / DDPG): the median |dQ/da| of its online
  critic (the first of TD3's twins, the one the actor is trained through) at the greedy
  action, and the median of what passes the tanh, |dQ/da| (1 - tanh(u)^2).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omniexp.errors import USER_ERRORS
from omniexp.report.draw import add_draw_options, check_draw_options, run_draw
from omniexp.report.load import ReportError, run_folders

SATURATED = 3.0  # |u| beyond which tanh'(u) < 0.01


@dataclass(frozen=True)
class Saturation:
    """One run's figures (see the module docstring); ``None`` without a critic."""

    states: int
    saturated_outputs: float
    saturated_states: float
    median_u: list[float]
    median_dq_da: list[float] | None
    median_passed: list[float] | None


def summarize(u: np.ndarray, dq_da: np.ndarray | None) -> Saturation:
    """Figures of pre-activations u (N, act_dim) and critic gradients dQ/da (N, act_dim)."""
    deep = np.abs(u) > SATURATED
    passed = None if dq_da is None else np.abs(dq_da) * (1.0 - np.tanh(u) ** 2)
    return Saturation(
        states=len(u),
        saturated_outputs=float(deep.mean()),
        saturated_states=float(deep.any(axis=1).mean()),
        median_u=np.median(np.abs(u), axis=0).tolist(),
        median_dq_da=None if dq_da is None else np.median(np.abs(dq_da), axis=0).tolist(),
        median_passed=None if passed is None else np.median(passed, axis=0).tolist(),
    )


def run_saturation(
    run_dir: Path,
    policy_name: str,
    episodes: int,
    seed: int | None,
    safety_filter: bool | None = None,
) -> Saturation:
    """Drive the run's policy greedily and measure it (see the module docstring)."""
    import torch

    from omniexp.agents.networks import Actor, GaussianActor, actor_policy
    from omniexp.evaluate import load_actor, load_agent, select_actor

    torch.set_num_threads(1)
    cfg, env, tasks = run_draw(run_dir, episodes, seed, safety_filter)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]  # type: ignore[index]
    critic = None
    if (run_dir / "checkpoints" / "last.pt").is_file():
        agent, state = load_agent(run_dir, cfg, obs_dim, act_dim)
        actor = select_actor(agent, state, policy_name, run_dir)
        critic = None if agent.stochastic else agent.critic
    else:
        actor = load_actor(run_dir, cfg, obs_dim, act_dim, policy_name)
    policy = actor_policy(actor)
    visited = []
    for task in tasks:
        obs, _ = env.reset(options={"task": task})
        for _ in range(int(cfg.env.max_episode_steps)):
            visited.append(obs)
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            if terminated or truncated:
                break
    o = torch.as_tensor(np.array(visited, dtype=np.float32))
    with torch.no_grad():
        if isinstance(actor, GaussianActor):
            u = actor.distribution(o)[0]
        else:
            assert isinstance(actor, Actor)
            u = actor.preactivation(o)
    dq_da = None
    if critic is not None:
        from omniexp.agents.ddpg import critic_nets

        action = torch.tanh(u).requires_grad_(True)
        critic_nets(critic)[0](o, action).sum().backward()
        assert action.grad is not None
        dq_da = action.grad.numpy()
    return summarize(u.numpy(), dq_da)


def _cells(values: list[float] | None, digits: int = 2) -> str:
    return "–" if values is None else ", ".join(f"{v:.{digits}f}" for v in values)


def markdown(rows: list[tuple[Path, Saturation]]) -> str:
    lines = [
        "| run | states | saturated outputs (abs u > 3) | saturated states | median abs u "
        "| median abs dQ/da | median passed, abs dQ/da (1 - tanh^2 u) |",
        "|---|---:|---:|---:|---|---|---|",
    ]
    for run, s in rows:
        lines.append(
            f"| {run} | {s.states} | {100 * s.saturated_outputs:.1f}% | "
            f"{100 * s.saturated_states:.1f}% | {_cells(s.median_u)} | "
            f"{_cells(s.median_dq_da)} | {_cells(s.median_passed, 4)} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.saturation",
        description="How deep a policy's actions sit in its tanh along greedy episodes, and "
        "how much of its critic's gradient passes there.",
    )
    parser.add_argument("paths", nargs="+", help="run folders or folders holding them")
    add_draw_options(parser, episodes=30)
    args = parser.parse_args(argv)
    try:
        check_draw_options(args)
        run_dirs = run_folders(args.paths)
        rows = [
            (d, run_saturation(d, args.policy, args.episodes, args.seed, args.safety_filter))
            for d in run_dirs
        ]
    except (ReportError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
