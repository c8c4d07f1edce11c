"""Across-seed statistics: n, mean, std, IQM and stratified-bootstrap 95% CIs.

Seeds are the unit of replication (as in rliable, Agarwal et al. 2021): each run contributes
one number per metric (its final greedy evaluation). Intervals are percentile bootstrap CIs
from :func:`scipy.stats.bootstrap`; with strata (e.g. tasks or target orientations), seeds are
resampled within each stratum independently — scipy's multi-sample bootstrap, which is
rliable's ``StratifiedBootstrap``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from scipy import stats

#: Metrics reported as rates (fraction of seeds) rather than values.
RATE_METRICS = frozenset({"success", "collision", "out_of_map", "terminated", "resumed"})

Statistic = Callable[..., np.ndarray]


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50 % (``trim_mean(x, 0.25)``)."""
    return np.asarray(stats.trim_mean(x, 0.25, axis=axis))


def mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.asarray(np.mean(x, axis=axis))


STATISTICS: dict[str, Statistic] = {"mean": mean, "iqm": iqm}


def bootstrap_ci(
    strata: Sequence[np.ndarray],
    statistic: str = "mean",
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap CI of ``statistic`` over the pooled strata, resampling within each.

    ``strata``: one 1-D array of per-seed values per stratum. A stratum with one seed resamples
    to itself, so it enters as a constant. Returns (nan, nan) when no stratum has two seeds.
    """
    func = STATISTICS[statistic]
    arrays = [np.asarray(s, dtype=float).ravel() for s in strata if len(s)]
    varied = tuple(a for a in arrays if a.size > 1)
    fixed = np.concatenate([a for a in arrays if a.size == 1] or [np.empty(0)])
    if not varied:
        return (float("nan"), float("nan"))

    def pooled(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        batch = samples[0].shape[:-1]
        const = np.broadcast_to(fixed, (*batch, fixed.size))
        return func(np.concatenate([*samples, const], axis=-1), axis=-1)

    result = stats.bootstrap(
        varied,
        pooled,
        n_resamples=n_resamples,
        confidence_level=confidence,
        method="percentile",
        vectorized=True,
        paired=False,
        rng=np.random.default_rng(seed),
    )
    ci = result.confidence_interval
    return (float(ci.low), float(ci.high))


def is_rate(name: str, values: pd.Series) -> bool:
    """Boolean metrics (``success``, ``collision`` …) are summarised as rates."""
    present = values.dropna()
    return name in RATE_METRICS or (
        len(present) > 0 and all(isinstance(v, bool | np.bool_) for v in present)
    )


def numeric_values(runs: pd.DataFrame, metric: str) -> pd.Series:
    """``metric`` of the successful runs as floats (booleans as 0/1).

    Raises:
        ValueError: the column is missing or not numeric.
    """
    if metric not in runs.columns:
        raise ValueError(f"--metrics: must be a metrics.json key, got {metric!r}")
    ok = runs.loc[runs["status"] == "ok", metric].dropna()
    try:
        return ok.map(float).astype(float)
    except (TypeError, ValueError):
        raise ValueError(
            f"--metrics: must be a numeric metric, got {metric!r} (values like {ok.iloc[0]!r})"
        ) from None


def describe(
    strata: Sequence[np.ndarray],
    rate: bool,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> dict[str, float]:
    """n, mean, std (ddof=1), IQM and both CIs of the pooled per-seed values."""
    values = np.concatenate([np.asarray(s, dtype=float) for s in strata] or [np.empty(0)])
    n = values.size
    out = {
        "n": float(n),
        "mean": float(values.mean()) if n else np.nan,
        "std": float(values.std(ddof=1)) if n > 1 else np.nan,
        "iqm": np.nan if rate or not n else float(iqm(values)),
    }
    for stat in ("mean", "iqm"):
        low, high = (
            (np.nan, np.nan)
            if stat == "iqm" and rate
            else bootstrap_ci(strata, stat, confidence, n_resamples, seed)
        )
        out[f"{stat}_ci_low"], out[f"{stat}_ci_high"] = low, high
    return out


def summarize(
    runs: pd.DataFrame,
    metrics: Sequence[str],
    by: str | Sequence[str] = "group",
    strata: str | None = None,
    confidence: float = 0.95,
    n_resamples: int = 2000,
    seed: int = 0,
) -> pd.DataFrame:
    """One row per (group, metric) over the successful runs of ``runs``.

    ``by``: column(s) defining a configuration (default ``group``; e.g. ``["ov.reward.k3"]``
    for an ablation view). ``strata``: optional column whose values are resampled separately
    (e.g. ``target_deg`` to pool several targets into one score). Columns: the ``by`` columns,
    ``metric``, ``kind`` (``value``/``rate``), ``n``, ``mean``, ``std``, ``iqm``,
    ``mean_ci_low``, ``mean_ci_high``, ``iqm_ci_low``, ``iqm_ci_high`` (NaN where undefined).
    """
    keys = [by] if isinstance(by, str) else list(by)
    ok = runs[runs["status"] == "ok"]
    rows = []
    for name, frame in ok.groupby(keys, observed=True, sort=True):
        label = name if isinstance(name, tuple) else (name,)
        for metric in metrics:
            values = numeric_values(frame, metric)
            rate = is_rate(metric, frame[metric])
            if strata is None:
                parts = [values.to_numpy()]
            else:
                parts = [
                    v.to_numpy()
                    for _, v in values.groupby(frame.loc[values.index, strata], sort=True)
                ]
            row = dict(zip(keys, label, strict=True))
            row.update(metric=metric, kind="rate" if rate else "value")
            row.update(describe(parts, rate, confidence, n_resamples, seed))
            rows.append(row)
    columns = [*keys, "metric", "kind", "n", "mean", "std", "iqm"]
    columns += ["mean_ci_low", "mean_ci_high", "iqm_ci_low", "iqm_ci_high"]
    summary = pd.DataFrame(rows, columns=columns)
    summary["n"] = summary["n"].astype(int)
    return summary
