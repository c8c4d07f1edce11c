"""``hydra/launcher=ray``: what the preset composes to, and the install hint without the
plugin. The sweep itself runs on a local Ray cluster in ``nox -s ray`` (its own venv: Ray
needs cloudpickle<3)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from conftest import CONF, main_error_lines
from hydra import compose, initialize_config_dir

from omniexp.config import register_resolvers


def test_ray_preset_is_a_local_cluster_with_one_cpu_per_job() -> None:
    register_resolvers()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            config_name="config", overrides=["hydra/launcher=ray"], return_hydra_config=True
        )
    launcher = cfg.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher"
    assert launcher.ray.init.address is None  # ray.init() starts a local cluster
    # not the plugin's 75 MB: with it, ray.init(address=...) refuses to connect
    assert launcher.ray.init.object_store_memory is None
    assert launcher.ray.remote.num_cpus == 1


@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is not None,
    reason="hydra-ray-launcher is installed",
)
def test_ray_preset_without_the_plugin_says_what_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    err = main_error_lines(["-m", "hydra/launcher=ray", "seed=0,1"], tmp_path, monkeypatch, capsys)
    assert err == [
        "error: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher: not found; it comes "
        'with the Hydra plugin hydra-ray-launcher — pip install "omniexp[ray]"'
    ]
