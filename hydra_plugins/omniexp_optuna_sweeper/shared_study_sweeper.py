"""``SharedStudyOptunaSweeper``: ``hydra.sweeper._target_`` in conf/hparams_search/. Hydra
instantiates sweepers only from the ``hydra_plugins`` package and imports its modules at every
start, so this shim imports optuna and the implementation (:mod:`omniexp.optuna_sweeper`) only
when the sweeper is built."""

from __future__ import annotations

from typing import Any

from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig


class SharedStudyOptunaSweeper(Sweeper):
    """hydra-optuna-sweeper's sweeper with trial folders named by Optuna's trial number and a
    per-process sampler seed for a shared ``hydra.sweeper.storage``."""

    def __init__(self, **kwargs: Any) -> None:
        from omniexp.optuna_sweeper import SharedStudyImpl

        self.sweeper = SharedStudyImpl(**kwargs)

    def setup(
        self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig
    ) -> None:
        self.sweeper.setup(hydra_context=hydra_context, task_function=task_function, config=config)

    def sweep(self, arguments: list[str]) -> None:
        return self.sweeper.sweep(arguments)
