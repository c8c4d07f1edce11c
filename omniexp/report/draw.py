"""A run's env and the episodes of a draw, as the diagnostics (``report.stalls``,
``report.saturation``) drive its policy on them."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from omniexp.build import make_env
from omniexp.env.omni_pose_env import OmniPoseEnv
from omniexp.env.tasks import Task, episode_set
from omniexp.report.load import ReportError


def run_draw(
    run_dir: Path, episodes: int | None, seed: int | None
) -> tuple[DictConfig, OmniPoseEnv, list[Task]]:
    """The run's config, its evaluation env and ``episodes`` test episodes drawn from
    ``seed`` (defaults: the run's own ``trainer.test_episodes`` and ``trainer.test_seed``)."""
    if not (run_dir / "resolved_config.yaml").is_file():
        raise ReportError(f"{run_dir}: no resolved_config.yaml")
    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    assert isinstance(cfg, DictConfig)
    env = make_env(cfg, evaluation=True)
    t = cfg.trainer
    tasks = episode_set(
        env.task_distribution,
        env.configured_task,
        int(t.get("test_seed", 2)) if seed is None else seed,
        int(t.get("test_episodes", 100)) if episodes is None else episodes,
        "test",
    )
    return cfg, env, tasks
