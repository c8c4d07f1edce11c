"""The ablation table (``--format ablation``): one row per step of ``conf/ablation/``.

Every run of an ablation step carries ``ablation: {step, name}`` in its ``.hydra/config.yaml``
(the step's option sets it), so rows come from the runs' own configs, not from folder names.
Each row's *change* is computed, not written down: :func:`change_label` of the differences
between the resolved configs of the row and the previous row (:func:`step_configs`). Per
step: n runs (failed and missing runs count in n: they are neither successes nor
collision-free), final position and orientation error over the successful runs
(mean with the 95% bootstrap CI of :func:`omniexp.report.stats.summarize`), success and
collision-free counts, the env steps and wall time to the first successful greedy evaluation,
the wall time per run, and the change of the mean position error against the previous step.
When overrides other than ``ablation`` vary between runs (pooled sweeps), one table per
combination of them (a *family*) is written.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from omniexp.report.load import ReportError
from omniexp.report.stats import summarize
from omniexp.report.tables import fmt, markdown_table
from omniexp.runfiles import ADDED_KEYS, RUNTIME_KEYS
from omniexp.train.selection import selection_score

STEP, NAME = "cfg.ablation.step", "cfg.ablation.name"
#: The override that selects a step (left out of the family label).
OVERRIDE = "ablation"
#: Columns of ``ablation.csv`` (and of the frame :func:`ablation_table` returns).
COLUMNS = (
    "family",
    "step",
    "name",
    "change",
    "n",
    "ok",
    "failed",
    "missing",
    "budget_steps",
    "position_error_mean",
    "position_error_ci_low",
    "position_error_ci_high",
    "position_error_delta",
    "orientation_error_mean",
    "orientation_error_ci_low",
    "orientation_error_ci_high",
    "success",
    "collision_free",
    "seeds_ever_succeeded",
    "first_success_step_median",
    "best_evaluation_error_mean",
    "first_success_wall_time_s_median",
    "wall_time_s_median",
)
NONE = "—"  # no seed ever succeeded
#: Config keys that describe the run, not the step: the seed and the ablation metadata.
NOT_A_CHANGE = ("seed", "ablation")
_ABSENT = object()
TARGET = "._target_"


def _describes_the_step(key: str) -> bool:
    return key not in RUNTIME_KEYS and key.split(".")[0] not in NOT_A_CHANGE


def _show(value: Any) -> str:
    """A value as a Hydra override writes it."""
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple | list):
        return "[" + ",".join(_show(v) for v in value) + "]"
    return str(value)


def change_label(previous: Mapping[str, Any], current: Mapping[str, Any]) -> str:
    """What ``current`` changes against ``previous`` (flattened configs, ``{"a.b": value}``),
    in override syntax, sorted by key; ``""`` if nothing.

    - ``key=value`` for a changed value, ``+key=value`` / ``~key`` for an added / removed one;
    - an object whose ``_target_`` changed is ``node=Class`` (``agent=TD3``), and objects added
      to or removed from a collection are ``parent[+name,-name]``
      (``termination.rules[+pose_reached,-distance_increase]``); keys that exist on one side
      only because of such a swap (the new class's arguments, the new option's coefficients
      in the same top-level group) are not listed;
    - an object's argument that changes exactly as a plain option does (an interpolation such
      as ``${reward.k_logd}``) is listed once, as the option.

    The seed, the ablation metadata and :data:`omniexp.runfiles.RUNTIME_KEYS` are ignored, and
    a key that one side's code did not have yet (:data:`omniexp.runfiles.ADDED_KEYS`) counts
    as off there.
    """
    prev = {k: v for k, v in previous.items() if _describes_the_step(k)}
    cur = {k: v for k, v in current.items() if _describes_the_step(k)}
    for key, off in ADDED_KEYS.items():  # a run recorded before the key existed had it off
        if (key in prev) != (key in cur):
            prev.setdefault(key, off)
            cur.setdefault(key, off)
    diff = [k for k in sorted(prev.keys() | cur.keys()) if not _same(prev, cur, k)]
    objects = {k[: -len(TARGET)] for k in prev.keys() | cur.keys() if k.endswith(TARGET)}
    swapped = sorted(p for p in objects if not _same(prev, cur, p + TARGET))
    rebuilt_groups = {p.split(".")[0] for p in swapped}

    def in_object(key: str, among: Any) -> bool:
        return any(key.startswith(p + ".") for p in among)

    plain = [(prev.get(k, _ABSENT), cur.get(k, _ABSENT)) for k in diff if not in_object(k, objects)]
    tokens: dict[str, str] = {}
    collections: dict[str, list[str]] = {}
    for node in swapped:
        if node + TARGET in prev and node + TARGET in cur:
            tokens[node] = f"{node}={str(cur[node + TARGET]).rsplit('.', 1)[-1]}"
        else:
            parent, _, name = node.rpartition(".")
            collections.setdefault(parent, []).append(("+" if node + TARGET in cur else "-") + name)
    for parent, names in collections.items():
        tokens[parent] = f"{parent}[{','.join(sorted(names))}]"
    for key in diff:
        one_sided = (key in prev) != (key in cur)
        if one_sided and (in_object(key, swapped) or key.split(".")[0] in rebuilt_groups):
            continue  # part of a swap
        if in_object(key, swapped) and key.endswith(TARGET):
            continue
        change = (prev.get(key, _ABSENT), cur.get(key, _ABSENT))
        if in_object(key, objects) and any(_pair_equal(change, p) for p in plain):
            continue  # an argument copying a listed option
        if key not in cur:
            tokens[key] = f"~{key}"
        else:
            tokens[key] = ("+" if key not in prev else "") + f"{key}={_show(cur[key])}"
    return " ".join(tokens[k] for k in sorted(tokens))


def _same(a: Mapping[str, Any], b: Mapping[str, Any], key: str) -> bool:
    return _pair_equal((a.get(key, _ABSENT),), (b.get(key, _ABSENT),))


def _pair_equal(x: tuple[Any, ...], y: tuple[Any, ...]) -> bool:
    return len(x) == len(y) and all(
        u is v or (u is not _ABSENT and v is not _ABSENT and bool(u == v))
        for u, v in zip(x, y, strict=True)
    )


def step_configs(runs: pd.DataFrame) -> dict[str, Any]:
    """The flattened config the runs of one step share: every ``cfg.*`` key with one value in
    all of them (keys that vary between the runs, e.g. the seed, left out)."""
    shared: dict[str, Any] = {}
    for column in (c for c in runs.columns if c.startswith("cfg.")):
        values = [v for v in runs[column] if not _missing(v)]
        if len(values) == len(runs) and all(_pair_equal((v,), (values[0],)) for v in values):
            shared[column.removeprefix("cfg.")] = values[0]
    return shared


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def steps_of(runs: pd.DataFrame) -> pd.Series:
    """Each run's ablation step (``int``).

    Raises:
        ReportError: a run has no ``ablation.step`` in its config (not an ablation run).
    """
    steps = runs[STEP] if STEP in runs.columns else pd.Series(np.nan, index=runs.index)
    missing = runs.loc[steps.isna(), "run"]
    if len(missing):
        raise ReportError(
            f"--format ablation: {len(missing)} of {len(runs)} runs have no ablation metadata "
            f"(ablation.step in .hydra/config.yaml), e.g. {missing.iloc[0]}; "
            "run the steps with ablation=<step> (conf/ablation/)"
        )
    return steps.astype(int)


def families(runs: pd.DataFrame) -> pd.Series:
    """Per run, the overrides other than ``ablation`` that vary between runs ("" if none)."""
    keys = [k for k in runs.attrs.get("varying", []) if k != OVERRIDE and f"ov.{k}" in runs]
    return pd.Series(
        [
            ",".join(f"{k}={row[f'ov.{k}']}" for k in keys if pd.notna(row[f"ov.{k}"]))
            for _, row in runs.iterrows()
        ],
        index=runs.index,
        dtype=object,
    )


def _flag(curve: pd.DataFrame, name: str) -> pd.Series:
    if name not in curve:
        return pd.Series(False, index=curve.index)
    return curve[name].fillna(0).astype(float) > 0.5


def first_success_step(curve: pd.DataFrame | None, d0: float) -> float:
    """The first evaluation step whose greedy episode is a success (final position error
    <= d0, no collision, not out of the map: the rule of ``success``); NaN if none."""
    if curve is None or "final_position_error" not in curve or not math.isfinite(d0):
        return math.nan
    hit = (curve["final_position_error"].astype(float) <= d0) & ~(
        _flag(curve, "collision") | _flag(curve, "out_of_map")
    )
    return float(curve.loc[hit, "step"].min()) if hit.any() else math.nan


def best_evaluation_error(curve: pd.DataFrame | None) -> float:
    """Final position error [m] of the run's best greedy evaluation on the way (the one
    ``trainer.final_policy=best`` would report: :func:`selection_score`); NaN if none."""
    if curve is None or "final_position_error" not in curve or curve.empty:
        return math.nan
    evals = pd.DataFrame(
        {
            "final_position_error": curve["final_position_error"].astype(float),
            "orientation_error_deg": _floats(curve, "orientation_error_deg").fillna(0.0),
            "collision": _flag(curve, "collision"),
            "out_of_map": _flag(curve, "out_of_map"),
        }
    )
    scores = evals.apply(selection_score, axis=1)
    if not np.isfinite(scores).any():
        return math.nan
    return float(evals.loc[scores.idxmin(), "final_position_error"])


def _floats(frame: pd.DataFrame, column: str) -> pd.Series:
    """``frame[column]`` as floats; NaN where the column is absent."""
    if column not in frame:
        return pd.Series(np.nan, index=frame.index, dtype=float)
    return frame[column].astype(float)


def _wall_times(ok: pd.DataFrame) -> pd.Series:
    """metrics.json ``wall_time_s`` (training, summed over resumes), else status.json's."""
    return _floats(ok, "wall_time_s").fillna(_floats(ok, "job_wall_time_s"))


def _env_steps(ok: pd.DataFrame) -> pd.Series:
    """metrics.json ``env_steps``, else the budget ``trainer.total_steps``."""
    return _floats(ok, "env_steps").fillna(_floats(ok, "cfg.trainer.total_steps"))


def _count(frame: pd.DataFrame, column: str, value: bool) -> int:
    if column not in frame:
        return 0
    return int(frame[column].map(lambda v: isinstance(v, bool | np.bool_) and v == value).sum())


def _join(values: pd.Series) -> str:
    return " / ".join(str(v) for v in dict.fromkeys(values.dropna()))


def ablation_table(runs: pd.DataFrame, n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """One row per (family, step), in step order; the columns are :data:`COLUMNS`.

    Raises:
        ReportError: a run without ablation metadata.
    """
    runs = runs.assign(ablation_step=steps_of(runs), family=families(runs))
    ok_runs = runs[runs["status"] == "ok"]
    metrics = [m for m in ("final_position_error", "orientation_error_deg") if m in runs]
    summary = summarize(
        runs, metrics, by=["family", "ablation_step"], n_resamples=n_resamples, seed=seed
    )
    stats = summary.set_index(["family", "ablation_step", "metric"])
    rows = []
    configs: dict[tuple[str, int], dict[str, Any]] = {}
    for (family, step), frame in runs.groupby(["family", "ablation_step"], sort=True):
        configs[(family, int(step))] = step_configs(frame)
        ok = ok_runs.loc[ok_runs.index.intersection(frame.index)]
        first = pd.Series(
            [
                first_success_step(c, d)
                for c, d in zip(ok["curve"], _floats(ok, "cfg.env.d0"), strict=True)
            ],
            index=ok.index,
            dtype=float,
        )
        best = pd.Series(
            [best_evaluation_error(c) for c in ok["curve"]], index=ok.index, dtype=float
        )
        wall = _wall_times(ok)
        to_first = wall * first / _env_steps(ok)
        row: dict[str, object] = {
            "family": family,
            "step": int(step),
            "name": _join(frame[NAME]) if NAME in frame else "",
            "change": "",  # below, against the previous row
            "n": len(frame),
            "ok": len(ok),
            "failed": int((frame["status"] == "failed").sum()),
            "missing": int((frame["status"] == "missing").sum()),
            "budget_steps": _join(frame["cfg.trainer.total_steps"])
            if "cfg.trainer.total_steps" in frame
            else "",
            "success": _count(ok, "success", True),
            "collision_free": _count(ok, "collision", False),
            "seeds_ever_succeeded": int(first.notna().sum()),
            "first_success_step_median": first.median(),
            "best_evaluation_error_mean": best.mean(),
            "first_success_wall_time_s_median": to_first.median(),
            "wall_time_s_median": wall.median(),
        }
        for metric, prefix in (
            ("final_position_error", "position_error"),
            ("orientation_error_deg", "orientation_error"),
        ):
            key = (family, step, metric)
            found = key in stats.index
            row[f"{prefix}_mean"] = stats.loc[key, "mean"] if found else math.nan
            row[f"{prefix}_ci_low"] = stats.loc[key, "mean_ci_low"] if found else math.nan
            row[f"{prefix}_ci_high"] = stats.loc[key, "mean_ci_high"] if found else math.nan
        rows.append(row)
    table = pd.DataFrame(rows, columns=[c for c in COLUMNS if c != "position_error_delta"])
    table = table.sort_values(["family", "step"], kind="stable", ignore_index=True)
    previous: dict[str, Any] | None = None
    for i, (family, step, name) in enumerate(
        table[["family", "step", "name"]].itertuples(index=False)
    ):
        first = i == 0 or table["family"].iloc[i - 1] != family
        current = configs[(family, int(step))]
        label = name if first or previous is None else change_label(previous, current)
        table.loc[i, "change"] = label
        previous = current
    delta = table.groupby("family", sort=False)["position_error_mean"].diff()
    table.insert(COLUMNS.index("position_error_delta"), "position_error_delta", delta)
    return table


def _mean_ci(mean: float, low: float, high: float) -> str:
    if math.isnan(mean):
        return "–"
    return fmt(mean) + ("" if math.isnan(low) else f" [{fmt(low)}, {fmt(high)}]")


def _delta(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:+.4g}"


def _n(row: pd.Series) -> str:
    bad = [f"{row[s]} {s}" for s in ("failed", "missing") if row[s]]
    return f"{row['n']}" + (f" ({', '.join(bad)})" if bad else "")


def _steps(value: float) -> str:
    return NONE if math.isnan(value) else f"{value:.0f}"


def _seconds(value: float, approx: bool = False) -> str:
    if math.isnan(value):
        return NONE if approx else "–"
    return ("≈" if approx else "") + fmt(float(value))


def ablation_markdown(table: pd.DataFrame) -> str:
    """The table(s) as Markdown, one per family, plus how each column is computed."""
    parts = []
    for family, frame in table.groupby("family", sort=True):
        cells = pd.DataFrame(
            {
                "step": frame["step"].astype(str),
                "change": frame["change"],
                "n": [_n(r) for _, r in frame.iterrows()],
                "final position error [m], mean [95% CI]": [
                    _mean_ci(*v)
                    for v in frame[
                        ["position_error_mean", "position_error_ci_low", "position_error_ci_high"]
                    ].itertuples(index=False)
                ],
                "Δ mean vs previous [m]": frame["position_error_delta"].map(_delta),
                "orientation error [°], mean [95% CI]": [
                    _mean_ci(*v)
                    for v in frame[
                        [
                            "orientation_error_mean",
                            "orientation_error_ci_low",
                            "orientation_error_ci_high",
                        ]
                    ].itertuples(index=False)
                ],
                "best evaluation on the way [m], mean": frame["best_evaluation_error_mean"].map(
                    lambda v: "–" if not math.isfinite(v) else f"{v:.4g}"
                ),
                "success": [f"{r.success}/{r.n}" for r in frame.itertuples()],
                "collision-free": [f"{r.collision_free}/{r.n}" for r in frame.itertuples()],
                "env steps to first success, median (seeds)": [
                    _steps(r.first_success_step_median) + f" ({r.seeds_ever_succeeded}/{r.n})"
                    for r in frame.itertuples()
                ],
                "wall time to first success [s], median": frame[
                    "first_success_wall_time_s_median"
                ].map(lambda v: _seconds(v, approx=True)),
                "wall time per run [s], median": frame["wall_time_s_median"].map(_seconds),
            }
        )
        title = "### Ablation" + (f" ({family})" if family else "")
        budgets = sorted(set(frame["budget_steps"].astype(str)) - {""})
        note = (
            f"Budget: {budgets[0]} env steps per run."
            if len(budgets) == 1
            else f"Budgets differ between rows: {', '.join(budgets)} env steps."
        )
        parts.append(f"{title}\n\n{markdown_table(cells)}\n\n{note}")
    parts.append(
        "Each step adds one change to the previous one (conf/ablation/); the change column is "
        "computed from the runs' resolved configs against the previous row's (an object "
        "swapped is node=Class, objects added to / removed from a collection parent[+a,-b]; "
        "the first row shows its step's name). n counts every run "
        "of the step; failed and missing runs are neither successes nor collision-free and "
        "have no error. Errors: the final greedy evaluation of the successful runs, mean over "
        "seeds with a 95% percentile bootstrap CI. First success: the first greedy evaluation "
        "(evaluations.jsonl) with final position error <= d0, no collision and inside the map "
        "(the success rule); the median over the seeds that ever succeeded, (k/n) of them, "
        f"{NONE} if none; its wall time is estimated as wall time x step / env steps. Wall "
        "time: metrics.json wall_time_s (with the population launcher, the population's). Best "
        "evaluation on the way: the position error of each run's best greedy evaluation "
        "(score: position error [m] + orientation error [deg] / 100, crashes excluded; what "
        "trainer.final_policy=best reports), mean over seeds."
    )
    return "\n\n".join(parts)
