"""A run's env and the episodes of a draw, as the diagnostics (``report.stalls``,
``report.saturation``, ``report.foresight``, ``report.unsafe``) drive its policy on them, and
their shared command-line options."""

from __future__ import annotations

import argparse
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from omniexp.build import make_env
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.safety import SafetyFilter, add_filter_arguments
from omniexp.env.tasks import Task, episode_set
from omniexp.report.load import ReportError


def run_draw(
    run_dir: Path, episodes: int | None, seed: int | None, safety_filter: bool | None = None
) -> tuple[DictConfig, OmniPoseEnv, list[Task]]:
    """The run's config, its evaluation env and ``episodes`` test episodes drawn from
    ``seed`` (defaults: the run's own ``trainer.test_episodes`` and ``trainer.test_seed``).
    ``safety_filter``: True puts the default :class:`SafetyFilter` into the env, False takes
    the run's out, None keeps the config's (``env.safety_filter``), as ``omniexp.evaluate``."""
    if not (run_dir / "resolved_config.yaml").is_file():
        raise ReportError(f"{run_dir}: no resolved_config.yaml")
    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    assert isinstance(cfg, DictConfig)
    env = make_env(cfg, evaluation=True)
    if safety_filter is not None:
        env.safety_filter = SafetyFilter() if safety_filter else None
    t = cfg.trainer
    tasks = episode_set(
        env.task_distribution,
        env.configured_task,
        int(t.get("test_seed", 2)) if seed is None else seed,
        int(t.get("test_episodes", 100)) if episodes is None else episodes,
        "test",
    )
    return cfg, env, tasks


def add_draw_options(
    parser: argparse.ArgumentParser, episodes: int | None = None, several: bool = False
) -> None:
    """``--policy`` (default ``last_target``), ``--episodes`` (default ``episodes``, None: the
    test set's) and ``--seed``: the draw (default the test set's); ``several``: one or more
    draws, ``args.seed`` a list (``[None]`` by default). ``--safety-filter`` /
    ``--no-safety-filter``: ``args.safety_filter`` True / False (None: the run's own)."""
    parser.add_argument("--policy", default="last_target", help="last | last_target | best")
    default = "the test set's" if episodes is None else str(episodes)
    parser.add_argument("--episodes", type=int, default=episodes, help=f"per draw ({default})")
    if several:
        parser.add_argument(
            "--seed", type=int, nargs="+", default=[None], help="draw seeds (the test set's)"
        )
    else:
        parser.add_argument("--seed", type=int, default=None, help="draw seed (the test set's)")
    add_filter_arguments(parser)


def check_draw_options(args: argparse.Namespace) -> None:
    """ReportError unless ``--episodes`` is unset or >= 1 and every ``--seed`` unset or >= 0."""
    if args.episodes is not None and args.episodes < 1:
        raise ReportError(f"--episodes: must be >= 1, got {args.episodes}")
    seeds = args.seed if isinstance(args.seed, list) else [args.seed]
    for seed in seeds:
        if seed is not None and seed < 0:
            raise ReportError(f"--seed: must be >= 0, got {seed}")
