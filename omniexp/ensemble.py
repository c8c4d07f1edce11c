"""Several trained runs as one controller: an ensemble folder.

``python -m omniexp.ensemble OUT_DIR RUN_DIR... [--policy best|last|last_target]``

Writes the new folder ``OUT_DIR`` with :data:`ENSEMBLE_FILE` (the member run folders,
relative to ``OUT_DIR``, and the policy each contributes; default: each run's shipped one)
and a copy of the first member's ``resolved_config.yaml``, so that ``python -m
omniexp.evaluate OUT_DIR ...`` judges the ensemble on any episodes like a run folder, and
the report's commands (``report.compare``, ``report.failures``, ...) read its evaluation
files like a run's. At each step the members' actors propose their actions and the
proposal their critics rate highest on average is taken
(:class:`omniexp.agents.search.CriticVote`); members are deterministic actors (TD3 / DDPG)
with their critics (``checkpoints/last.pt``, or an ``actors.pt`` exported since 2026-12-21).

All members must observe and act alike: the same ``state`` and ``action`` configs (what the
actors read and write). An existing ``OUT_DIR`` is refused, so nothing is overwritten.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from omniexp.errors import ConfigError
from omniexp.runfiles import config_file

ENSEMBLE_FILE = "ensemble.json"
ENSEMBLE_FORMAT = "omniexp-ensemble-1"
#: Config groups the members must share: what their actors observe and how they act.
SHARED = ("state", "action")


def is_ensemble_folder(path: Path) -> bool:
    return (path / ENSEMBLE_FILE).is_file()


def read_ensemble(folder: Path) -> tuple[list[Path], str | None]:
    """(the member run folders, the policy each contributes or None for its shipped one)."""
    path = folder / ENSEMBLE_FILE
    try:
        record = json.loads(path.read_text())
        if record.get("format") != ENSEMBLE_FORMAT:
            raise ValueError(f"not {ENSEMBLE_FORMAT}")
        members = [Path(os.path.normpath(folder / str(m))) for m in record["members"]]
        policy = record.get("policy")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: not an ensemble file ({exc})") from None
    missing = [str(m) for m in members if not config_file(m).is_file()]
    if missing:
        raise ConfigError(f"{path}: member {missing[0]} has no resolved_config.yaml")
    return members, None if policy is None else str(policy)


def _member_config(run_dir: Path) -> dict[str, Any]:
    path = config_file(run_dir)
    if not path.is_file():
        raise ConfigError(f"{run_dir}: no resolved_config.yaml (a run folder)")
    config = OmegaConf.to_container(OmegaConf.load(path))
    if not isinstance(config, dict) or any(group not in config for group in SHARED):
        raise ConfigError(f"{path}: not a composed omniexp config (needs state and action)")
    return {str(key): value for key, value in config.items()}


def write_ensemble(out_dir: Path, run_dirs: list[Path], policy: str | None) -> Path:
    """Create the ensemble folder ``out_dir`` of ``run_dirs`` (see the module docstring)."""
    from omniexp.evaluate import POLICIES  # evaluate reads ensemble folders: imported late

    if len(run_dirs) < 2:
        raise ConfigError(f"RUN_DIR: an ensemble needs >= 2 runs, got {len(run_dirs)}")
    if policy is not None and policy not in POLICIES:
        raise ConfigError(f"--policy: must be one of {', '.join(POLICIES)}, got {policy!r}")
    if out_dir.exists():
        raise ConfigError(f"OUT_DIR: {out_dir} exists; choose a new folder")
    configs = [_member_config(run_dir) for run_dir in run_dirs]
    for run_dir, config in zip(run_dirs[1:], configs[1:], strict=True):
        for group in SHARED:
            if config[group] != configs[0][group]:
                raise ConfigError(
                    f"{run_dir}: its {group} config differs from {run_dirs[0]}'s; the members "
                    "of an ensemble observe and act alike"
                )
    out_dir.mkdir(parents=True)
    shutil.copyfile(config_file(run_dirs[0]), out_dir / "resolved_config.yaml")
    record = {
        "format": ENSEMBLE_FORMAT,
        "members": [os.path.relpath(run_dir.resolve(), out_dir.resolve()) for run_dir in run_dirs],
        "policy": policy,
        "vote": "the proposal with the highest mean rating by the members' critics",
    }
    (out_dir / ENSEMBLE_FILE).write_text(json.dumps(record, indent=1) + "\n")
    return out_dir


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.ensemble",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("out_dir", type=Path, help="the ensemble folder to create")
    parser.add_argument("run_dirs", type=Path, nargs="*", help="its member run folders")
    parser.add_argument(
        "--policy", help="best | last | last_target of every member (default: each one's shipped)"
    )
    args = parser.parse_args(argv)
    try:
        folder = write_ensemble(args.out_dir, list(args.run_dirs), args.policy)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{folder}: an ensemble of {len(args.run_dirs)} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
