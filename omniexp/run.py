"""The Hydra entry point: ``python -m omniexp.run [overrides]``.

One run writes into Hydra's run directory (``HydraConfig.get().runtime.output_dir``):
``.hydra/`` (Hydra's config and overrides, rewritten on every launch), ``resolved_config.yaml``
(the config this training ran with; kept on resume), ``layout.json`` (the obstacles), TensorBoard
events, ``checkpoints/last.pt``, ``evaluations.jsonl``, ``metrics.json`` (the final greedy
evaluation) and ``status.json`` (ok / failed / interrupted, error, wall time), each atomically
(:mod:`omniexp.atomic`). What a launch may do with a folder that already holds a run, and the
folder's lock, are :mod:`omniexp.rundir`'s. The task returns ``metrics[trainer.objective]``
so Hydra's Optuna sweeper can minimise it.

The training stack (torch, TensorBoard, matplotlib) is imported by :func:`train`, after
:func:`~omniexp.config.validate` has passed: a bad config is reported at Hydra's start-up cost.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import time
import traceback
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from omniexp.atomic import write_json as write_json
from omniexp.config import error_line, register_resolvers, validate
from omniexp.errors import (
    USER_ERRORS,
    ConfigError,
    DiskFullError,
    RunDirError,
    TrainingInterrupted,
)
from omniexp.hints import missing_plugin
from omniexp.paths import code_version, config_dir
from omniexp.rundir import (
    CHECKPOINT,
    RunLock,
    check_argv,
    check_launch,
    dir_key,
    finished,
    record_extension,
    unwritable_line,
)
from omniexp.runfiles import (
    add_run_metrics,
    config_differences,
    layout_record,
    read_json,
    read_resolved_config,
    seed_everything,
    write_resolved_config,
    write_results,
    write_status,
)
from omniexp.summary import finish_sweep, run_finished, run_started

if TYPE_CHECKING:
    pass

CONFIG_DIR = config_dir()
log = logging.getLogger(__name__)


def train(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Build everything from ``cfg``, train, and write the run's files; returns metrics."""
    import torch

    from omniexp.build import make_trainer
    from omniexp.stop import stop_on_signals
    from omniexp.train.tblog import RunLogger

    torch.set_num_threads(int(cfg.trainer.torch_threads))
    version = code_version()  # the code that starts the run, not whatever is checked out at its end
    seed = int(cfg.seed)
    seed_everything(seed)
    trainer = make_trainer(cfg, run_dir)
    env = trainer.robot_env()  # robot 0 of N: its map for layout.json
    resumed = bool(cfg.trainer.resume) and trainer.try_resume()
    # Everything is built, checked and loaded: only now touch the run directory.
    write_json(run_dir / "layout.json", layout_record(cfg, env))
    if resumed:  # a resumed run keeps the record of the config it started with
        record_extension(cfg, run_dir, trainer.step)
    else:
        write_resolved_config(run_dir, cfg)
    logger = RunLogger(run_dir / "tb", purge_step=trainer.purge_step)
    try:
        with stop_on_signals(trainer):
            metrics = trainer.train(logger)
        numeric = add_run_metrics(metrics, trainer, seed, resumed, version)
        trainer.finish(logger, OmegaConf.to_container(cfg, resolve=True), numeric)  # type: ignore[arg-type]
    finally:
        logger.close()
    write_results(run_dir, trainer, metrics)
    return metrics


def _objective(cfg: DictConfig, metrics: dict[str, Any]) -> float:
    key = str(cfg.trainer.objective)
    if key not in metrics:
        raise ConfigError(f"trainer.objective: {key!r} is not a metrics.json key")
    return float(metrics[key])


def _status(path: Path, status: str, started: float, **extra: Any) -> None:
    write_status(path.parent, status, started, **extra)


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


def _interrupted(
    signum: int, what: str, run_dir: Path, status_path: Path, started: float
) -> NoReturn:
    """Status ``interrupted``, one line saying where the run stopped and how to resume it,
    exit 128 + signal (130 Ctrl-C, 143 SIGTERM)."""
    from omniexp.stop import exit_code, resume_command

    if (run_dir / CHECKPOINT).is_file():
        overrides = [str(o) for o in HydraConfig.get().overrides.task]
        line = f"{what}; resume with: {resume_command(overrides, run_dir)}"
    else:
        line = f"{what}; no checkpoint yet, nothing to resume"
    _status(status_path, "interrupted", started, error=line)
    print(line, file=sys.stderr)
    sys.exit(exit_code(signum))


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def task(cfg: DictConfig) -> float:
    """Hydra task: lock the run folder, validate, check what the folder holds, train, write
    status.json; returns ``metrics[trainer.objective]``.

    A single run with a user error (bad value, bad checkpoint, a folder that holds another
    run or is in use) prints one line and exits 2 without writing results. A sweep job records
    any failure in its status.json (never over a finished run's, never in a folder it was
    refused) and raises, so the launcher finishes the other jobs and Hydra reports the failure
    at the end. Ctrl-C or SIGTERM checkpoints and exits 130 / 143 (see :mod:`omniexp.stop`).
    """
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        if not str(hydra_cfg.sweep.dir if multirun else hydra_cfg.run.dir).strip():
            check_argv([f"{dir_key(multirun)}="])
        lock = RunLock(run_dir).acquire(dir_key(multirun))
    except RunDirError as exc:
        _user_error(exc, run_dir, multirun)
    with lock:
        return _run(cfg, run_dir, multirun)


def _run(cfg: DictConfig, run_dir: Path, multirun: bool) -> float:
    """:func:`task`'s work, with the run folder locked."""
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
        check_launch(cfg, run_dir, multirun)
        run_started(run_dir)
        metrics = train(cfg, run_dir)
        value = _objective(cfg, metrics)
    except RunDirError as exc:  # refused: the folder stays exactly as it was
        _user_error(exc, run_dir, multirun)
    except USER_ERRORS as exc:
        if multirun and not finished(run_dir):
            _status(status_path, "failed", started, error=error_line(exc))
        _user_error(exc, run_dir, multirun)
    except TrainingInterrupted as exc:
        what = f"interrupted at step {exc.step}; checkpoint at {exc.checkpoint}"
        _interrupted(exc.signum, what, run_dir, status_path, started)
    except KeyboardInterrupt:
        ckpt = run_dir / CHECKPOINT
        what = f"interrupted; last checkpoint at {ckpt}" if ckpt.is_file() else "interrupted"
        _interrupted(signal.SIGINT, what, run_dir, status_path, started)
    except DiskFullError as exc:
        with contextlib.suppress(OSError):  # the disk is still full: status.json stays as was
            _status(status_path, "failed", started, error=str(exc))
        if multirun:
            log.error("%s: %s", run_dir, exc)
            raise
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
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
        check_argv(sys.argv[1:])
        task()
    except (*USER_ERRORS, HydraException) as exc:
        if full_error:
            raise
        print(f"error: {missing_plugin(exc) or error_line(exc)}", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:
        if full_error:
            raise
        # e.g. Hydra's "Unable to configure handler 'file'", or a plugin that is not installed
        known = unwritable_line(exc) or missing_plugin(exc)
        if known:
            print(f"error: {known}", file=sys.stderr)
            sys.exit(2)
        print(f"error: {unexpected_line(exc)}", file=sys.stderr)
        sys.exit(1)
    finally:
        finish_sweep()  # a sweep with a failed job ends without Hydra's on_multirun_end


def unexpected_line(exc: BaseException) -> str:
    """One line for an error that is no user error: the exception, its message (or that it
    has none), where it was raised and how to see the whole traceback."""
    message = (str(exc).strip().splitlines() or ["(no message)"])[0]
    frames = traceback.extract_tb(exc.__traceback__)
    where = (
        f" at {Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name}"
        if frames
        else ""
    )
    return f"{type(exc).__name__}: {message}{where} (set HYDRA_FULL_ERROR=1 for the full traceback)"


register_resolvers()
# conf/hydra/launcher/ray.yaml has the name of hydra-ray-launcher's schema, which Hydra merges
# it with (as intended: the file sets every key itself) and warns about at every composition
warnings.filterwarnings(
    "ignore", r"\s*'hydra/launcher/ray' is validated against ConfigStore schema", UserWarning
)

if __name__ == "__main__":
    main()
