"""The ablation table (``--format ablation``): one row per step of ``conf/ablation/``.

Every run of an ablation step carries ``ablation: {step, name, change}`` in its
``.hydra/config.yaml`` (the step's option sets it), so rows come from the runs' own configs,
not from folder names. Per step: n runs (failed and missing runs count in n: they are neither
successes nor collision-free), final position and orientation error over the successful runs
(mean with the 95% bootstrap CI of :func:`omniexp.report.stats.summarize`), success and
collision-free counts, the env steps and wall time to the first successful greedy evaluation,
the wall time per run, and the change of the mean position error against the previous step.
When overrides other than ``ablation`` vary between runs (pooled sweeps), one table per
combination of them (a *family*) is written.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from omniexp.report.load import ReportError
from omniexp.report.stats import summarize
from omniexp.report.tables import fmt, markdown_table
from omniexp.train.selection import selection_score

STEP, NAME, CHANGE = "cfg.ablation.step", "cfg.ablation.name", "cfg.ablation.change"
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
    for (family, step), frame in runs.groupby(["family", "ablation_step"], sort=True):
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
            "change": _join(frame[CHANGE]) if CHANGE in frame else "",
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
        "Each step adds one change to the previous one (conf/ablation/). n counts every run "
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
