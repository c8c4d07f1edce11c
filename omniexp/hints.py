"""Install hints for presets that need an optional extra.

``hydra/launcher=parallel|submitit|slurm`` and ``hparams_search=...`` name configs that Hydra
plugins provide (``conf/hydra/launcher/*.yaml`` extend ``joblib``, ``submitit_local``,
``submitit_slurm``; ``hparams_search`` selects the ``optuna`` sweeper; ``hydra/launcher=ray``
names the ``_target_`` of hydra-ray-launcher). Without the plugin installed Hydra says only
``Could not load 'hydra/launcher/joblib'`` or ``Unknown plugin class : '...RayLauncher'``.
"""

from __future__ import annotations

import re

from hydra.errors import MissingConfigException

#: Hydra config (group/name) -> (the PyPI package providing it, the omniexp extra).
PLUGIN_CONFIGS = {
    "hydra/launcher/joblib": ("hydra-joblib-launcher", "launchers"),
    "hydra/launcher/submitit_local": ("hydra-submitit-launcher", "launchers"),
    "hydra/launcher/submitit_slurm": ("hydra-submitit-launcher", "launchers"),
    "hydra/sweeper/optuna": ("hydra-optuna-sweeper", "launchers"),
    "hydra/sweeper/sampler": ("hydra-optuna-sweeper", "launchers"),
}

#: Hydra plugin module (``_target_`` of a preset that sets it itself) -> (package, extra).
PLUGIN_MODULES = {
    "hydra_plugins.hydra_ray_launcher": ("hydra-ray-launcher", "ray"),
    "hydra_plugins.hydra_optuna_sweeper": ("hydra-optuna-sweeper", "launchers"),
}

#: Hydra's words for a ``_target_`` in ``hydra_plugins`` that is not installed.
_UNKNOWN_PLUGIN = re.compile(r"Unknown plugin class : '(hydra_plugins\.[\w.]+)'")


def missing_plugin(exc: BaseException) -> str | None:
    """The error line for a config that a missing Hydra plugin provides, with the install
    command; ``None`` for any other error."""
    unknown = _UNKNOWN_PLUGIN.search(str(exc)) if isinstance(exc, RuntimeError) else None
    if unknown:
        for module, (package, extra) in PLUGIN_MODULES.items():
            if unknown.group(1).startswith(f"{module}."):
                return (
                    f"{unknown.group(1)}: not found; it comes with the Hydra plugin {package} "
                    f'— pip install "omniexp[{extra}]"'
                )
    if not isinstance(exc, MissingConfigException) or not exc.missing_cfg_file:
        return None
    missing = exc.missing_cfg_file
    for config, (package, extra) in PLUGIN_CONFIGS.items():
        if missing == config or missing.startswith(f"{config}/"):
            return (
                f"{missing}: not found; it comes with the Hydra plugin {package} — "
                f'pip install "omniexp[{extra}]"'
            )
    return None
