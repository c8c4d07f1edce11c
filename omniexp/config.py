"""Config helpers: OmegaConf resolvers and the checks run before any work starts."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from omniexp.build import ConfigError


def job_dir(override_dirname: str, seed: object) -> str:
    """Sweep job folder: ``<overrides except seed>/seed=<seed>`` (``base/seed=..`` if none)."""
    name = override_dirname.replace("/", "_") or "base"
    return f"{name}/seed={seed}"


def register_resolvers() -> None:
    """Register omniexp's resolvers once (idempotent)."""
    if not OmegaConf.has_resolver("omniexp_job_dir"):
        OmegaConf.register_new_resolver("omniexp_job_dir", job_dir)


def validate(cfg: DictConfig) -> None:
    """Checks that need the whole config; per-piece checks happen where pieces are built.

    Raises:
        ConfigError: one line naming the key, the bad value and what is allowed.
    """
    seed = cfg.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed: must be an integer >= 0, got {seed!r}")
    threads = cfg.trainer.get("torch_threads")
    if not isinstance(threads, int) or threads < 1:
        raise ConfigError(f"trainer.torch_threads: must be an integer >= 1, got {threads!r}")
