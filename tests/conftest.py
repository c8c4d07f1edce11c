"""Shared fixtures: compose the Hydra config the way ``python -m omniexp.run`` does."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra._internal.config_loader_impl import ConfigLoaderImpl
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra._internal.utils import create_config_search_path
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig

from omniexp.config import register_resolvers

ROOT = Path(__file__).resolve().parent.parent
CONF = str(ROOT / "conf")


def preset_overrides(path: Path) -> list[str]:
    """The ``key=value`` overrides that set what the preset YAML at ``path`` sets (nested keys
    dotted; a preset without a ``defaults`` list), for combining it with another preset."""
    data = yaml.safe_load(path.read_text())

    def walk(node: Any, prefix: str) -> list[str]:
        if isinstance(node, dict):
            return [o for key, value in node.items() for o in walk(value, f"{prefix}{key}.")]
        return [f"{prefix[:-1]}={json.dumps(node)}"]

    return walk(data, "")


#: Overrides that make a run take about a second: conf/experiment/smoke.yaml's values.
TINY = preset_overrides(ROOT / "conf" / "experiment" / "smoke.yaml")


def sweep_jobs(overrides: list[str]) -> list[list[str]]:
    """The job override lists Hydra's basic sweeper launches for ``-m OVERRIDES`` (``glob``
    over config groups included)."""
    register_resolvers()
    loader = ConfigLoaderImpl(config_search_path=create_config_search_path(CONF))
    parsed = OverridesParser.create(config_loader=loader).parse_overrides(overrides)
    return [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]


@pytest.fixture
def compose_cfg() -> Callable[..., DictConfig]:
    register_resolvers()

    def _compose(*overrides: str) -> DictConfig:
        with initialize_config_dir(config_dir=CONF, version_base="1.3"):
            return compose(config_name="config", overrides=list(overrides))

    return _compose


def main_error_lines(
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> list[str]:
    """``omniexp.run.main()`` in this process with ``argv`` from ``tmp_path``; asserts it
    exits with 2 and returns its stderr lines."""
    from hydra.core.global_hydra import GlobalHydra

    from omniexp import run

    monkeypatch.setenv("HYDRA_FULL_ERROR", "0")
    monkeypatch.setattr(sys, "argv", ["omniexp-run", *argv])
    monkeypatch.chdir(tmp_path)
    # Hydra points the root logger at this test's captured stderr; later tests must not
    # write to it once it is closed ("--- Logging error ---" in their stderr)
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        with pytest.raises(SystemExit) as exited:
            run.main()
    finally:
        GlobalHydra.instance().clear()
        root.handlers[:] = handlers
        root.setLevel(level)
    assert exited.value.code == 2
    return capsys.readouterr().err.strip().splitlines()


def run_cli(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run ``python -m omniexp.run ARGS`` in a subprocess."""
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    return subprocess.run(
        [sys.executable, "-m", "omniexp.run", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
