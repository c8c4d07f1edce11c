"""The classical floor: the reference controller on a run's layout and target, as a run.

``python -m omniexp.floor [overrides]`` takes the same config tree as ``omniexp.run`` and
writes the same files a training run writes (``.hydra/``, ``layout.json``,
``final_path.npy``, ``metrics.json``, ``status.json``), so the report puts the floor into the
same tables. Sweeps work the same way::

    python -m omniexp.floor -m env.obstacles.layout_seed=range(0,10)

The controller (:class:`omniexp.controllers.reference.ReferenceController`) reads the true pose; the
episode ends on collision, on leaving the map, or once the pose is reached
(:func:`omniexp.controllers.reference.reference_terminations`), whatever ``termination`` says: the
paper's distance-increase rule never fires for a controller whose distance only decreases.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from omniexp.atomic import write_json, write_npy
from omniexp.build import ConfigError, make_env
from omniexp.config import register_resolvers, validate
from omniexp.controllers.reference import reference_terminations, run_reference
from omniexp.env.actions import WheelSpeeds
from omniexp.paths import code_version, config_dir
from omniexp.runfiles import layout_record, write_status


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="config")
def floor(cfg: DictConfig) -> float:
    """Run the reference controller once; returns the final position error [m]."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    started = time.perf_counter()
    try:
        validate(cfg)
        env = make_env(cfg, evaluation=True)
    except (ConfigError, ValueError) as exc:
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        sys.exit(2)
    env.action_def = WheelSpeeds()  # the controller commands wheel speeds, whatever the preset
    env.action_space = env.action_def.space(env.kinematics)
    env.terminations = reference_terminations()
    write_json(run_dir / "layout.json", layout_record(cfg, env))
    result = run_reference(env)
    metrics = dict(result.metrics)
    wall = time.perf_counter() - started
    metrics.update(
        controller="reference",
        wall_time_s=wall,
        steps_per_second=metrics["episode_length"] / max(wall, 1e-9),
        env_steps=0,
        seed=int(cfg.seed),
        code_version=code_version(),
    )
    write_npy(run_dir / "final_path.npy", result.path)
    write_json(run_dir / "metrics.json", metrics)
    write_status(run_dir, "ok", time.time() - wall, error=None)
    return float(metrics["final_position_error"])


def main() -> None:
    register_resolvers()
    floor()


if __name__ == "__main__":
    main()
