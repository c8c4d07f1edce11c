"""Reading a run folder's files: its JSON records, its own record of its config, and the
check that a finished run matches a new launch of the same job.

Hydra rewrites ``.hydra/config.yaml`` every time a job is launched into a folder, including a
job that ``trainer.skip_done`` then skips, so that file describes the latest launch, not
necessarily the training whose results sit beside it. ``resolved_config.yaml`` is written by
the training itself when it starts (after validation), is kept when it resumes, and is read by
the tools that rebuild a run (robustness, inspect_run, the report).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from omniexp.atomic import write_atomic

if TYPE_CHECKING:
    from omniexp.env.omni_pose_env import OmniPoseEnv
    from omniexp.train.trainer import Trainer

RESOLVED_CONFIG = "resolved_config.yaml"
HYDRA_CONFIG = Path(".hydra") / "config.yaml"
#: Keys that change how a run is launched or shown, never what it computes.
RUNTIME_KEYS = frozenset(
    {
        "trainer.skip_done",
        "trainer.resume",
        "trainer.overwrite",
        "trainer.progress",
        "trainer.torch_threads",
    }
)


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object file (status.json, metrics.json, layout.json) as a dict; ``None`` if it is
    missing, unreadable or not an object."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def config_file(run_dir: Path) -> Path:
    """The run's ``resolved_config.yaml``; Hydra's ``.hydra/config.yaml`` for runs older than
    that record."""
    own = run_dir / RESOLVED_CONFIG
    return own if own.is_file() else run_dir / HYDRA_CONFIG


def write_resolved_config(run_dir: Path, cfg: DictConfig) -> None:
    """Write ``cfg`` with every interpolation resolved to ``run_dir/resolved_config.yaml``
    (atomically)."""
    write_atomic(run_dir / RESOLVED_CONFIG, OmegaConf.to_yaml(cfg, resolve=True))


def read_resolved_config(run_dir: Path) -> dict[str, Any] | None:
    """The run's ``resolved_config.yaml`` as a nested dict; ``None`` if absent or unreadable."""
    try:
        data = OmegaConf.to_container(OmegaConf.load(run_dir / RESOLVED_CONFIG))
    except Exception:  # missing, unreadable or not YAML: no record
        return None
    return {str(k): v for k, v in data.items()} if isinstance(data, dict) else None


#: Keys added after runs were recorded without them, with the value those runs had (the
#: value that leaves training as it was).
ADDED_KEYS: dict[str, Any] = {
    "action.power": 1.0,
    "agent.her.goals": 0,
    "agent.her.strategy": "future",
    "agent.caps_temporal": 0.0,
    "agent.caps_spatial": 0.0,
    "agent.caps_sigma": 0.05,
    "agent.n_step": 1,
    "trainer.overwrite": False,
    "env.task.start": "fixed",
    "env.task.target": "fixed",
    "env.task.layout": "fixed",
    "env.task.min_target_distance": 1.0,
    "env.task.pose_margin": 0.2,
    "env.task.obstacle_curriculum_episodes": 0,
    "env.num_envs": 1,
    "trainer.candidate_actors": ("online",),
    "network.critic_layer_norm": False,
    "state.sense_walls": False,
    "state.path_direction": False,
    "state.path_resolution": 0.1,
    "agent.her.line_of_sight": False,
    "reward.terms.progress.distance": "euclidean",
    "reward.terms.progress.resolution": 0.1,
    "reward.terms.progress.crash_progress": True,
    "reward.terms.progress.clearance": 0.0,
    "env.task.distance_curriculum_episodes": 0,
    "env.task.curriculum_start_distance": 2.0,
    "env.task.tight_fraction": 0.0,
    "env.task.tight_margin": 0.25,
    "agent.preactivation_penalty": 0.0,
    "agent.search_samples": 0,
    "agent.search_states": 64,
    "agent.search_margin": 1.0,
    "agent.search_weight": 5.0,
    "state.sense_ahead": False,
    "env.safety_filter.enabled": False,
    "env.safety_filter.margin": 0.02,
    "env.safety_filter.rate": 0.3,
}


def flatten_config(node: Any, prefix: str = "") -> dict[str, Any]:
    """A nested config dict as ``{"a.b.c": value}``, lists as tuples (hashable, comparable)."""
    if isinstance(node, dict):
        out: dict[str, Any] = {}
        for key, value in node.items():
            out.update(flatten_config(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: tuple(node) if isinstance(node, list) else node}


#: Labels that older runs' configs carry and the code no longer reads (the ablation steps'
#: ``change:`` strings, now computed by the report): never a difference.
RETIRED_KEYS = frozenset({"ablation.change"})


def config_differences(stored: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """``key: stored -> current`` for every leaf that differs, :data:`RUNTIME_KEYS` and
    :data:`RETIRED_KEYS` aside; sorted by key."""
    a, b = flatten_config(stored), flatten_config(current)
    ignored = RUNTIME_KEYS | RETIRED_KEYS
    for key, default in ADDED_KEYS.items():  # a run recorded before the key existed
        a.setdefault(key, default)
        b.setdefault(key, default)
    return [
        f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}"
        for key in sorted(a.keys() | b.keys())
        if key not in ignored and a.get(key, "<absent>") != b.get(key, "<absent>")
    ]


def seed_everything(seed: int) -> None:
    """Seed python, numpy's legacy global RNG and torch (the trainer has its own Generator)."""
    import random

    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def layout_record(cfg: DictConfig, env: OmniPoseEnv) -> dict[str, Any]:
    """What ``layout.json`` holds: map, obstacles, start, target, d0 and the layout seed."""
    return {
        **env.world.to_dict(),
        "start": list(cfg.env.start),
        "target": list(cfg.env.target),
        "d0": float(cfg.env.d0),
        "layout_seed": int(cfg.env.obstacles.layout_seed),
    }


# -- a run's wrap-up: the records every kind of run writes the same way ---------------------


def write_status(run_dir: Path, status: str, started: float, **extra: Any) -> None:
    """``status.json``: ``status`` (ok / failed / interrupted), the wall time since
    ``started`` (``time.time()``) [s] and ``extra`` (error, traceback, objective)."""
    from omniexp.atomic import write_json

    write_json(
        run_dir / "status.json", {"status": status, "wall_time_s": time.time() - started, **extra}
    )


def add_run_metrics(
    metrics: dict[str, Any], trainer: Trainer, seed: int, resumed: bool, version: str
) -> dict[str, float]:
    """Add what ``metrics.json`` says of the run itself (wall time [s], steps/s, env steps,
    episodes, seed, resumed, code version) to the final evaluation's ``metrics`` in place;
    returns its numeric entries (for HParams)."""
    metrics.update(
        wall_time_s=trainer.wall_time,
        steps_per_second=trainer.step / max(trainer.wall_time, 1e-9),
        env_steps=trainer.step,
        episodes=trainer.episode,
        seed=int(seed),
        resumed=bool(resumed),
        code_version=version,
    )
    return {k: float(v) for k, v in metrics.items() if isinstance(v, bool | int | float)}


def write_results(run_dir: Path, trainer: Trainer, metrics: dict[str, Any]) -> None:
    """``evaluations.jsonl`` (and ``test_episodes.jsonl``), ``final_path.npy`` and
    ``metrics.json``, each atomically."""
    from omniexp.atomic import write_json, write_npy

    trainer.write_evaluations(run_dir / "evaluations.jsonl")
    write_npy(run_dir / "final_path.npy", trainer.last_path)
    write_json(run_dir / "metrics.json", metrics)
