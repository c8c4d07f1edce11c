"""The Hydra entry point: ``python -m omniexp.run [overrides]``.

One run writes into Hydra's run directory (``HydraConfig.get().runtime.output_dir``):
``.hydra/`` (Hydra's config and overrides, rewritten on every launch), ``resolved_config.yaml``
(the config this training ran with; kept on resume), ``layout.json`` (the obstacles), TensorBoard
events, ``checkpoints/last.pt``, ``evaluations.jsonl``, ``metrics.json`` (the final greedy
evaluation) and ``status.json`` (ok / failed, error, wall time). The task returns
``metrics[trainer.objective]`` so Hydra's Optuna sweeper can minimise it.

The training stack (torch, TensorBoard, matplotlib) is imported by :func:`train`, after
:func:`~omniexp.config.validate` has passed: a bad config is reported at Hydra's start-up cost.
"""

from __future__ import annotations

import json
import logging
import os
import random
import sys
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from omniexp.config import error_line, register_resolvers, validate
from omniexp.errors import CheckpointError, ConfigError
from omniexp.hints import missing_plugin
from omniexp.paths import code_version, config_dir
from omniexp.runfiles import (
    config_differences,
    read_json,
    read_resolved_config,
    write_resolved_config,
)
from omniexp.summary import finish_sweep, run_finished, run_started

if TYPE_CHECKING:
    from omniexp.env.omni_pose_env import OmniPoseEnv

CONFIG_DIR = config_dir()
#: Errors in what the user asked for, as opposed to bugs.
USER_ERRORS = (ConfigError, CheckpointError, OmegaConfBaseException)
log = logging.getLogger(__name__)


def seed_everything(seed: int) -> None:
    """Seed python, numpy's legacy global RNG and torch (the trainer has its own Generator)."""
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temp file + rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)


def layout_record(cfg: DictConfig, env: OmniPoseEnv) -> dict[str, Any]:
    """What ``layout.json`` holds: map, obstacles, start, target, d0 and the layout seed."""
    return {
        **env.world.to_dict(),
        "start": list(cfg.env.start),
        "target": list(cfg.env.target),
        "d0": float(cfg.env.d0),
        "layout_seed": int(cfg.env.obstacles.layout_seed),
    }


def train(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Build everything from ``cfg``, train, and write the run's files; returns metrics."""
    import torch

    from omniexp.build import make_trainer
    from omniexp.train.tblog import RunLogger

    torch.set_num_threads(int(cfg.trainer.torch_threads))
    seed = int(cfg.seed)
    seed_everything(seed)
    trainer = make_trainer(cfg, run_dir)
    env = trainer.env
    # Everything is built and checked: only now touch the run directory.
    write_json(run_dir / "layout.json", layout_record(cfg, env))
    resumed = bool(cfg.trainer.resume) and trainer.try_resume()
    if not resumed:  # a resumed run keeps the record of the config it started with
        write_resolved_config(run_dir, cfg)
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


def _status(path: Path, status: str, started: float, **extra: Any) -> None:
    write_json(path, {"status": status, "wall_time_s": time.time() - started, **extra})


def _finished_objective(cfg: DictConfig, run_dir: Path) -> float | None:
    """``trainer.skip_done``: the objective of the finished run in ``run_dir``, ``None`` if it
    has not finished. A finished run recorded with another config is refused (ConfigError)
    rather than skipped: its results would be reported under this launch's config."""
    status, metrics = read_json(run_dir / "status.json"), read_json(run_dir / "metrics.json")
    if not (status and status.get("status") == "ok" and metrics):
        return None
    stored = read_resolved_config(run_dir)
    if stored is not None:
        current = OmegaConf.to_container(cfg, resolve=True)
        assert isinstance(current, dict)
        differences = config_differences(stored, {str(k): v for k, v in current.items()})
        if differences:
            more = f" (and {len(differences) - 1} more)" if len(differences) > 1 else ""
            raise ConfigError(
                f"trainer.skip_done: {run_dir} holds a finished run of another config, "
                f"{differences[0]}{more}; launch into another hydra.sweep.dir or move that run"
            )
    log.info("%s already done, skipped (trainer.skip_done=true)", run_dir)
    return _objective(cfg, metrics)


def _user_error(exc: BaseException, run_dir: Path, multirun: bool) -> NoReturn:
    """A sweep job logs the one-line error and re-raises (the other jobs go on); a single
    run prints it and exits 2."""
    message = error_line(exc)
    if multirun:
        log.error("%s: %s", run_dir, message)
        raise exc
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def task(cfg: DictConfig) -> float:
    """Hydra task: validate, train, write status.json; returns ``metrics[trainer.objective]``.

    A single run with a user error (bad value, bad checkpoint) prints one line and exits 2
    without writing results. A sweep job records any failure in its status.json and raises, so
    the launcher finishes the other jobs and Hydra reports the failure at the end.
    """
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    multirun = HydraConfig.get().mode == RunMode.MULTIRUN
    status_path = run_dir / "status.json"
    if bool(cfg.trainer.skip_done):
        try:
            done = _finished_objective(cfg, run_dir)
        except ConfigError as exc:  # the finished run's files stay as they are
            _user_error(exc, run_dir, multirun)
        if done is not None:
            return done
    started = time.time()
    try:
        validate(cfg)
        run_started(run_dir)
        metrics = train(cfg, run_dir)
        value = _objective(cfg, metrics)
    except USER_ERRORS as exc:
        if multirun:
            _status(status_path, "failed", started, error=error_line(exc))
        _user_error(exc, run_dir, multirun)
    except BaseException as exc:
        message = f"{type(exc).__name__}: {exc}".splitlines()[0]
        _status(status_path, "failed", started, error=message, traceback=traceback.format_exc())
        if multirun or not isinstance(exc, Exception):
            log.error("%s: %s", run_dir, message)
            raise
        print(f"error: {message} (traceback in {status_path})", file=sys.stderr)
        sys.exit(1)
    _status(status_path, "ok", started, error=None, objective=value)
    run_finished(run_dir, metrics)
    return value


def main() -> None:
    """``python -m omniexp.run [overrides]``: Hydra's command line. A user error (unknown key
    or option, wrong type, value out of range) prints one ``error: key: ...`` line and exits 2;
    a failed sweep job exits 1 (2 if it was a user error) after the other jobs finished.
    Set HYDRA_FULL_ERROR=1 for Hydra's full traceback instead."""
    full_error = os.environ.get("HYDRA_FULL_ERROR") == "1"
    os.environ["HYDRA_FULL_ERROR"] = "1"  # let errors reach this handler, not Hydra's report
    try:
        task()
    except (*USER_ERRORS, HydraException) as exc:
        if full_error:
            raise
        print(f"error: {missing_plugin(exc) or error_line(exc)}", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:
        if full_error:
            raise
        print(f"error: {type(exc).__name__}: {exc}".splitlines()[0], file=sys.stderr)
        sys.exit(1)
    finally:
        finish_sweep()  # a sweep with a failed job ends without Hydra's on_multirun_end


register_resolvers()

if __name__ == "__main__":
    main()
