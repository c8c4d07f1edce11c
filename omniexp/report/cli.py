"""``python -m omniexp.report SWEEP_DIR... [--out DIR] [--format markdown|paper|ablation] ...``,
or ``python -m omniexp.report --index FILE [--where EXPR] ...`` (runs from a run index).

Writes into ``--out`` (default ``<first sweep dir>/report/``): ``runs.csv`` (one row per run),
``summary.csv`` / ``summary.md`` (per configuration and metric: n, mean, std, IQM, 95% CIs),
``learning_curves.png``, ``bars_<metric>.png``, ``trajectories_<nn>_<group>.png`` and, with
``--format paper``, ``paper.md`` plus ``table5.csv`` / ``table6*.csv``; with ``--format ablation``,
``ablation.md`` / ``ablation.csv`` (one row per step of ``conf/ablation/``). From an index
(``--out`` default ``<index folder>/report``) the learning curves and trajectories are skipped:
the index holds no curves or paths.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from omniexp.report import plots
from omniexp.report.ablation import ablation_markdown, ablation_table
from omniexp.report.index import load_index
from omniexp.report.load import OBJECT_COLUMNS, ReportError, expand_paths, load_runs, slug
from omniexp.report.stats import summarize
from omniexp.report.tables import paper_markdown, problems_markdown, summary_markdown

DEFAULT_METRICS = (
    "final_position_error",
    "orientation_error_deg",
    "success",
    "collision",
    "out_of_map",
    "return",
    "episode_length",
    "path_length",
    # the test set (runs with the evaluation protocol; absent columns are left out)
    "test_within_goal_rate",
    "test_success_rate",
    "test_collision_rate",
    "test_out_of_map_rate",
    "test_position_error_median",
    "test_orientation_error_deg_median",
)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report",
        description="Aggregate run folders (sweep jobs) across seeds: tables and plots.",
    )
    parser.add_argument("paths", nargs="*", help="sweep dirs, run dirs or glob patterns")
    parser.add_argument(
        "--index", type=Path, help="read the runs from this run index (python -m omniexp.index)"
    )
    parser.add_argument(
        "--where",
        help="with --index: the runs to report, a pandas DataFrame.query expression over the "
        'index columns, names with dots in backticks: "`cfg.reward.k3` > 10"',
    )
    parser.add_argument("--out", type=Path, help="output dir (default: <first path>/report)")
    parser.add_argument("--format", choices=["markdown", "paper", "ablation"], default="markdown")
    parser.add_argument(
        "--metrics", nargs="+", help=f"metrics.json keys (default: {' '.join(DEFAULT_METRICS)})"
    )
    parser.add_argument(
        "--ignore", nargs="+", default=[], help="extra override keys not to group by"
    )
    parser.add_argument("--resamples", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--no-plots", action="store_true", help="tables only")
    args = parser.parse_args(argv)
    if bool(args.paths) == bool(args.index):
        parser.error(
            "give sweep dirs or --index FILE, not both"
            if args.paths
            else "give sweep dirs or --index FILE"
        )
    if args.where is not None and args.index is None:
        parser.error("--where: only with --index FILE")
    if args.resamples < 100:
        parser.error(f"--resamples: must be >= 100, got {args.resamples}")
    return args


def choose_metrics(runs: pd.DataFrame, requested: Sequence[str] | None) -> list[str]:
    """Requested metrics (comma or space separated), else the defaults the runs have."""
    if requested:
        names = [m for item in requested for m in item.split(",") if m]
        missing = [m for m in names if m not in runs.columns]
        if missing:
            known = [m for m in DEFAULT_METRICS if m in runs.columns]
            raise ReportError(
                f"--metrics: must be metrics.json keys (e.g. {', '.join(known)}), "
                f"got {missing[0]!r}"
            )
        return names
    return [m for m in DEFAULT_METRICS if m in runs.columns]


def runs_table(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs frame without the array/frame columns, overrides joined, cfg.* last."""
    flat = runs.drop(columns=[c for c in OBJECT_COLUMNS if c in runs.columns])
    flat.insert(len(flat.columns), "overrides", [" ".join(o) for o in runs["overrides"]])
    first = [c for c in ("run", "status", "error", "group", "seed") if c in flat]
    cfg = [c for c in flat if c.startswith("cfg.")]
    rest = [c for c in flat if c not in first and c not in cfg]
    return flat[first + rest + cfg]


def header(runs: pd.DataFrame, paths: Sequence[str], resamples: int) -> str:
    counts = runs["status"].value_counts()
    common = runs.attrs.get("common", [])
    lines = [
        f"# omniexp report: {' '.join(paths)}",
        "",
        f"{len(runs)} runs ({counts.get('ok', 0)} ok, {counts.get('failed', 0)} failed, "
        f"{counts.get('missing', 0)} missing"
        + (f", {counts['damaged']} damaged" if counts.get("damaged", 0) else "")
        + f") in {runs.loc[runs['status'] != 'damaged', 'group'].nunique()} configurations; "
        f"grouped by: {', '.join(runs.attrs.get('varying', [])) or 'nothing varies'}.",
        "Seeds are the unit: per configuration n seeds, mean, std, IQM "
        f"(trim_mean 0.25), 95% percentile bootstrap CIs ({resamples} resamples).",
    ]
    if common:
        lines.append(f"Common overrides: `{' '.join(common)}`.")
    return "\n".join(lines)


def write_plots(
    runs: pd.DataFrame, summary: pd.DataFrame, out: Path, metrics: list[str]
) -> list[Path]:
    written = []
    curves = plots.learning_curves(runs, out / "learning_curves.png")
    if curves is not None:
        written.append(curves)
    for metric in metrics:
        written.append(plots.bar_chart(summary, metric, out / f"bars_{slug(metric)}.png"))
    best_by = "final_position_error" if "final_position_error" in metrics else metrics[0]
    written += plots.trajectories(runs, out, best_by)
    return written


def report(args: argparse.Namespace) -> str:
    """Load, aggregate, write the files; returns the text to print."""
    if args.index is not None:
        runs = load_index(args.index, args.where, args.ignore)
        sources = [str(args.index)] + ([f"--where {args.where!r}"] if args.where else [])
        default_out = args.index.parent / "report"
    else:
        runs = load_runs(args.paths, args.ignore)
        sources = list(args.paths)
        default_out = expand_paths(args.paths)[0] / "report"
    metrics = choose_metrics(runs, args.metrics)
    ablation = ablation_table(runs, args.resamples) if args.format == "ablation" else None
    summary = summarize(runs, metrics, n_resamples=args.resamples)
    out = args.out or default_out
    out.mkdir(parents=True, exist_ok=True)
    runs_table(runs).to_csv(out / "runs.csv", index=False)
    summary.to_csv(out / "summary.csv", index=False)
    body = summary_markdown(summary) if len(summary) else "No successful runs to aggregate."
    problems = problems_markdown(runs)
    text = f"{header(runs, sources, args.resamples)}\n\n{body}\n\n{problems}\n"
    (out / "summary.md").write_text(text)
    written = [out / "runs.csv", out / "summary.csv", out / "summary.md"]
    if args.format == "paper":
        paper, frames = paper_markdown(runs)
        text = f"{header(runs, sources, args.resamples)}\n\n{paper}\n\n{problems}\n"
        (out / "paper.md").write_text(text)
        written.append(out / "paper.md")
        for stem, frame in frames.items():
            frame.to_csv(out / f"{stem}.csv", index=False)
            written.append(out / f"{stem}.csv")
    if ablation is not None:
        text = f"{header(runs, sources, args.resamples)}\n\n{ablation_markdown(ablation)}\n\n"
        text += f"{problems}\n"
        (out / "ablation.md").write_text(text)
        ablation.to_csv(out / "ablation.csv", index=False)
        written += [out / "ablation.md", out / "ablation.csv"]
    note = ""
    if not args.no_plots and len(summary):
        written += write_plots(runs, summary, out, metrics)
        if args.index is not None:
            note = "\nlearning curves and trajectories skipped: the index holds no curves or paths"
    return (
        text + note + f"\nwrote {len(written)} files to {out}: {', '.join(p.name for p in written)}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 with a one-line error on bad input)."""
    args = parse_args(argv)
    try:
        print(report(args))
    except (ReportError, ValueError) as exc:
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except OSError as exc:  # --out not writable (read-only, a file in the way, disk full)
        where = exc.filename or args.out
        print(f"error: --out: cannot write {where} ({exc.strerror or exc})", file=sys.stderr)
        return 2
    return 0
