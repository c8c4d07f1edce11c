"""The test protocol from outside a run.

``python -m omniexp.evaluate RUN_DIR... [--policy best|last] [--episodes N] [--layouts A:B]
[--seed S] [--controller reference] [--out PATH]``

Rebuilds each run's env from its ``resolved_config.yaml`` and drives a policy greedily (no
noise) on a set of test episodes (omniexp/env/tasks.py):

- by default the run's own test set: its task distribution, ``trainer.test_episodes``
  episodes drawn with ``trainer.test_seed``, so the run's ``metrics.json`` ``test_*`` figures
  are reproduced;
- ``--layouts A:B``: ``--episodes`` episodes spread evenly over the random-layout
  generator's layouts ``A`` .. ``B-1``, with random free starts and targets drawn from
  ``--seed``.

``--policy`` is the run's shipped policy by default (``best`` for a
``trainer.final_policy=best`` run, else ``last``). ``--controller reference`` drives the
classical reference controller (omniexp/controllers/reference.py, the floor) on exactly the same
episodes instead, ending on collision, leaving the map or the pose within 0.005 m and 0.5 deg.

Per run it writes ``evaluation.json`` (``evaluation_reference.json`` for the controller, so
the two never overwrite each other; or ``--out``, a file for one run or a folder for several):
``summary`` (the keys of the ``test_*`` figures without the prefix) and ``episodes`` (one row
each). It prints a table row per run and a last line with the mean over runs (runs, e.g.
seeds, are the unit of statistics).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from omniexp.build import ConfigError, make_env
from omniexp.config import register_resolvers
from omniexp.env.rollout import Policy
from omniexp.env.tasks import TaskError, episode_set
from omniexp.errors import CheckpointError
from omniexp.runfiles import config_file
from omniexp.train.protocol import Tolerance, run_set

POLICIES = ("best", "last")
COLUMNS = (
    "within_goal_rate",
    "success_rate",
    "collision_rate",
    "out_of_map_rate",
    "position_error_median",
    "orientation_error_deg_median",
    "episodes",
)


def load_policy(run_dir: Path, cfg: DictConfig, obs_dim: int, act_dim: int, which: str) -> Policy:
    """The run's actor as obs (obs_dim,) -> action (act_dim,) in [-1, 1]; ``best`` needs a
    ``trainer.final_policy=best`` checkpoint."""
    from omniexp.agents.networks import actor_policy
    from omniexp.build import make_agent
    from omniexp.train.checkpoint import load_checkpoint

    state = load_checkpoint(run_dir / "checkpoints" / "last.pt")
    agent = make_agent(cfg, obs_dim, act_dim)
    agent.load_state_dict(state["agent"])
    actor = agent.actor
    if which == "best":
        best = state.get("best")
        if not best:
            raise CheckpointError(
                f"checkpoint {run_dir / 'checkpoints' / 'last.pt'}: no best policy "
                "(the run used trainer.final_policy=last; pass --policy last)"
            )
        actor.load_state_dict(best["actor"])
    return actor_policy(actor)


def _layouts(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    low, sep, high = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return int(low), int(high)
    except ValueError:
        raise ConfigError(f"--layouts: need A:B (layout seeds A .. B-1), got {text!r}") from None


def evaluate_run(
    run_dir: Path,
    policy_name: str | None,
    episodes: int | None,
    layouts: tuple[int, int] | None,
    seed: int | None,
    controller: str | None,
) -> dict[str, Any]:
    """One run's evaluation record: what was evaluated on which episodes, the summary and
    the episodes."""
    cfg = OmegaConf.load(config_file(run_dir))
    assert isinstance(cfg, DictConfig)
    t = cfg.trainer
    env = make_env(cfg, evaluation=True)
    count = int(t.get("test_episodes", 100)) if episodes is None else episodes
    draw_seed = int(t.get("test_seed", 2)) if seed is None else seed
    tasks = episode_set(
        env.task_distribution, env.configured_task, draw_seed, count, "test", layouts
    )
    tol = Tolerance(
        float(t.get("goal_position_tol", 0.02)), float(t.get("goal_orientation_tol_deg", 1.0))
    )
    if controller == "reference":
        from omniexp.controllers.reference import ReferenceController, reference_terminations
        from omniexp.env.actions import WheelSpeeds

        env.action_def = WheelSpeeds()  # it commands wheel speeds, whatever the preset
        env.action_space = env.action_def.space(env.kinematics)
        env.terminations = reference_terminations()
        policy: Any = ReferenceController(env)
        which = "reference"
    else:
        import torch

        torch.set_num_threads(1)
        which = policy_name or str(t.get("final_policy", "last"))
        obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
        assert obs_shape is not None and act_shape is not None
        policy = load_policy(run_dir, cfg, obs_shape[0], act_shape[0], which)
    summary, rows = run_set(env, policy, tasks, tol)
    return {
        "run_dir": str(run_dir),
        "policy": which,
        "seed": draw_seed,
        "layouts": list(layouts) if layouts else None,
        "task": OmegaConf.to_container(cfg.env.task) if "task" in cfg.env else None,
        "tolerance": {"position": tol.position, "orientation_deg": tol.orientation_deg},
        "summary": summary,
        "episodes": rows,
    }


def _out_path(run_dir: Path, out: Path | None, several: bool, controller: str | None) -> Path:
    name = "evaluation_reference.json" if controller == "reference" else "evaluation.json"
    if out is None:
        return run_dir / name
    if several or out.is_dir():
        out.mkdir(parents=True, exist_ok=True)
        return out / f"{run_dir.name}_{name}" if several else out / name
    return out


def _cell(value: float) -> str:
    return f"{value:.4g}" if math.isfinite(value) else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("run_dirs", type=Path, nargs="+")
    parser.add_argument("--policy", help="best | last (default: the run's shipped policy)")
    parser.add_argument("--episodes", type=int, help="episodes (default: the run's test set)")
    parser.add_argument("--layouts", help="A:B: random layouts A .. B-1, spread evenly")
    parser.add_argument("--seed", type=int, help="seed of the episodes (default: test_seed)")
    parser.add_argument("--controller", help="reference: the classical controller instead")
    parser.add_argument("--out", type=Path, help="output file (one run) or folder")
    args = parser.parse_args(argv)
    try:
        if args.policy is not None and args.policy not in POLICIES:
            raise ConfigError(f"--policy: must be one of best, last, got {args.policy!r}")
        if args.controller not in (None, "reference"):
            raise ConfigError(f"--controller: must be reference, got {args.controller!r}")
        if args.episodes is not None and args.episodes < 1:
            raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
        if args.seed is not None and args.seed < 0:
            raise ConfigError(f"--seed: must be >= 0, got {args.seed}")
        layouts = _layouts(args.layouts)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    register_resolvers()
    summaries = []
    print("| run | policy | " + " | ".join(COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 2) + "|")
    several = len(args.run_dirs) > 1
    for run_dir in args.run_dirs:
        try:
            record = evaluate_run(
                run_dir, args.policy, args.episodes, layouts, args.seed, args.controller
            )
            path = _out_path(run_dir, args.out, several, args.controller)
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_text(json.dumps(record, indent=1) + "\n")
            tmp.replace(path)
        except (ConfigError, CheckpointError, TaskError, OSError, ValueError) as exc:
            print(f"error: {run_dir}: {str(exc).splitlines()[0]}", file=sys.stderr)
            return 2
        summary = record["summary"]
        summaries.append(summary)
        cells = " | ".join(_cell(float(summary[c])) for c in COLUMNS)
        print(f"| {run_dir} | {record['policy']} | {cells} |")
    mean = {c: sum(float(s[c]) for s in summaries) / len(summaries) for c in COLUMNS}
    cells = " | ".join(_cell(mean[c]) for c in COLUMNS)
    print(f"| mean over {len(summaries)} runs | | {cells} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
