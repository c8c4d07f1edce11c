"""PNG plots of a sweep: learning curves with CI bands, per-configuration bars, trajectories."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from omniexp.env.render import draw_episode
from omniexp.report.load import slug
from omniexp.report.stats import bootstrap_ci
from omniexp.sim.world import World

CURVE_METRICS = ("final_position_error", "orientation_error_deg")
UNITS = {"final_position_error": "m", "orientation_error_deg": "deg", "min_distance": "m"}


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    return path


def curve_band(
    curves: Sequence[pd.DataFrame], metric: str, n_resamples: int = 1000
) -> pd.DataFrame:
    """Per evaluation step: mean over seeds and its bootstrap 95% CI (NaN with one seed).

    Returns columns ``step``, ``mean``, ``low``, ``high``, ``n``.
    """
    long = pd.concat([c[["step", metric]] for c in curves if metric in c], ignore_index=True)
    rows = []
    for step, values in long.dropna().groupby("step")[metric]:
        x = values.to_numpy(dtype=float)
        low, high = bootstrap_ci([x], "mean", n_resamples=n_resamples)
        rows.append({"step": step, "mean": x.mean(), "low": low, "high": high, "n": x.size})
    return pd.DataFrame(rows, columns=["step", "mean", "low", "high", "n"])


def learning_curves(
    runs: pd.DataFrame, path: Path, metrics: Sequence[str] = CURVE_METRICS
) -> Path | None:
    """Greedy-evaluation metrics vs env step, mean and 95% CI band over seeds per group.

    Returns the PNG written, or None when no run has evaluations.
    """
    ok = runs[(runs["status"] == "ok") & runs["curve"].notna()]
    if ok.empty:
        return None
    fig = Figure(figsize=(5.5 * len(metrics), 4.2))
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics, strict=True):
        for group, frame in ok.groupby("group", observed=True, sort=True):
            curves = [c for c in frame["curve"] if metric in c]
            if not curves:
                continue
            band = curve_band(curves, metric)
            (line,) = ax.plot(band["step"], band["mean"], label=f"{group} (n={len(curves)})")
            color = line.get_color()
            ax.fill_between(band["step"], band["low"], band["high"], color=color, alpha=0.2)
        unit = UNITS.get(metric)
        ax.set_xlabel("env step")
        ax.set_ylabel(f"eval/{metric}" + (f" [{unit}]" if unit else ""))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Greedy evaluation: mean over seeds, 95% bootstrap CI", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def bar_chart(summary: pd.DataFrame, metric: str, path: Path, by: str = "group") -> Path:
    """Per configuration: mean (bar) with its 95% CI, and the IQM (diamond) for values."""
    frame = summary[summary["metric"] == metric]
    rate = bool((frame["kind"] == "rate").all())
    labels = [f"{g} (n={n})" for g, n in zip(frame[by].astype(str), frame["n"], strict=True)]
    y = np.arange(len(frame))
    mean = frame["mean"].to_numpy(dtype=float)
    err = np.vstack(
        [mean - frame["mean_ci_low"].to_numpy(float), frame["mean_ci_high"].to_numpy(float) - mean]
    )
    fig = Figure(figsize=(7, 1.2 + 0.45 * len(frame)))
    ax = fig.add_subplot(1, 1, 1)
    ax.barh(y, mean, xerr=np.nan_to_num(err), color="tab:blue", alpha=0.7, capsize=3)
    if not rate:
        ax.plot(frame["iqm"], y, "D", color="black", ms=5, label="IQM")
        ax.legend(fontsize=7)
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    unit = UNITS.get(metric)
    kind = "rate" if rate else "mean"
    ax.set_xlabel(f"{metric} {kind}" + (f" [{unit}]" if unit else "") + ", 95% bootstrap CI")
    if rate:
        ax.set_xlim(0, 1)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def _pose(values: Sequence[float]) -> np.ndarray:
    """layout.json pose (x [m], y [m], theta [deg]) -> (x, y, theta [rad])."""
    x, y, th = (float(v) for v in values)
    return np.array([x, y, math.radians(th)])


def trajectories(runs: pd.DataFrame, out: Path, metric: str = "final_position_error") -> list[Path]:
    """Figure-3 pictures per group: the final greedy path of the best and worst seed by
    ``metric`` (lower is better), each on its own layout. Returns the PNGs written."""
    ok = runs[
        (runs["status"] == "ok")
        & runs["layout"].notna()
        & runs["final_path"].notna()
        & runs[metric].notna()
    ]
    written = []
    for i, (group, frame) in enumerate(ok.groupby("group", observed=True, sort=True)):
        order = frame.sort_values(metric)
        picks = [("best", order.iloc[0])]
        if len(order) > 1:
            picks.append(("worst", order.iloc[-1]))
        fig = Figure(figsize=(4.6 * len(picks), 4.8))
        axes = fig.subplots(1, len(picks), squeeze=False)[0]
        for ax, (which, run) in zip(axes, picks, strict=True):
            layout = run["layout"]
            draw_episode(
                ax,
                World.from_dict(layout),
                _pose(layout["start"]),
                _pose(layout["target"]),
                float(layout["d0"]),
                run["final_path"],
            )
            ax.set_title(f"{which}: seed={run['seed']}, {metric}={run[metric]:.3g}", fontsize=8)
        fig.suptitle(str(group), fontsize=8)
        fig.tight_layout()
        written.append(_save(fig, out / f"trajectories_{i:02d}_{slug(str(group))}.png"))
    return written
