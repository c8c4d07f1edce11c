"""Read run folders (one per training run or sweep job) into one pandas DataFrame.

A run folder is any folder holding ``.hydra/config.yaml`` or ``resolved_config.yaml``. One row
per run folder:

| column          | content                                                              |
|-----------------|----------------------------------------------------------------------|
| ``run``         | folder relative to the given sweep dir (``str``)                     |
| ``path``        | absolute folder (``str``)                                            |
| ``status``      | ``ok``; ``failed`` (status.json says so); ``missing`` (no status.json |
|                 | or no metrics.json); ``damaged`` (a file of the run is unreadable or  |
|                 | malformed: its metrics, curve and path are not used)                 |
| ``error``       | error text (failed, missing), ``<file>: <reason>`` (damaged) or None |
| ``seed``        | the run's ``seed`` (``int``)                                         |
| ``group``       | ordered categorical label: the overrides that differ between groups  |
| ``group_key``   | every grouping override, sorted and joined with ``,``                |
| ``overrides``   | tuple of all overrides as given (``.hydra/overrides.yaml``)          |
| ``ov.<key>``    | value of each grouping override (``str``), e.g. ``ov.reward.k3``     |
| ``cfg.<key>``   | flattened resolved config (lists as tuples), e.g. ``cfg.env.d0``     |
| ``target_deg``  | target orientation ``env.target[2]`` [deg]                           |
| ``<metric>``    | every ``metrics.json`` entry (NaN for runs without metrics)          |
| ``job_wall_time_s`` | status.json's wall time [s]                                      |
| ``curve``       | DataFrame of greedy evaluations (``step`` + metrics) or ``None``     |
| ``curve_source``| ``evaluations.jsonl`` / ``tensorboard`` / ``None``                   |
| ``layout``      | layout.json as a dict or ``None``                                    |
| ``final_path``  | final_path.npy, (T+1, 3) poses (x, y [m], theta [rad]) or ``None``   |

Grouping ignores the seed and bookkeeping overrides (:data:`IGNORED_KEYS`, every ``hydra.*``
or ``hydra/*`` key, and the run's own ``hydra.job.config.override_dirname.exclude_keys``).
"""

from __future__ import annotations

import glob
import json
import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from omniexp.config import OBJECTIVES
from omniexp.ensemble import is_ensemble_folder
from omniexp.runfiles import RUNTIME_KEYS, config_file, flatten_config, read_json

#: Override keys that never distinguish configurations.
IGNORED_KEYS = frozenset({"seed", *RUNTIME_KEYS})
OBJECT_COLUMNS = ("curve", "layout", "final_path", "overrides")


class ReportError(ValueError):
    """Bad report input; the message is one line naming what is wrong."""


class DamagedFile(ValueError):
    """One file of a run folder is unreadable or malformed: ``<file>: <reason>``."""

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"{name}: {reason}")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


def find_run_dirs(root: Path) -> list[Path]:
    """Every folder at or below ``root`` holding ``.hydra/config.yaml`` or a run's own
    ``resolved_config.yaml`` (e.g. the run summaries committed under ``results/``), sorted.
    Ensemble folders (``omniexp.ensemble``: no training of their own) count only as
    ``root`` itself."""
    if (root / ".hydra" / "config.yaml").is_file() or (root / "resolved_config.yaml").is_file():
        return [root]
    found = {p.parent.parent for p in root.rglob(".hydra/config.yaml")}
    found |= {p.parent for p in root.rglob("resolved_config.yaml")}
    return sorted(d for d in found if not is_ensemble_folder(d))


def expand_paths(patterns: Sequence[str]) -> list[Path]:
    """Sweep dirs from paths or glob patterns; raises ReportError for one matching nothing."""
    roots: list[Path] = []
    for pattern in patterns:
        matches = sorted(glob.glob(pattern, recursive=True)) if glob.has_magic(pattern) else []
        paths = [Path(m) for m in matches] or [Path(pattern)]
        for path in paths:
            if not path.exists():
                raise ReportError(f"{pattern}: no such file or directory")
            if not path.is_dir():
                raise ReportError(f"{pattern}: not a directory")
            roots.append(path.resolve())
    return roots


def shown(path: Path) -> Path:
    """``path`` relative to the working directory if it lies inside it, else as it is: how
    the reports print and record run folders, so records do not carry this machine's root."""
    try:
        return path.relative_to(Path.cwd())
    except ValueError:
        return path


def run_folders(patterns: Sequence[str]) -> list[Path]:
    """Every run folder under the paths or glob patterns (:func:`expand_paths`,
    :func:`find_run_dirs`), relative to the working directory where inside it
    (:func:`shown`); raises ReportError if there is none."""
    run_dirs = [shown(d) for root in expand_paths(patterns) for d in find_run_dirs(root)]
    if not run_dirs:
        raise ReportError(f"{' '.join(patterns)}: no run folders")
    return run_dirs


def override_key(override: str) -> str:
    """``+a.b=1`` -> ``a.b``; ``~a`` -> ``a``; ``hydra/launcher=joblib`` -> ``hydra/launcher``."""
    return override.lstrip("+~").split("=", 1)[0]


def override_value(override: str) -> str:
    return override.split("=", 1)[1] if "=" in override else ""


def is_ignored(key: str, extra: Iterable[str] = ()) -> bool:
    """True for the seed, bookkeeping keys, ``hydra.*``/``hydra/*`` and ``extra`` keys."""
    return (
        key in IGNORED_KEYS
        or key in set(extra)
        or key == "hydra"
        or key.startswith(("hydra.", "hydra/"))
    )


def read_config(run_dir: Path) -> dict[str, Any]:
    """The run's config (resolved where possible) as a nested dict: its own
    ``resolved_config.yaml``, else Hydra's ``.hydra/config.yaml``."""
    path = config_file(run_dir)
    try:
        cfg = OmegaConf.load(path)
    except Exception as exc:
        raise DamagedFile(path.relative_to(run_dir).as_posix(), _first_line(exc)) from exc
    try:
        data = OmegaConf.to_container(cfg, resolve=True)
    except Exception:
        from omniexp.config import register_resolvers  # imports Hydra: only when needed

        register_resolvers()
        try:
            data = OmegaConf.to_container(cfg, resolve=True)
        except Exception:  # an interpolation this process cannot resolve: keep it as text
            data = OmegaConf.to_container(cfg, resolve=False)
    return {str(k): v for k, v in data.items()} if isinstance(data, dict) else {}


def read_overrides(run_dir: Path) -> tuple[str, ...]:
    path = run_dir / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return ()
    try:
        data = OmegaConf.to_container(OmegaConf.load(path))
    except Exception as exc:
        raise DamagedFile(".hydra/overrides.yaml", _first_line(exc)) from exc
    if not (isinstance(data, list) and all(isinstance(o, str) for o in data)):
        raise DamagedFile(".hydra/overrides.yaml", "not a list of overrides")
    return tuple(data)


def read_exclude_keys(run_dir: Path) -> tuple[str, ...]:
    """``hydra.job.config.override_dirname.exclude_keys`` from ``.hydra/hydra.yaml``."""
    path = run_dir / ".hydra" / "hydra.yaml"
    if not path.is_file():
        return ()
    cfg = OmegaConf.load(path)
    keys = OmegaConf.select(cfg, "hydra.job.config.override_dirname.exclude_keys", default=[])
    return tuple(str(k) for k in keys or [])


def read_curve(run_dir: Path) -> tuple[pd.DataFrame | None, str | None]:
    """Greedy evaluations: ``evaluations.jsonl``, else TensorBoard ``eval/*`` scalars."""
    path = run_dir / "evaluations.jsonl"
    if path.is_file():
        rows = []
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except ValueError:
                raise DamagedFile(path.name, f"line {number} is not JSON (truncated?)") from None
            if not (isinstance(row, dict) and isinstance(row.get("step"), int)):
                raise DamagedFile(path.name, f"line {number} is not an evaluation with a step")
            rows.append(row)
        if rows:
            return pd.DataFrame(rows).sort_values("step", ignore_index=True), path.name
    tb = run_dir / "tb"
    if tb.is_dir() and any(tb.glob("events.out.tfevents.*")):
        curve = read_tensorboard_evals(tb)
        if curve is not None:
            return curve, "tensorboard"
    return None, None


def read_tensorboard_evals(log_dir: Path) -> pd.DataFrame | None:
    """``eval/<metric>`` scalars of one TensorBoard log dir as a frame (``step`` + metrics)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    acc.Reload()
    series = {
        tag.removeprefix("eval/"): pd.Series(
            {e.step: e.value for e in acc.Scalars(tag)}, dtype=float
        )
        for tag in acc.Tags()["scalars"]
        if tag.startswith("eval/")
    }
    if not series:
        return None
    frame = pd.DataFrame(series).sort_index()
    return frame.rename_axis("step").reset_index()


#: metrics.json keys that must hold a number (or a boolean) when present: the keys a run can
#: return as its objective.
NUMERIC_METRICS = OBJECTIVES


def check_metrics(metrics: dict[str, Any]) -> None:
    """Raise DamagedFile for a numeric metric of ``metrics.json`` that holds anything else."""
    for key in NUMERIC_METRICS:
        value = metrics.get(key)
        if key in metrics and not isinstance(value, int | float):  # bool is an int
            raise DamagedFile("metrics.json", f"{key} must be a number or boolean, got {value!r}")


def read_final_path(run_dir: Path) -> np.ndarray | None:
    """``final_path.npy`` as (T+1, 3) poses; ``None`` if absent; DamagedFile if unreadable."""
    path = run_dir / "final_path.npy"
    if not path.is_file():
        return None
    try:
        poses = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise DamagedFile(path.name, f"unreadable ({_first_line(exc)})") from exc
    if poses.ndim != 2 or poses.shape[1] != 3 or not len(poses):
        raise DamagedFile(path.name, f"must hold (T+1, 3) poses, got shape {poses.shape}")
    return poses


def read_run(run_dir: Path, root: Path) -> dict[str, Any]:
    """One row of the runs frame (see the module docstring), without the group columns.
    A run with a damaged file is a ``damaged`` row naming the file and what is wrong."""
    try:
        return _read_run(run_dir, root)
    except DamagedFile as exc:
        return {
            "run": _relative(run_dir, root),
            "path": str(run_dir),
            "status": "damaged",
            "error": str(exc),
            "seed": None,
            "overrides": (),
            "job_wall_time_s": math.nan,
            "target_deg": None,
            "curve": None,
            "curve_source": None,
            "layout": None,
            "final_path": None,
            "_exclude": (),
        }


def _relative(run_dir: Path, root: Path) -> str:
    return run_dir.relative_to(root).as_posix() if run_dir != root else run_dir.name


def _read_run(run_dir: Path, root: Path) -> dict[str, Any]:
    cfg = read_config(run_dir)
    status = read_json(run_dir / "status.json")
    metrics = read_json(run_dir / "metrics.json")
    if metrics is not None:
        check_metrics(metrics)
    if status is None:
        state, error = "missing", "no status.json (job not finished or killed)"
    elif status.get("status") != "ok":
        state, error = "failed", str(status.get("error") or "failed without an error message")
    elif metrics is None:
        state, error = "missing", "status ok but no metrics.json"
    else:
        state, error = "ok", None
    row: dict[str, Any] = {
        "run": _relative(run_dir, root),
        "path": str(run_dir),
        "status": state,
        "error": error,
        "seed": cfg.get("seed"),
        "overrides": read_overrides(run_dir),
        "job_wall_time_s": (status or {}).get("wall_time_s", math.nan),
    }
    flat = flatten_config(cfg)
    row.update({f"cfg.{k}": v for k, v in flat.items()})
    target = flat.get("env.target")
    row["target_deg"] = float(target[2]) if isinstance(target, tuple) and len(target) > 2 else None
    if metrics is not None:
        row.update({k: v for k, v in metrics.items() if k not in row})
    row["curve"], row["curve_source"] = read_curve(run_dir)
    row["layout"] = read_json(run_dir / "layout.json")
    row["final_path"] = read_final_path(run_dir)
    try:
        row["_exclude"] = read_exclude_keys(run_dir)
    except Exception as exc:
        raise DamagedFile(".hydra/hydra.yaml", _first_line(exc)) from exc
    return row


def natural_key(value: str) -> tuple[int, float, str]:
    """Sort numbers numerically, then text."""
    try:
        return (0, float(value), "")
    except ValueError:
        return (1, 0.0, value)


def add_groups(runs: pd.DataFrame, ignore: Iterable[str] = ()) -> pd.DataFrame:
    """Add ``ov.*``, ``group_key`` and ``group`` columns from each run's overrides.

    ``group`` shows only the overrides that differ between groups (in command-line order);
    ``all`` when every run shares the same overrides. Runs with the same overrides whose
    resolved configs differ (a preset changed between them) are told apart by the config
    values that differ (:func:`_split_by_config`).
    """
    ignore = tuple(ignore)
    parsed: list[dict[str, str]] = []
    for overrides, exclude in zip(runs["overrides"], runs["_exclude"], strict=True):
        keep = [o for o in overrides if not is_ignored(override_key(o), (*ignore, *exclude))]
        parsed.append({override_key(o): override_value(o) for o in keep})
    _split_by_config(runs, parsed, ignore)
    # A damaged run's overrides are unknown: they neither vary nor are common.
    sound = [p for p, s in zip(parsed, runs["status"], strict=True) if s != "damaged"] or [{}]
    order = list(dict.fromkeys(k for p in sound for k in p))
    varying = [k for k in order if len({p.get(k) for p in sound}) > 1]
    runs = runs.copy()
    for key in order:
        runs[f"ov.{key}"] = [p.get(key) for p in parsed]
    runs["group_key"] = [",".join(f"{k}={v}" for k, v in sorted(p.items())) for p in parsed]
    labels = [
        "damaged"
        if state == "damaged"
        else ",".join(f"{k}={p[k]}" for k in varying if k in p) or ("base" if varying else "all")
        for p, state in zip(parsed, runs["status"], strict=True)
    ]
    sort_of = {
        label: tuple(natural_key(p.get(k, "")) for k in varying)
        for label, p in zip(labels, parsed, strict=True)
    }
    categories = sorted(dict.fromkeys(labels), key=lambda label: sort_of[label])
    runs["group"] = pd.Categorical(labels, categories=categories, ordered=True)
    runs.attrs["varying"] = varying
    runs.attrs["common"] = [f"{k}={sound[0][k]}" for k in order if k not in varying]
    return runs.drop(columns="_exclude")


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _split_by_config(runs: pd.DataFrame, parsed: list[dict[str, str]], ignore: tuple) -> None:
    """Runs with the same overrides but different resolved configs (a preset changed between
    them) are not one group: add to each such run's ``parsed`` overrides the config leaves
    that differ among them (leaves some of them lack are not compared: keys added later)."""
    same: dict[tuple, list[int]] = {}
    for i, (p, state) in enumerate(zip(parsed, runs["status"], strict=True)):
        if state != "damaged":
            same.setdefault(tuple(sorted(p.items())), []).append(i)
    columns = [c for c in runs.columns if c.startswith("cfg.")]
    for rows in same.values():
        if len(rows) < 2:
            continue
        for column in columns:
            key = column.removeprefix("cfg.")
            values = [runs[column].iloc[i] for i in rows]
            if is_ignored(key, ignore) or any(_missing(v) for v in values):
                continue
            if len({repr(v) for v in values}) > 1:
                for i, value in zip(rows, values, strict=True):
                    parsed[i][key] = str(list(value)) if isinstance(value, tuple) else str(value)


def runs_under(roots: Sequence[Path]) -> list[tuple[Path, list[Path]]]:
    """(root, its run folders) for each distinct root, in order.

    Raises:
        ReportError: a root holds no run folder.
    """
    found = []
    for root in dict.fromkeys(roots):
        run_dirs = find_run_dirs(root)
        if not run_dirs:
            raise ReportError(
                f"{root}: no run folders (folders with .hydra/config.yaml or resolved_config.yaml)"
            )
        found.append((root, run_dirs))
    return found


def load_runs(paths: Sequence[str | Path], ignore: Iterable[str] = ()) -> pd.DataFrame:
    """All run folders under ``paths`` (dirs or glob patterns) as one frame, one row per run.

    Raises:
        ReportError: a path does not exist or holds no run folder.
    """
    roots = expand_paths([str(p) for p in paths])
    rows: list[dict[str, Any]] = []
    for root, run_dirs in runs_under(roots):
        prefix = f"{root.name}/" if len(roots) > 1 else ""
        for run_dir in run_dirs:
            row = read_run(run_dir, root)
            row["run"] = prefix + row["run"]
            rows.append(row)
    runs = pd.DataFrame(rows)
    runs = add_groups(runs, ignore)
    return runs.sort_values(["group", "seed"], kind="stable", ignore_index=True)


def slug(text: str, limit: int = 80) -> str:
    """A file-name-safe version of a group label."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", text)[:limit].strip("_") or "run"
