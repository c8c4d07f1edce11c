"""Hydra's Optuna sweeper (hydra-optuna-sweeper) for studies shared by several processes.

``hparams_search=optuna_k3_k6`` selects it (``hydra.sweeper._target_``: the shim in
``hydra_plugins/omniexp_optuna_sweeper/``). It differs from the plugin's sweeper in three ways,
all about ``hydra.sweeper.storage``:

- Trial folders are named by Optuna's own trial number: each job gets it as
  ``hydra.job.env_set.OMNIEXP_OPTUNA_TRIAL`` (also an environment variable of the job), which
  ``hydra.sweep.subdir`` reads. The plugin numbers jobs from 0 in every process, so a second
  launch on a study would write ``trial=0`` for Optuna's trial 2.
- With a storage and a fixed ``sampler.seed``, the sampler is seeded with ``seed`` plus the
  number of the first trial this process asks for (unique per process: Optuna numbers trials
  in the storage), so a second process, concurrent or later, proposes other points than the
  first instead of repeating them. A study without storage, or a fresh one, is seeded with
  ``seed`` as before.
- With a storage, SQLAlchemy 2 next to optuna 2 (which fails its schema check with a bare
  ``AssertionError``) is refused up front with the install command.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import optuna
from hydra.types import HydraContext, TaskFunction
from hydra.utils import instantiate
from hydra_plugins.hydra_optuna_sweeper._impl import OptunaSweeperImpl
from omegaconf import DictConfig
from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler
from optuna.trial import FrozenTrial, Trial, TrialState

from omniexp.errors import ConfigError

log = logging.getLogger(__name__)

#: The job's Optuna trial number (``hydra.job.env_set`` key and environment variable).
TRIAL_ENV = "OMNIEXP_OPTUNA_TRIAL"


def _major(package: str) -> int | None:
    try:
        return int(version(package).split(".")[0])
    except (PackageNotFoundError, ValueError):
        return None


def check_storage(storage: Any) -> None:
    """Refuse a storage that optuna cannot open in this environment, with the fix."""
    if storage is None:
        return
    sqlalchemy, optuna_major = _major("sqlalchemy"), _major("optuna")
    if sqlalchemy is not None and sqlalchemy >= 2 and optuna_major is not None and optuna_major < 3:
        raise ConfigError(
            f"hydra.sweeper.storage: optuna {version('optuna')} (pinned by "
            f"hydra-optuna-sweeper) needs SQLAlchemy<2, found {version('sqlalchemy')} — "
            'pip install "omniexp[launchers]" (it pins sqlalchemy<2)'
        )


class PerWorkerSeedSampler(BaseSampler):
    """A sampler built, at the first trial it sees, with ``seed + trial.number``.

    Optuna hands out trial numbers from the storage, so processes sharing a study get
    distinct seeds; the first process on a fresh study gets ``seed`` itself.
    """

    def __init__(self, make: Callable[[int], BaseSampler], seed: int) -> None:
        self._make, self._seed = make, seed
        self._sampler: BaseSampler | None = None

    def _inner(self, trial: Trial | FrozenTrial) -> BaseSampler:
        if self._sampler is None:
            seed = self._seed + trial.number
            if seed != self._seed:
                log.info("sampler seed %d (+ first trial number %d)", seed, trial.number)
            self._sampler = self._make(seed)
        return self._sampler

    def infer_relative_search_space(
        self, study: optuna.Study, trial: FrozenTrial
    ) -> dict[str, BaseDistribution]:
        return self._inner(trial).infer_relative_search_space(study, trial)

    def sample_relative(
        self, study: optuna.Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        return self._inner(trial).sample_relative(study, trial, search_space)

    def sample_independent(
        self,
        study: optuna.Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: BaseDistribution,
    ) -> Any:
        return self._inner(trial).sample_independent(study, trial, param_name, param_distribution)

    def after_trial(
        self,
        study: optuna.Study,
        trial: FrozenTrial,
        state: TrialState,
        values: Sequence[float] | None,
    ) -> None:
        self._inner(trial).after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        if self._sampler is not None:
            self._sampler.reseed_rng()


class SharedStudyImpl(OptunaSweeperImpl):
    """The plugin's sweeper implementation with the changes above."""

    def setup(
        self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig
    ) -> None:
        super().setup(hydra_context=hydra_context, task_function=task_function, config=config)
        check_storage(self.storage)
        sampler_cfg = config.hydra.sweeper.sampler
        seed = sampler_cfg.get("seed")
        grid = isinstance(self.sampler, functools.partial)
        if self.storage is not None and seed is not None and not grid:
            self.sampler = PerWorkerSeedSampler(
                lambda s: instantiate(sampler_cfg, seed=s), int(seed)
            )
            log.info(
                "%s seeded with sampler.seed=%d + this process's first trial number",
                str(sampler_cfg._target_).rsplit(".", 1)[-1],
                int(seed),
            )

    def _configure_trials(
        self,
        trials: list[Trial],
        search_space_distributions: dict[str, BaseDistribution],
        fixed_params: dict[str, Any],
    ) -> Sequence[Sequence[str]]:
        overrides = super()._configure_trials(trials, search_space_distributions, fixed_params)
        return [
            (*job, f"++hydra.job.env_set.{TRIAL_ENV}={trial.number}")
            for job, trial in zip(overrides, trials, strict=True)
        ]
