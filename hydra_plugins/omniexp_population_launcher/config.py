"""The launcher's config, registered as ``hydra/launcher=population``."""

from dataclasses import dataclass

from hydra.core.config_store import ConfigStore


@dataclass
class PopulationLauncherConf:
    """``population_size``: most members trained together in one process (K);
    ``processes``: worker processes running populations and single jobs (1 = in-process)."""

    _target_: str = (
        "hydra_plugins.omniexp_population_launcher.population_launcher.PopulationLauncher"
    )
    population_size: int = 8
    processes: int = 2


ConfigStore.instance().store(
    group="hydra/launcher",
    name="population",
    node=PopulationLauncherConf,
    provider="omniexp",
)
