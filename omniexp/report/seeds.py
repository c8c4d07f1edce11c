"""``python -m omniexp.report.seeds RUN... [--episodes FILE...]``: one configuration's
training seeds on the same episodes, with the seeds as the unit of the statistics.

Each run's rates (within goal, unsafe = collision or leaving the map, collision, leaving the
map, stalled; :func:`omniexp.report.compare.read_set`) over its records ``--episodes``
(pooled; default its own ``test_episodes.jsonl``), then over the runs: their mean, standard
deviation (ddof 1), a 95% Student-t interval of the mean (``mean ± t(0.975, n-1) · std/√n``)
and the project's 95% percentile bootstrap over the runs (:func:`omniexp.report.stats.
describe`). Both intervals are over seeds only: they hold for new training seeds judged on
these episodes, not for other episodes (``report.compare``'s ``episodes`` interval is that).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats as scipy_stats

from omniexp.report.compare import (
    CONFIDENCE,
    OUTCOMES,
    add_bootstrap_options,
    check_bootstrap_options,
    read_set,
)
from omniexp.report.load import ReportError, run_folders
from omniexp.report.stats import describe


def t_interval(values: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Student-t interval of the mean of ``values`` (n,); (nan, nan) for n < 2."""
    if values.size < 2:
        return (math.nan, math.nan)
    low, high = scipy_stats.t.interval(
        confidence, values.size - 1, loc=values.mean(), scale=scipy_stats.sem(values)
    )
    return (float(low), float(high))


def seed_table(rates: dict[str, np.ndarray], resamples: int, seed: int) -> list[dict[str, Any]]:
    """One row per outcome of ``rates[outcome]`` (runs,): ``outcome``, ``runs`` (the per-run
    rates), ``n``, ``mean``, ``std``, ``t_ci`` and ``bootstrap_ci`` (low, high)."""
    table = []
    for outcome in OUTCOMES:
        values = np.asarray(rates[outcome], dtype=float)
        d = describe([values], rate=True, n_resamples=resamples, seed=seed)  # no IQM
        table.append(
            {
                "outcome": outcome,
                "runs": values.tolist(),
                "n": int(values.size),
                "mean": d["mean"],
                "std": d["std"],
                "t_ci": t_interval(values),
                "bootstrap_ci": (d["mean_ci_low"], d["mean_ci_high"]),
            }
        )
    return table


def markdown(table: list[dict[str, Any]], episodes: int) -> str:
    def pct(value: float) -> str:
        return "–" if math.isnan(value) else f"{100 * value:.2f}"

    lines = [
        f"| outcome (% of {episodes} episodes) | runs | mean | std | 95% t over runs "
        "| 95% bootstrap over runs |",
        "|---|---|---:|---:|---|---|",
    ]
    for row in table:
        (tl, th), (bl, bh) = row["t_ci"], row["bootstrap_ci"]
        runs = ", ".join(f"{100 * v:.1f}" for v in row["runs"])
        lines.append(
            f"| {row['outcome']} | {runs} | {pct(row['mean'])} | {pct(row['std'])} | "
            f"[{pct(tl)}, {pct(th)}] | [{pct(bl)}, {pct(bh)}] |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.seeds",
        description="Training seeds on the same episodes: per-run rates, their mean and 95% "
        "intervals over the runs (Student-t and bootstrap).",
    )
    parser.add_argument("paths", nargs="+", help="run folders (or their parents)")
    parser.add_argument(
        "--episodes",
        nargs="+",
        help="each run's omniexp.evaluate record instead of test_episodes.jsonl, e.g. "
        "evaluation_fresh_seed20261290.json (several: pooled)",
    )
    add_bootstrap_options(parser)
    args = parser.parse_args(argv)
    try:
        check_bootstrap_options(args)
        run_dirs = run_folders(args.paths)
        if len(run_dirs) < 2:
            raise ReportError(f"paths: statistics over seeds need >= 2 runs, got {len(run_dirs)}")
        runs, _ = read_set(run_dirs, args.episodes, by="all", near=0.3, option="paths")
        rates = {name: runs.flags[name].mean(axis=1) for name in OUTCOMES}
        table = seed_table(rates, args.resamples, args.seed)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    episodes = runs.flags["within_goal"].shape[1]
    print(markdown(table, episodes))
    print(f"{len(run_dirs)} runs on the same {episodes} episodes; seeds are the unit")
    if args.out is not None:
        record = {"runs": [str(d) for d in run_dirs], "episodes": episodes, "rows": table}
        args.out.write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
