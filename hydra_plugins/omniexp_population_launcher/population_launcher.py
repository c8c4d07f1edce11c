"""``PopulationLauncher``: groups a sweep's compatible jobs into populations trained with
stacked weights (see :mod:`omniexp.population.launcher`); other jobs run as usual."""

from __future__ import annotations

from collections.abc import Sequence

from hydra.core.utils import JobReturn
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig


class PopulationLauncher(Launcher):
    """Hydra launcher: ``python -m omniexp.run -m hydra/launcher=population ...``."""

    def __init__(self, population_size: int = 8, processes: int = 2) -> None:
        from omniexp.population.launcher import check_settings

        self.population_size, self.processes = check_settings(population_size, processes)
        self.config: DictConfig | None = None
        self.task_function: TaskFunction | None = None
        self.hydra_context: HydraContext | None = None

    def setup(
        self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig
    ) -> None:
        self.config = config
        self.task_function = task_function
        self.hydra_context = hydra_context

    def launch(
        self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int
    ) -> Sequence[JobReturn]:
        from omniexp.population.launcher import launch

        assert self.config is not None and self.task_function is not None
        assert self.hydra_context is not None
        return launch(
            hydra_context=self.hydra_context,
            task_function=self.task_function,
            config=self.config,
            job_overrides=job_overrides,
            initial_job_idx=initial_job_idx,
            population_size=self.population_size,
            processes=self.processes,
        )
