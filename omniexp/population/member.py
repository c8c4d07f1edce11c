"""One population member: a run built from its own config, writing its own run directory.

:func:`build_member` and :meth:`Member.finish` do what ``omniexp.run.train`` does before and
after ``Trainer.train``: same builders, same seeding, same files (``layout.json``,
TensorBoard events, ``evaluations.jsonl``, ``final_path.npy``, ``checkpoints/last.pt``,
``metrics.json``, ``status.json``); only the training loop in between is shared with the
other members (:mod:`omniexp.population.trainer`).
"""

from __future__ import annotations

import random
import time
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import torch
from omegaconf import DictConfig, OmegaConf

from omniexp.agents.ddpg import TD3
from omniexp.atomic import write_json
from omniexp.build import ConfigError, make_trainer
from omniexp.config import error_line, validate
from omniexp.errors import USER_ERRORS, RunDirError
from omniexp.paths import code_version
from omniexp.rundir import RunLock, check_launch, finished
from omniexp.runfiles import (
    add_run_metrics,
    layout_record,
    seed_everything,
    write_resolved_config,
    write_results,
    write_status,
)
from omniexp.train.tblog import RunLogger
from omniexp.train.trainer import Trainer


@dataclass
class Member:
    """A built run: its config (``container`` is resolved once, while its Hydra config is
    current), directory, trainer and TensorBoard logger, and the global RNG states a single
    run would have (its checkpoints record them): ``rng_states`` (torch's, python's) as
    built and as of the last :meth:`own_rng`; torch's lives on in ``torch_rng``, the
    generator the population's learner draws this member's TD3 smoothing noise from (the
    single run draws it from torch's global RNG, and nothing else draws from that after the
    networks' initialisation)."""

    cfg: DictConfig
    container: dict[str, Any]
    run_dir: Path
    trainer: Trainer
    logger: RunLogger
    started: float
    rng_states: tuple[torch.Tensor, Any]
    version: str  # the code that started the run (omniexp.paths.code_version at build)
    error: BaseException | None = None
    error_traceback: str | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    lock: RunLock | None = None  # held from build_member until finish or fail
    torch_rng: torch.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.torch_rng = torch.Generator()
        self.torch_rng.set_state(self.rng_states[0])

    @property
    def active(self) -> bool:
        return self.error is None

    @contextmanager
    def own_rng(self) -> Iterator[None]:
        """Make torch's and python's global RNGs this member's while the block runs."""
        saved = torch.get_rng_state(), random.getstate()
        torch.set_rng_state(self.torch_rng.get_state())
        random.setstate(self.rng_states[1])
        try:
            yield
        finally:
            self.torch_rng.set_state(torch.get_rng_state())
            self.rng_states = self.torch_rng.get_state(), random.getstate()
            torch.set_rng_state(saved[0])
            random.setstate(saved[1])

    def fail(self, exc: BaseException) -> None:
        """Record a failure; the member stops, the others go on."""
        self.error = exc
        self.error_traceback = "".join(traceback.format_exception(exc))
        self.logger.close()
        write_failed_status(self.run_dir, exc, self.started)
        if self.lock is not None:
            self.lock.release()

    def finish(self, metrics: dict[str, Any]) -> float:
        """After the loop: the single run's metrics, HParams, final checkpoint and files;
        returns the objective (``metrics[trainer.objective]``). ``metrics`` is the final
        evaluation's dict and is updated in place."""
        t = self.trainer
        # in place, as run.train does: it is also the trainer's last_eval
        numeric = add_run_metrics(metrics, t, int(self.cfg.seed), False, self.version)
        key = str(self.cfg.trainer.objective)
        if key not in metrics:
            raise ConfigError(f"trainer.objective: {key!r} is not a metrics.json key")
        try:
            with self.own_rng():
                t.finish(self.logger, self.container, numeric)
        finally:
            self.logger.close()
        write_results(self.run_dir, t, metrics)
        value = float(metrics[key])
        write_status(self.run_dir, "ok", self.started, error=None, objective=value)
        self.metrics = metrics
        if self.lock is not None:
            self.lock.release()
        return value


def write_failed_status(run_dir: Path, exc: BaseException, started: float) -> None:
    """``status.json`` of a failed job, as ``omniexp.run.task`` writes it: a user error as
    its one line, anything else with its type and traceback. A refused launch
    (RunDirError) or a finished run's folder is left as it was."""
    if isinstance(exc, RunDirError) or finished(run_dir):
        return
    if isinstance(exc, USER_ERRORS):
        extra: dict[str, Any] = {"error": error_line(exc)}
    else:
        extra = {
            "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
            "traceback": "".join(traceback.format_exception(exc)),
        }
    write_status(run_dir, "failed", started, **extra)


def build_member(cfg: DictConfig, run_dir: Path) -> Member:
    """Validate ``cfg`` and build its env, agent, buffer, noise and trainer as
    ``omniexp.run.train`` does; write ``layout.json`` and open the TensorBoard writer."""
    started = time.time()
    validate(cfg)
    lock = RunLock(run_dir).acquire("hydra.sweep.dir")
    try:
        return _build(cfg, run_dir, started, lock)
    except BaseException:
        lock.release()
        raise


def _build(cfg: DictConfig, run_dir: Path, started: float, lock: RunLock) -> Member:
    version = code_version()  # as run.train: the code that starts the run, not the one at its end
    check_launch(cfg, run_dir, multirun=True)
    if int(cfg.env.get("num_envs", 1)) != 1:
        raise ConfigError("env.num_envs: a population member trains one robot; must be 1")
    torch.set_num_threads(int(cfg.trainer.torch_threads))
    seed = int(cfg.seed)
    seed_everything(seed)
    trainer = make_trainer(cfg, run_dir)
    env, agent = trainer.robot_env(), trainer.agent
    if not isinstance(agent, TD3) or agent.backend != "manual" or agent.smoothing:
        raise ConfigError(
            "agent: a population trains DDPG / TD3 with backend manual and no CAPS terms only"
        )
    if int(cfg.agent.get("n_step", 1)) != 1:
        raise ConfigError("agent.n_step: a population trains one-step returns; must be 1")
    if cfg.network.get("critic_layer_norm"):
        raise ConfigError("network.critic_layer_norm: a population trains no LayerNorm; false")
    container = cast(dict[str, Any], OmegaConf.to_container(cfg, resolve=True))
    write_resolved_config(run_dir, cfg)
    write_json(run_dir / "layout.json", layout_record(cfg, env))
    logger = RunLogger(run_dir / "tb", purge_step=trainer.purge_step)
    return Member(
        cfg=cfg,
        container=container,
        run_dir=run_dir,
        trainer=trainer,
        logger=logger,
        started=started,
        rng_states=(torch.get_rng_state(), random.getstate()),
        version=version,
        lock=lock,
    )
