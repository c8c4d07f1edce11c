"""``python -m omniexp.report.buffer RUN...``: what a run's replay buffer holds.

Per run (its ``checkpoints/last.pt``), the share of stored transitions whose target lies
behind one of the sensed nearest obstacles: the straight segment from the robot to the
target passes through that obstacle's disc grown by the robot's radius. The state senses
the vector to an obstacle's nearest surface point, not its radius. The disc is therefore
placed behind that point with the radius ``--radius`` (1.0 m, the middle of the paper's
1.5-2.5 m diameters). That makes it a proxy, good for comparing runs of one state
definition. Relabelled copies (``agent.her``) count like real transitions; they are most of
the buffer. Needs ``state=goal_obstacles`` (the state's own readings, un-normalised).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from omniexp.build import make_env
from omniexp.env.states import GoalObstaclesState
from omniexp.errors import USER_ERRORS
from omniexp.report.load import ReportError, run_folders


def behind_sensed_obstacle(
    raw: np.ndarray,
    names: Sequence[str],
    sensing_range: float,
    robot_radius: float,
    radius: float = 1.0,
) -> np.ndarray:
    """Whether each raw (un-normalised) goal-obstacle state (N, dim), entries as ``names``,
    has its target behind a sensed obstacle of radius ``radius`` [m]; bool (N,)."""
    col = {k: i for i, k in enumerate(names)}
    goal = raw[:, [col["dx_body"], col["dy_body"]]]
    dist = np.hypot(goal[:, 0], goal[:, 1])
    blocked = np.zeros(len(raw), dtype=bool)
    i = 0
    while f"obstacle{i}_dx" in col:
        to_surface = raw[:, [col[f"obstacle{i}_dx"], col[f"obstacle{i}_dy"]]]
        near = raw[:, col[f"obstacle{i}_near"]]
        gap = (1.0 - near) * sensing_range
        unit = to_surface / np.maximum(np.hypot(*to_surface.T), 1e-9)[:, None]
        centre = unit * (gap + robot_radius + radius)[:, None]
        t = np.clip((centre * goal).sum(1) / np.maximum(dist**2, 1e-12), 0.0, 1.0)
        miss = np.hypot(*(goal * t[:, None] - centre).T)
        blocked |= (near > 0) & (miss < radius + robot_radius) & (dist > gap + robot_radius)
        i += 1
    return blocked


def buffer_blocked_share(run_dir: Path, radius: float = 1.0) -> tuple[int, float]:
    """(transitions, share with the target behind a sensed obstacle) of ``run_dir``'s buffer."""
    import torch

    if not (run_dir / "resolved_config.yaml").is_file():
        raise ReportError(f"{run_dir}: no resolved_config.yaml")
    ckpt = run_dir / "checkpoints" / "last.pt"
    if not ckpt.is_file():
        raise ReportError(f"{ckpt}: no checkpoint (the buffer is kept only there)")
    cfg = OmegaConf.load(run_dir / "resolved_config.yaml")
    assert isinstance(cfg, DictConfig)
    env = make_env(cfg, evaluation=True)
    state = env.state_def
    if not isinstance(state, GoalObstaclesState):
        raise ReportError(f"{run_dir}: state {type(state).__name__} senses no obstacles")
    names = list(state.names)
    offset, scale, _, _ = state.affine()
    buffer = torch.load(ckpt, weights_only=False, map_location="cpu")["buffer"]
    raw = np.asarray(buffer["obs"], dtype=float) * scale + offset
    blocked = behind_sensed_obstacle(
        raw, names, state.sensing_range, float(env.world.robot_radius), radius
    )
    return len(raw), float(blocked.mean()) if len(raw) else float("nan")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.buffer",
        description="The share of a run's replay transitions with the target behind an obstacle.",
    )
    parser.add_argument("paths", nargs="+", help="run folders (with checkpoints/last.pt)")
    parser.add_argument("--radius", type=float, default=1.0, help="obstacle radius [m] (1.0)")
    args = parser.parse_args(argv)
    try:
        if not args.radius > 0:
            raise ReportError(f"--radius: must be > 0, got {args.radius}")
        run_dirs = run_folders(args.paths)
        rows = [(d, *buffer_blocked_share(d, args.radius)) for d in run_dirs]
    except (ReportError, *USER_ERRORS) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("| run | transitions | target behind a sensed obstacle |")
    print("|---|---:|---:|")
    for d, n, share in rows:
        print(f"| {d} | {n} | {share:.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
