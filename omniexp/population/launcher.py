"""The core of the ``hydra/launcher=population`` Hydra launcher.

An ordinary ``-m`` sweep's jobs are grouped by :func:`population_key`: jobs whose configs
agree in everything but :data:`VARYING` (seed, env, reward, termination, exploration noise,
learning rates) train together as one population of at most ``population_size`` members
(:class:`~omniexp.population.trainer.PopulationTrainer`; DDPG and TD3 alike); every other
job (:func:`population_key`'s ``None``: the autograd backend, CAPS terms, a critic LayerNorm,
``trainer.resume``, a job already done under ``trainer.skip_done``; or a group of one) runs as
usual through Hydra's ``run_job``. Populations and single jobs are spread over
``processes`` forked worker processes (one per core; 1 = in this process).

Each member still goes through ``run_job`` for its directory, ``.hydra/`` files and job log,
so the sweep directory looks exactly as with the basic launcher; ``launch`` returns one
``JobReturn`` per job, in order.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import multiprocessing
import pickle
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus, configure_log, filter_overrides, run_job
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, OmegaConf, open_dict

from omniexp.population.member import Member, build_member, write_failed_status
from omniexp.population.trainer import PopulationTrainer

log = logging.getLogger(__name__)

#: Config keys in which the members of one population may differ (each member has its own
#: env, reward, termination rules, noise, RNG and Adam learning rates).
VARYING = (
    "seed",
    "env",
    "reward",
    "termination",
    "agent.noise",
    "agent.actor_lr",
    "agent.critic_lr",
    "trainer.progress",
    "trainer.skip_done",
)
#: The agents a population trains (``agent._target_``).
POPULATION_AGENTS = ("omniexp.agents.ddpg.DDPG", "omniexp.agents.ddpg.TD3")


def _job_dir(config: DictConfig) -> Path:
    return Path(str(config.hydra.sweep.dir)) / str(config.hydra.sweep.subdir)


def _done(config: DictConfig) -> bool:
    try:
        status = json.loads((_job_dir(config) / "status.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(status, dict) and status.get("status") == "ok"


def population_key(config: DictConfig) -> str | None:
    """Equal strings for sweep jobs that can train in one population; ``None`` for a job that
    runs alone: an agent other than DDPG / TD3, the autograd backend, CAPS terms
    (``agent.caps_temporal`` / ``caps_spatial`` > 0), ``agent.preactivation_penalty`` > 0,
    ``agent.search_samples`` > 0,
    ``agent.n_step`` > 1,
    ``network.critic_layer_norm``,
    ``trainer.resume``, or a job already
    done under ``trainer.skip_done``. ``config`` is a job's sweep config (with its ``hydra``
    node, current in HydraConfig)."""
    task: dict[str, Any] = {
        str(k): OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v
        for k, v in config.items()
        if k != "hydra"
    }
    agent: dict[str, Any] = task.get("agent") or {}
    trainer: dict[str, Any] = task.get("trainer") or {}
    if agent.get("_target_") not in POPULATION_AGENTS or agent.get("backend", "manual") != "manual":
        return None
    if agent.get("caps_temporal") or agent.get("caps_spatial"):
        return None
    if agent.get("preactivation_penalty") or agent.get("search_samples"):
        return None  # the stacked learner has no such terms
    if agent.get("n_step", 1) != 1:  # n-step returns: the single trainer's queues
        return None
    if (task.get("network") or {}).get("critic_layer_norm"):
        return None
    if trainer.get("resume") or (trainer.get("skip_done") and _done(config)):
        return None
    if (task.get("env") or {}).get("num_envs", 1) != 1:  # N robots: the trainer's own batch
        return None
    for dotted in VARYING:
        *parents, leaf = dotted.split(".")
        node: dict[str, Any] = task
        for p in parents:
            node = node.get(p, {})
        node.pop(leaf, None)
    return json.dumps(task, sort_keys=True, default=str)


def _lr(config: DictConfig) -> tuple[float, float]:
    return float(config.agent.actor_lr), float(config.agent.critic_lr)


def plan(
    keys: Sequence[str | None], lrs: Sequence[tuple[float, float]], size: int, processes: int
) -> list[list[int]]:
    """Job indices per task: each compatible group is cut into about equal populations of at
    most ``size``, and into ``processes`` of them when each still gets two members; members
    sorted by learning rates (equal rates share Adam steps); the rest are one-job tasks.
    Largest tasks first."""
    groups: dict[str, list[int]] = {}
    tasks: list[list[int]] = []
    for i, key in enumerate(keys):
        if key is None:
            tasks.append([i])
        else:
            groups.setdefault(key, []).append(i)
    for members in groups.values():
        members.sort(key=lambda i: lrs[i])
        n = len(members)
        chunks = max(math.ceil(n / size), min(processes, n // 2))
        bounds = [round(c * n / chunks) for c in range(chunks + 1)]
        tasks += [members[a:b] for a, b in itertools.pairwise(bounds)]
    return sorted(tasks, key=len, reverse=True)


@dataclass
class _Launch:
    """What a forked worker needs: inherited through fork, never pickled."""

    hydra_context: HydraContext
    task_function: TaskFunction
    configs: list[DictConfig]


_CURRENT: _Launch | None = None


def _run_single(ctx: _Launch, i: int) -> JobReturn:
    HydraConfig.instance().set_config(ctx.configs[i])
    return run_job(
        hydra_context=ctx.hydra_context,
        task_function=ctx.task_function,
        config=ctx.configs[i],
        job_dir_key="hydra.sweep.dir",
        job_subdir_key="hydra.sweep.subdir",
    )


def _prepare(cfg: DictConfig) -> Member:
    """Build one member in its job directory; a failure is recorded in its status.json."""
    run_dir, started = Path(HydraConfig.get().runtime.output_dir), time.time()
    try:
        return build_member(cfg, run_dir)
    except Exception as exc:
        write_failed_status(run_dir, exc, started)
        raise


def _failed(ret: JobReturn, exc: BaseException) -> JobReturn:
    ret.status = JobStatus.FAILED
    ret.return_value = exc
    return ret


def _run_population(ctx: _Launch, indices: Sequence[int]) -> list[JobReturn]:
    rets: list[JobReturn] = []
    members: list[tuple[JobReturn, Member]] = []
    for i in indices:
        HydraConfig.instance().set_config(ctx.configs[i])
        ret = run_job(
            hydra_context=ctx.hydra_context,
            task_function=_prepare,
            config=ctx.configs[i],
            job_dir_key="hydra.sweep.dir",
            job_subdir_key="hydra.sweep.subdir",
        )
        rets.append(ret)
        if ret.status == JobStatus.COMPLETED:
            members.append((ret, ret._return_value))
        else:
            log.error("job #%d failed while building: %s", i, ret._return_value)
    if not members:
        return rets
    started = time.perf_counter()
    try:
        finals = PopulationTrainer([m for _, m in members]).train()
    except Exception as exc:  # a bug in the loop itself: every member fails with it
        for ret, m in members:
            m.fail(exc)
            _failed(ret, exc)
        return rets
    for (ret, m), final in zip(members, finals, strict=True):
        if m.active and final is not None:
            try:
                ret.return_value = m.finish(final)
                ret.status = JobStatus.COMPLETED
                continue
            except Exception as exc:
                m.fail(exc)
        assert m.error is not None
        log.error("%s: %s", m.run_dir, f"{type(m.error).__name__}: {m.error}".splitlines()[0])
        _failed(ret, m.error)
    steps = sum(m.trainer.step for _, m in members)
    log.info(
        "population of %d: %d agent-steps in %.1f s (%.0f agent-steps/s)",
        len(members),
        steps,
        time.perf_counter() - started,
        steps / max(time.perf_counter() - started, 1e-9),
    )
    return rets


def _picklable(ret: JobReturn) -> JobReturn:
    """Exceptions that do not pickle travel back from a worker as RuntimeError."""
    if ret.status == JobStatus.FAILED:
        try:
            pickle.dumps(ret._return_value)
        except Exception:
            exc = ret._return_value
            ret._return_value = RuntimeError(f"{type(exc).__name__}: {exc}")
    return ret


def _run_task(indices: list[int]) -> list[tuple[int, JobReturn]]:
    assert _CURRENT is not None
    if len(indices) == 1:
        rets = [_run_single(_CURRENT, indices[0])]
    else:
        rets = _run_population(_CURRENT, indices)
    return [(i, _picklable(r)) for i, r in zip(indices, rets, strict=True)]


def launch(
    *,
    hydra_context: HydraContext,
    task_function: TaskFunction,
    config: DictConfig,
    job_overrides: Sequence[Sequence[str]],
    initial_job_idx: int,
    population_size: int,
    processes: int,
) -> list[JobReturn]:
    """Run the sweep's jobs (populations where possible); one JobReturn per job, in order."""
    global _CURRENT
    configure_log(config.hydra.hydra_logging, config.hydra.verbose)
    Path(str(config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
    configs, keys = [], []
    for idx, overrides in enumerate(job_overrides):
        sweep = hydra_context.config_loader.load_sweep_config(config, list(overrides))
        with open_dict(sweep):
            sweep.hydra.job.id = f"{sweep.hydra.job.name}_{initial_job_idx + idx}"
            sweep.hydra.job.num = initial_job_idx + idx
        HydraConfig.instance().set_config(sweep)
        configs.append(sweep)
        keys.append(population_key(sweep))
    tasks = plan(keys, [_lr(c) for c in configs], population_size, processes)
    log.info(
        "Population launcher: %d jobs as %d populations and %d single jobs, %d process(es); "
        "sweep output dir: %s",
        len(configs),
        sum(len(t) > 1 for t in tasks),
        sum(len(t) == 1 for t in tasks),
        processes,
        config.hydra.sweep.dir,
    )
    for t in tasks:
        label = f"population of {len(t)}" if len(t) > 1 else "single job"
        for i in t:
            log.info("\t#%d (%s): %s", i, label, " ".join(filter_overrides(job_overrides[i])))
    _CURRENT = _Launch(hydra_context, task_function, configs)
    results: dict[int, JobReturn] = {}
    try:
        if processes == 1:
            outcomes = [_run_task(t) for t in tasks]
        else:
            with multiprocessing.get_context("fork").Pool(processes, maxtasksperchild=1) as pool:
                outcomes = list(pool.imap_unordered(_run_task, tasks, chunksize=1))
    finally:
        _CURRENT = None
    for outcome in outcomes:
        results.update(outcome)
    return [results[i] for i in range(len(configs))]


def check_settings(population_size: Any, processes: Any) -> tuple[int, int]:
    """Validate the launcher's settings; ValueError naming the key otherwise."""
    for key, value in (("population_size", population_size), ("processes", processes)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"hydra.launcher.{key}: must be an integer >= 1, got {value!r}")
    return population_size, processes
