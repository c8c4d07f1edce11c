"""A trained policy for use outside omniexp.

``python -m omniexp.export RUN_DIR [--policy best|last|last_target]
--format torchscript|onnx|actors [--out PATH]``

Writes the run's actor (loaded as ``omniexp.evaluate`` loads it: ``checkpoints/last.pt``;
``best``: the checkpoint's validation-selected actor of a ``trainer.final_policy=best`` run;
``last_target``: its target actor; default: the policy the run shipped)
with the state definition's observation map folded in, and a JSON sidecar beside it
(``PATH.json``, e.g. ``policy_best.pt.json``) describing every input entry, the action and
its scaling.

The exported module maps the **raw state vector** (B, dim), float64, in world units — the
entries of the state definition's ``names`` (``StateDefinition.raw``: positions [m], angles
[rad], tanh features and proximities [1]) — to the action (B, act_dim), float32 in [-1, 1]:

    obs = float32(clip((state - offset) / scale, low, high));  action = actor(obs)

``offset`` / ``scale`` are the normalisation of ``state.normalize=true`` (0 / 1 without it);
``low`` / ``high`` the observation bounds, so a state outside the raw bounds is clipped as the
env clips it. The action drives the robot as the run's action definition says (sidecar
``action``): for ``WheelSpeeds`` the wheel speeds ``wheel_limit * action`` [rad/s].

Default ``PATH``: ``RUN_DIR/export/policy_<policy>.pt`` (TorchScript, ``torch.jit.load``) or
``.onnx`` (ONNX opset 17, input ``state``, output ``action``, dynamic batch; needs the ``onnx``
package: ``pip install "omniexp[export]"``, which also brings ``onnxruntime``).

``--format actors`` writes the actors' weights (online, target and, for a
``trainer.final_policy=best`` run, the best one) and the online critic's, no replay buffer
(default ``RUN_DIR/export/actors.pt``, no sidecar): ``results/collect.sh`` puts it into
each committed run summary as ``actors.pt``, where ``omniexp.evaluate`` reads it when the
folder has no ``checkpoints/last.pt``.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any, cast

import torch
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from omniexp.build import make_env
from omniexp.config import register_resolvers
from omniexp.env.actions import ActionDefinition, Heading, WheelSpeeds
from omniexp.env.states import StateDefinition
from omniexp.errors import CheckpointError, ConfigError
from omniexp.evaluate import (
    ACTORS_FILE,
    POLICIES,
    _load_config,
    actors_state,
    load_actor,
    shipped_policy,
)
from omniexp.runfiles import config_file
from omniexp.train.checkpoint import save_checkpoint

FORMATS = {"torchscript": ".pt", "onnx": ".onnx", "actors": ".pt"}
ONNX_OPSET = 17
OBSERVATION_MAP = "obs = float32(clip((state - offset) / scale, low, high)); action = actor(obs)"
UNITS = {"length": "m", "angle": "rad", "time": "s", "wheel_speed": "rad/s"}


class ExportedPolicy(torch.nn.Module):
    """Raw state (B, dim) [world units, any float dtype] -> action (B, act_dim), float32 in
    [-1, 1]: the env's observation map (affine, clip, float32) then the actor."""

    def __init__(self, actor: torch.nn.Module, state_def: StateDefinition) -> None:
        super().__init__()
        offset, scale, low, high = (
            torch.as_tensor(a, dtype=torch.float64) for a in state_def.affine()
        )
        # (dim,) float64 each; plain attributes (constants of the exported graph)
        self.offset: Tensor = offset
        self.scale: Tensor = scale
        self.low: Tensor = low
        self.high: Tensor = high
        self.actor = actor

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        v = (state.to(torch.float64) - self.offset) / self.scale
        obs = torch.minimum(torch.maximum(v, self.low), self.high).to(torch.float32)
        return self.actor(obs)


def entry_doc(name: str) -> tuple[str, str]:
    """(unit, meaning) of a state entry, by its name in a state definition's ``names``."""
    fixed = {
        "x": ("m", "robot position x in the map frame"),
        "y": ("m", "robot position y in the map frame"),
        "theta": ("rad", "robot orientation, wrapped to [-pi, pi]"),
        "sin_theta": ("1", "sin of the robot orientation"),
        "cos_theta": ("1", "cos of the robot orientation"),
        "dx_body": ("m", "target minus robot position, robot-frame x (forward)"),
        "dy_body": ("m", "target minus robot position, robot-frame y (left)"),
        "dtheta": ("rad", "target minus robot orientation, wrapped to [-pi, pi]"),
        "dx_fine": ("1", "tanh(dx_body / state.fine_position_scale)"),
        "dy_fine": ("1", "tanh(dy_body / state.fine_position_scale)"),
        "dtheta_fine": ("1", "tanh(dtheta / radians(state.fine_orientation_scale_deg))"),
    }
    if name in fixed:
        return fixed[name]
    if name.startswith("obstacle") and "_" in name:
        index, _, key = name[len("obstacle") :].partition("_")
        what = f"the {int(index) + 1}. nearest obstacle within state.sensing_range (else 0)"
        return {
            "dx": ("m", f"robot-frame x of the vector to the surface of {what}"),
            "dy": ("m", f"robot-frame y of the vector to the surface of {what}"),
            "near": ("1", f"proximity 1 - gap / sensing_range of {what}"),
        }.get(key, ("?", "undocumented entry"))
    return "?", "undocumented entry"


def _qualname(obj: object) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


def action_record(action_def: ActionDefinition, env: Any) -> dict[str, Any]:
    """The sidecar's ``action``: the definition, what an action (act_dim,) in [-1, 1] means."""
    kin = env.kinematics
    record: dict[str, Any] = {"class": _qualname(action_def), "dim": action_def.dim}
    if isinstance(action_def, WheelSpeeds):
        record.update(
            names=["wheel1", "wheel2", "wheel3"],
            meaning=(
                "wheel speeds [rad/s] = wheel_limit * sign(a) * |a|^power, a = clip(action, "
                "-1, 1), held for dt; wheel i sits at kinematics.wheel_angles_deg[i]"
            ),
            scale_to_wheel_speeds=float(kin.wheel_limit),
            power=action_def.power,
        )
    elif isinstance(action_def, Heading):
        record.update(
            names=["heading"],
            meaning=(
                "heading phi = pi * clip(action, -1, 1) [rad] in the map frame; the robot moves "
                "step_length m toward it in dt and keeps its orientation (the wheel speeds "
                "realising this may exceed wheel_limit)"
            ),
            step_length_m=action_def.step_length,
        )
    return record


def sidecar(
    cfg: DictConfig,
    run_dir: Path,
    env: Any,
    which: str,
    fmt: str,
    out: Path,
) -> dict[str, Any]:
    """The JSON record of an exported policy: input entries, observation map, action, units,
    the run it came from."""
    state_def: StateDefinition = env.state_def
    offset, scale, low, high = state_def.affine()
    raw_low, raw_high = offset + scale * low, offset + scale * high
    entries = []
    for i, name in enumerate(state_def.names):
        unit, meaning = entry_doc(name)
        entries.append(
            {
                "index": i,
                "name": name,
                "unit": unit,
                "meaning": meaning,
                "raw_low": float(raw_low[i]),
                "raw_high": float(raw_high[i]),
                "offset": float(offset[i]),
                "scale": float(scale[i]),
            }
        )
    kin = env.kinematics
    metrics_path = run_dir / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
    return {
        "format": fmt,
        "file": out.name,
        "policy": which,
        **(
            {"selected_step": metrics["selected_step"]}
            if which == "best" and "selected_step" in metrics
            else {}
        ),
        "input": {
            "name": "state",
            "shape": ["batch", state_def.dim],
            "dtype": "float64" if fmt == "onnx" else "float64 (any float dtype is cast)",
            "entries": entries,
        },
        "output": {
            "name": "action",
            "shape": ["batch", env.action_def.dim],
            "dtype": "float32",
            "range": [-1.0, 1.0],
        },
        "observation": OBSERVATION_MAP,
        "state": {
            "class": _qualname(state_def),
            "config": OmegaConf.to_container(cfg.state, resolve=True),
            "normalize": state_def.normalize,
            "names": list(state_def.names),
            "offset": offset.tolist(),
            "scale": scale.tolist(),
            "low": low.tolist(),
            "high": high.tolist(),
            "raw_low": raw_low.tolist(),
            "raw_high": raw_high.tolist(),
        },
        "action": {
            **action_record(env.action_def, env),
            "config": OmegaConf.to_container(cfg.action, resolve=True),
        },
        "kinematics": {  # wheel/body radius [m], wheel angles [deg], wheel limit [rad/s]
            **cast(dict[str, Any], OmegaConf.to_container(cfg.env.kinematics, resolve=True)),
            "wheel_limit": float(kin.wheel_limit),
        },
        "wheel_limit_rad_s": float(kin.wheel_limit),
        "dt_s": float(env.dt),
        "map_m": [float(env.world.width), float(env.world.height)],
        "units": UNITS,
        "run": {
            "run_dir": str(run_dir.resolve()),
            "config": str(config_file(run_dir).resolve()),
            "code_version": metrics.get("code_version"),
        },
    }


def sidecar_path(out: Path) -> Path:
    """The sidecar of the policy file ``out``: ``out`` plus ``.json``."""
    return out.with_name(out.name + ".json")


def export_policy(run_dir: Path, which: str | None, fmt: str, out: Path | None) -> Path:
    """Write the run's policy as ``fmt`` to ``out`` (default ``RUN_DIR/export/``) and its
    sidecar beside it; returns the policy file's path."""
    if fmt not in FORMATS:
        raise ConfigError(f"--format: must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if not run_dir.is_dir():
        raise ConfigError(f"{run_dir}: no such run folder")
    if not (run_dir / "checkpoints" / "last.pt").is_file():
        raise ConfigError(f"{run_dir}: no checkpoints/last.pt (not a trained run folder)")
    if fmt == "actors" and which is not None:
        raise ConfigError("--policy: not used with --format actors (it writes every actor)")
    cfg = _load_config(run_dir)
    if fmt == "actors":
        return export_actors(run_dir, cfg, out or run_dir / "export" / ACTORS_FILE)
    which = which or shipped_policy(run_dir, cfg)
    if which not in POLICIES:
        raise ConfigError(f"--policy: must be one of {', '.join(POLICIES)}, got {which!r}")
    env, obs_dim, act_dim = _evaluation_env(cfg)
    actor = load_actor(run_dir, cfg, obs_dim, act_dim, which).eval()
    module = ExportedPolicy(actor, env.state_def).eval()
    if out is None:
        out = run_dir / "export" / f"policy_{which}{FORMATS[fmt]}"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    if fmt == "torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # torch >= 2.10 deprecates jit
            torch.jit.script(module).save(str(tmp))
    else:
        try:
            import onnx  # noqa: F401  (the exporter needs it)
        except ImportError:
            raise ConfigError(
                '--format onnx: needs the onnx package (pip install "omniexp[export]")'
            ) from None
        example = torch.zeros(1, obs_dim, dtype=torch.float64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript-based exporter's deprecation notice
            torch.onnx.export(
                module,
                (example,),
                str(tmp),
                dynamo=False,
                opset_version=ONNX_OPSET,
                input_names=["state"],
                output_names=["action"],
                dynamic_axes={"state": {0: "batch"}, "action": {0: "batch"}},
            )
    tmp.replace(out)
    meta = sidecar_path(out)
    meta_tmp = meta.with_name(f".{meta.name}.tmp")
    meta_tmp.write_text(json.dumps(sidecar(cfg, run_dir, env, which, fmt, out), indent=1) + "\n")
    meta_tmp.replace(meta)
    return out


def export_actors(run_dir: Path, cfg: DictConfig, out: Path) -> Path:
    """Write the run's actors (online, target, best) as ``omniexp.evaluate`` reads them from
    a folder without ``checkpoints/last.pt`` (:data:`~omniexp.evaluate.ACTORS_FILE`)."""
    _, obs_dim, act_dim = _evaluation_env(cfg)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(actors_state(run_dir, cfg, obs_dim, act_dim), out)
    return out


def _evaluation_env(cfg: DictConfig) -> tuple[Any, int, int]:
    """The run's evaluation env and its observation and action sizes."""
    env = make_env(cfg, evaluation=True)
    obs_shape, act_shape = env.observation_space.shape, env.action_space.shape
    assert obs_shape is not None and act_shape is not None
    return env, obs_shape[0], act_shape[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.export",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("run_dir", type=Path, help="a trained run folder")
    parser.add_argument(
        "--policy",
        help="best | last | last_target (default: the run's shipped policy; not with "
        "--format actors, which writes every actor)",
    )
    parser.add_argument(
        "--format",
        required=True,
        help="torchscript | onnx | actors (the actors' weights alone, which omniexp.evaluate "
        f"reads from a folder's {ACTORS_FILE} when its checkpoint is gone; no sidecar)",
    )
    parser.add_argument("--out", type=Path, help="output file (default: RUN_DIR/export/...)")
    args = parser.parse_args(argv)
    register_resolvers()
    torch.set_num_threads(1)
    try:
        out = export_policy(args.run_dir, args.policy, args.format, args.out)
    except (ConfigError, CheckpointError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}" if args.format == "actors" else f"wrote {out} and {sidecar_path(out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
