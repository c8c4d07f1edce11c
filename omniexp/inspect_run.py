"""Look inside a trained run: the greedy episode step by step, with Q values and rewards.

``python -m omniexp.inspect_run <run dir> [--steps N] [--every K]`` rebuilds the run's env and
agent from its ``resolved_config.yaml``, loads ``checkpoints/last.pt`` and prints, every K steps
of the greedy episode, the observation, the action, the critic's Q(s, a), the reward and its
per-term split. A critic that answers the same Q for every state and action (a collapsed
critic) shows at a glance.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from omniexp.agents.ddpg import TD3
from omniexp.build import ConfigError, make_agent, make_env
from omniexp.config import register_resolvers
from omniexp.runfiles import config_file
from omniexp.train.checkpoint import CheckpointError, load_checkpoint


def q_action_spread(agent: TD3, obs: np.ndarray, act_dim: int, n: int = 256) -> float:
    """max - min of Q(obs, a) over ``n`` uniform actions: 0 means the critic ignores the action
    (and the actor gets no gradient)."""
    actions = torch.as_tensor(
        np.random.default_rng(0).uniform(-1, 1, (n, act_dim)), dtype=torch.float32
    )
    with torch.no_grad():
        q = agent.critic(torch.as_tensor(obs)[None].repeat(n, 1), actions)[:, 0]
    return float(q.max() - q.min())


def inspect_run(run_dir: Path, steps: int, every: int) -> list[dict[str, object]]:
    """Rows (step, obs, action, q, reward, terms) of the greedy episode, every ``every`` steps;
    the first row also holds ``q_action_spread`` at the start state."""
    cfg = OmegaConf.load(config_file(run_dir))
    env = make_env(cfg, evaluation=True)  # type: ignore[arg-type]
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    assert obs_shape is not None and act_shape is not None
    act_dim = act_shape[0]
    agent = make_agent(cfg, obs_shape[0], act_dim)  # type: ignore[arg-type]
    agent.load_state_dict(load_checkpoint(run_dir / "checkpoints" / "last.pt")["agent"])
    obs, _ = env.reset()
    rows: list[dict[str, object]] = [
        {"q_action_spread_at_start": round(q_action_spread(agent, obs, act_dim), 4)}
    ]
    for step in range(steps):
        action = agent.act(obs)
        with torch.no_grad():
            q = float(agent.critic(torch.as_tensor(obs)[None], torch.as_tensor(action)[None])[0, 0])
        next_obs, reward, terminated, truncated, info = env.step(action)
        if step % every == 0 or terminated or truncated:
            rows.append(
                {
                    "step": step,
                    "obs": [round(float(v), 3) for v in obs],
                    "action": [round(float(v), 3) for v in action],
                    "q": round(q, 3),
                    "reward": round(reward, 3),
                    "terms": {k: round(v, 3) for k, v in info["reward_terms"].items()},
                    "distance": round(info["distance"], 4),
                    "end": info["termination"] or None,
                }
            )
        obs = next_obs
        if terminated or truncated:
            break
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m omniexp.inspect_run", description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--steps", type=int, default=500, help="most steps to roll out")
    parser.add_argument("--every", type=int, default=10, help="print every K-th step")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.every < 1:
        print("error: --steps and --every must be >= 1", file=sys.stderr)
        return 2
    register_resolvers()
    try:
        rows = inspect_run(args.run_dir, args.steps, args.every)
    except (ConfigError, CheckpointError, OSError, ValueError) as exc:
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    for row in rows:
        print(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
