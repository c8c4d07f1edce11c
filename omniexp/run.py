"""The Hydra entry point: ``python -m omniexp.run [overrides]``.

One run writes into Hydra's run directory (``HydraConfig.get().runtime.output_dir``):
``.hydra/`` (resolved config and overrides), ``layout.json`` (the obstacles), TensorBoard
events, ``checkpoints/last.pt``, ``evaluations.jsonl``, ``metrics.json`` (the final greedy
evaluation) and ``status.json`` (ok / failed, error, wall time). The task returns
``metrics[trainer.objective]`` so Hydra's Optuna sweeper can minimise it.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from omniexp.build import (
    ConfigError,
    make_agent,
    make_buffer,
    make_env,
    make_noise_from_cfg,
    make_settings,
)
from omniexp.config import register_resolvers, validate
from omniexp.train.checkpoint import CheckpointError
from omniexp.train.tblog import RunLogger
from omniexp.train.trainer import Trainer

CONFIG_DIR = str(Path(__file__).resolve().parent.parent / "conf")


def code_version() -> str:
    """``git describe`` of the checkout this package runs from (``+dirty`` if modified),
    else the package version."""
    from omniexp import __version__

    root = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty=+dirty", "--abbrev=12"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        return f"{__version__}+git.{rev}" if rev else __version__
    except (OSError, subprocess.SubprocessError):
        return __version__


def seed_everything(seed: int) -> None:
    """Seed python, numpy's legacy global RNG and torch (the trainer has its own Generator)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temp file + rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def train(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Build everything from ``cfg``, train, and write the run's files; returns metrics."""
    torch.set_num_threads(int(cfg.trainer.torch_threads))
    seed = int(cfg.seed)
    seed_everything(seed)
    env = make_env(cfg)
    eval_env = make_env(cfg)
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    agent = make_agent(cfg, obs_dim, act_dim)
    trainer = Trainer(
        env=env,
        eval_env=eval_env,
        agent=agent,
        buffer=make_buffer(cfg, obs_dim, act_dim),
        noise=make_noise_from_cfg(cfg, act_dim),
        settings=make_settings(cfg),
        run_dir=run_dir,
        seed=seed,
    )
    # Everything is built and checked: only now touch the run directory.
    layout = {
        **env.world.to_dict(),
        "start": list(cfg.env.start),
        "target": list(cfg.env.target),
        "d0": float(cfg.env.d0),
        "layout_seed": int(cfg.env.obstacles.layout_seed),
    }
    write_json(run_dir / "layout.json", layout)
    resumed = bool(cfg.trainer.resume) and trainer.try_resume()
    logger = RunLogger(run_dir / "tb", purge_step=trainer.purge_step)
    try:
        metrics = trainer.train(logger)
        total_wall = trainer.wall_time
        metrics.update(
            wall_time_s=total_wall,
            steps_per_second=trainer.step / max(total_wall, 1e-9),
            env_steps=trainer.step,
            episodes=trainer.episode,
            seed=seed,
            resumed=resumed,
            code_version=code_version(),
        )
        numeric = {k: float(v) for k, v in metrics.items() if isinstance(v, bool | int | float)}
        trainer.finish(logger, OmegaConf.to_container(cfg, resolve=True), numeric)  # type: ignore[arg-type]
    finally:
        logger.close()
    trainer.write_evaluations(run_dir / "evaluations.jsonl")
    np.save(run_dir / "final_path.npy", trainer.last_path)
    write_json(run_dir / "metrics.json", metrics)
    return metrics


def _objective(cfg: DictConfig, metrics: dict[str, Any]) -> float:
    key = str(cfg.trainer.objective)
    if key not in metrics:
        raise ConfigError(f"trainer.objective: {key!r} is not a metrics.json key")
    return float(metrics[key])


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def main(cfg: DictConfig) -> float:
    """Task function: validate, train, record status; returns the objective."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    multirun = HydraConfig.get().mode.name == "MULTIRUN"
    status_path = run_dir / "status.json"
    if bool(cfg.trainer.get("skip_done", False)):
        status, metrics = _read_json(status_path), _read_json(run_dir / "metrics.json")
        if status and status.get("status") == "ok" and metrics:
            print(f"omniexp: {run_dir} already done, skipped (trainer.skip_done=true)")
            return _objective(cfg, metrics)
    started = time.time()
    try:
        validate(cfg)
        metrics = train(cfg, run_dir)
        value = _objective(cfg, metrics)
    except (ConfigError, CheckpointError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"error: {message}", file=sys.stderr)
        if multirun:  # the sweep goes on; the report lists this job as failed
            write_json(
                status_path,
                {"status": "failed", "error": message, "wall_time_s": time.time() - started},
            )
            raise
        sys.exit(2)
    except BaseException as exc:
        message = f"{type(exc).__name__}: {exc}".splitlines()[0]
        write_json(
            status_path,
            {
                "status": "failed",
                "error": message,
                "wall_time_s": time.time() - started,
                "traceback": traceback.format_exc(),
            },
        )
        print(f"error: {message}", file=sys.stderr)
        if multirun or not isinstance(exc, Exception):
            raise
        sys.exit(1)
    write_json(
        status_path,
        {"status": "ok", "error": None, "wall_time_s": time.time() - started, "objective": value},
    )
    return value


register_resolvers()

if __name__ == "__main__":
    main()
