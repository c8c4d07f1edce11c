"""Markdown rendering of the summary, the failed/missing lists, and the paper's Tables 5 and 6."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

#: The paper's averages, printed under the reproduced tables for comparison.
PAPER_TABLE5 = {"previous": 0.444524, "proposed": 0.180509}
PAPER_TABLE6_ERROR = 3.423994


class TableUnavailable(ValueError):
    """The sweep lacks the structure a paper table needs; the message says what is missing."""


def fmt(value: object, digits: int = 4) -> str:
    """Numbers to ``digits`` significant figures, NaN/None as ``–``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float | np.floating):
        return f"{value:.{digits}g}"
    return str(value)


def markdown_table(frame: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown table of ``frame`` (cells as given, ``|`` escaped)."""
    cells = [[str(c).replace("|", "\\|") for c in row] for row in frame.itertuples(index=False)]
    header = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(lines)


def _ci_column(frame: pd.DataFrame, stat: str) -> list[str]:
    """``[low, high]`` cells of the ``<stat>_ci_*`` columns (``–`` where undefined)."""
    pairs = zip(frame[f"{stat}_ci_low"], frame[f"{stat}_ci_high"], strict=True)
    return ["–" if math.isnan(lo) else f"[{fmt(lo)}, {fmt(hi)}]" for lo, hi in pairs]


def summary_markdown(summary: pd.DataFrame, by: Sequence[str] = ("group",)) -> str:
    """One table per metric: per configuration n, mean, std, IQM and 95% CIs (or the rate)."""
    parts = []
    for metric, frame in summary.groupby("metric", sort=False):
        rate = (frame["kind"] == "rate").all()
        table = frame[list(by)].astype(str)
        table["n"] = frame["n"].astype(str)
        if rate:
            table["rate"] = frame["mean"].map(fmt)
            table["rate 95% CI"] = _ci_column(frame, "mean")
        else:
            table["mean"] = frame["mean"].map(fmt)
            table["std"] = frame["std"].map(fmt)
            table["IQM"] = frame["iqm"].map(fmt)
            table["mean 95% CI"] = _ci_column(frame, "mean")
            table["IQM 95% CI"] = _ci_column(frame, "iqm")
        title = f"### {metric}" + (" (rate over seeds)" if rate else "")
        parts.append(f"{title}\n\n{markdown_table(table)}")
    return "\n\n".join(parts)


def problems_markdown(runs: pd.DataFrame) -> str:
    """The failed runs (with their error), the missing runs and the damaged runs (file and
    reason), or a line saying none."""
    parts = []
    titles = (("failed", "Failed runs"), ("missing", "Missing runs"), ("damaged", "Damaged runs"))
    for state, title in titles:
        if state == "damaged" and not (runs["status"] == state).any():
            continue  # listed only when there are some
        bad = runs[runs["status"] == state]
        if bad.empty:
            parts.append(f"{title}: none.")
            continue
        table = pd.DataFrame(
            {
                "run": bad["run"],
                "group": bad["group"].astype(str),
                "seed": bad["seed"].map(fmt),
                "error": bad["error"].astype(str),
            }
        )
        parts.append(f"### {title} ({len(bad)})\n\n{markdown_table(table)}")
    return "\n\n".join(parts)


def _method_groups(runs: pd.DataFrame) -> tuple[str, str]:
    """The (previous, proposed) group labels: groups whose overrides mention those words."""
    labels = [str(g) for g in runs.loc[runs["status"] == "ok", "group"].unique()]
    previous = [g for g in labels if "previous" in g.lower()]
    proposed = [g for g in labels if "proposed" in g.lower() and g not in previous]
    if len(previous) == 1 and not proposed and len(labels) == 2:
        proposed = [g for g in labels if g != previous[0]]
    if len(previous) != 1 or len(proposed) != 1:
        raise TableUnavailable(
            "Table 5 needs exactly two configurations, one whose overrides mention 'previous' "
            "and one mentioning 'proposed' (e.g. method=paper_previous,paper_proposed, as "
            "experiment=table5 sweeps); "
            f"this sweep has: {', '.join(labels) or 'no successful runs'}"
        )
    return previous[0], proposed[0]


def table5(runs: pd.DataFrame, metric: str = "final_position_error") -> pd.DataFrame:
    """Table 5: per seed, final position error [m] of previous vs proposed, plus an Average row.

    Raises:
        TableUnavailable: no previous/proposed pair of configurations in ``runs``.
    """
    previous, proposed = _method_groups(runs)
    ok = runs[runs["status"] == "ok"]
    columns = {}
    for label, name in ((previous, "Previous algorithm"), (proposed, "Proposed algorithm")):
        frame = ok[ok["group"].astype(str) == label]
        columns[name] = frame.groupby("seed")[metric].mean().astype(float)
    table = pd.DataFrame(columns).sort_index().rename_axis("Seed").reset_index()
    table.insert(0, "No", [str(i) for i in range(1, len(table) + 1)])
    average = {"No": "Average", "Seed": "-"}
    average.update({name: table[name].mean() for name in columns})
    return pd.concat([table, pd.DataFrame([average])], ignore_index=True)


def _wrap_deg(angle: pd.Series) -> pd.Series:
    return (angle + 180.0) % 360.0 - 180.0


def _target_families(runs: pd.DataFrame) -> pd.Series:
    """Per run, the label of its configuration with the target-setting overrides removed."""
    varying: list[str] = list(runs.attrs.get("varying", []))
    keys = [k for k in varying if f"ov.{k}" in runs.columns]
    setting = [
        k
        for k in keys
        if runs.groupby(runs[f"ov.{k}"].fillna(""), dropna=False)["target_deg"].nunique().max() <= 1
    ]
    rest = [k for k in keys if k not in setting]
    return pd.Series(
        [
            ",".join(f"{k}={row[f'ov.{k}']}" for k in rest if pd.notna(row[f"ov.{k}"]))
            for _, row in runs.iterrows()
        ],
        index=runs.index,
        dtype=object,
    )


def table6(runs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Table 6 per family of configurations: target orientation, reached orientation and error
    [deg] per target (mean over seeds when there are several), plus an Average row.

    The reached value is shown on the target's branch: target + wrap(reached − target).

    Raises:
        TableUnavailable: fewer than two target orientations among the successful runs.
    """
    ok = runs[(runs["status"] == "ok") & runs["target_deg"].notna()]
    needed = {"final_orientation_deg", "orientation_error_deg"}
    if ok.empty or not needed <= set(ok.columns) or ok["target_deg"].nunique() < 2:
        found = sorted(ok["target_deg"].unique()) if not ok.empty else []
        raise TableUnavailable(
            "Table 6 needs runs with at least two target orientations (env.target[2], "
            "e.g. experiment=table6); this sweep has "
            + (", ".join(f"{t:g}°" for t in found) if found else "none")
        )
    ok = ok.assign(
        family=_target_families(runs).loc[ok.index],
        reached=ok["target_deg"]
        + _wrap_deg(ok["final_orientation_deg"].astype(float) - ok["target_deg"]),
        error=ok["orientation_error_deg"].astype(float),
    )
    tables = {}
    for family, frame in ok.groupby("family", sort=True):
        per = frame.groupby("target_deg").agg(
            reached=("reached", "mean"), error=("error", "mean"), n=("error", "size")
        )
        table = pd.DataFrame(
            {
                "No": [str(i) for i in range(1, len(per) + 1)],
                "Target value (°)": [fmt(t, 6) for t in per.index],
                "Reached value (°)": per["reached"].to_numpy(),
                "Error (°)": per["error"].to_numpy(),
            }
        )
        if (per["n"] > 1).any():
            table["Seeds"] = per["n"].astype(str).to_numpy()
        average = {"No": "Average", "Target value (°)": "-", "Reached value (°)": "-"}
        average["Error (°)"] = per["error"].mean()
        if "Seeds" in table:
            average["Seeds"] = str(int(per["n"].sum()))
        tables[str(family)] = pd.concat([table, pd.DataFrame([average])], ignore_index=True)
    return tables


def paper_cell(value: object) -> str:
    """Paper tables print six decimals."""
    if isinstance(value, float | np.floating):
        return "–" if math.isnan(value) else f"{value:.6f}"
    return str(value)


def paper_markdown(runs: pd.DataFrame) -> tuple[str, dict[str, pd.DataFrame]]:
    """Tables 5 and 6 as Markdown (or why the sweep cannot give them) and the tables by
    file stem (``table5``, ``table6``, ``table6_<family>``)."""
    parts, frames = [], {}
    try:
        t5 = table5(runs)
        frames["table5"] = t5
        parts.append(
            "### Table 5. Position Error from Target point [m]\n\n"
            + markdown_table(t5.map(paper_cell))
            + f"\n\nPaper's averages: previous {PAPER_TABLE5['previous']:.6f}, "
            f"proposed {PAPER_TABLE5['proposed']:.6f}."
        )
    except TableUnavailable as exc:
        parts.append(f"### Table 5\n\nnot available: {exc}")
    try:
        for i, (family, t6) in enumerate(table6(runs).items()):
            frames["table6" if i == 0 else f"table6_{i}"] = t6
            suffix = f" ({family})" if family else ""
            parts.append(
                f"### Table 6. Orientation Angle Error{suffix}\n\n"
                + markdown_table(t6.map(paper_cell))
                + f"\n\nPaper's average error: {PAPER_TABLE6_ERROR:.6f}°."
            )
    except TableUnavailable as exc:
        parts.append(f"### Table 6\n\nnot available: {exc}")
    return "\n\n".join(parts), frames
