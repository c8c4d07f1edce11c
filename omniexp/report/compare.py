"""``python -m omniexp.report.compare RUN... --against RUN... [--episodes FILE...] [--by line]``:
two sets of runs on the same episodes, as a paired difference with its uncertainty.
``--against-episodes FILE...`` reads other records for the baseline (the same runs
evaluated another way on the same draws, e.g. without ``--safety-filter``).

A screen judges a candidate's runs against a baseline's on one draw of episodes (each run's
``omniexp.evaluate`` record ``--episodes``, or its own ``test_episodes.jsonl``); several
records are pooled, their episodes one after the other (several draws). Both sets
must have run exactly the same episodes (layout, start and target), so the difference is
paired: an episode that is hard for one is hard for the other. Per group of episodes
(``--by``, as in :mod:`omniexp.report.failures`; ``all`` first) and outcome (within goal,
unsafe = collision or leaving the map, collision, leaving the map, stalled):

* each set's rate, the mean over its runs of each run's rate (seeds are the unit);
* the difference, candidate minus baseline, and two 95% percentile bootstrap intervals:
  ``episodes`` resamples the group's episodes (the same resample for both sets): how much
  the draw of episodes moves the difference between *these* trained policies; ``runs and
  episodes`` also resamples each set's runs, so it adds the spread between training seeds
  (with two runs a set, a coarse interval, and still conditional on those two);
* the episodes where the candidate's rate over its runs is higher or lower than the
  baseline's (pass with ``--out`` to keep the table as JSON).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from omniexp.build import make_env
from omniexp.report.failures import (
    add_episode_options,
    group_of,
    group_order,
    outcomes,
    read_episodes,
)
from omniexp.report.load import ReportError, expand_paths, find_run_dirs, shown
from omniexp.runfiles import read_resolved_config

#: Outcomes compared, with how each is read off one episode's outcome flags.
OUTCOMES = ("within_goal", "unsafe", "collision", "out_of_map", "stalled")
CONFIDENCE = 0.95


@dataclass(frozen=True)
class RunSet:
    """One set's runs on the shared episodes: ``flags[outcome]`` is (runs, episodes) bool,
    ``groups`` the group of each episode."""

    runs: list[Path]
    flags: dict[str, np.ndarray]
    groups: list[str]


def episode_key(row: dict[str, Any]) -> tuple[Any, ...]:
    """What makes two evaluated episodes the same task: layout, start and target."""
    return (row.get("layout_seed"), tuple(row["start"]), tuple(row["target"]))


def read_set(
    run_dirs: Sequence[Path],
    episodes: Sequence[str] | None,
    by: str,
    near: float,
    option: str,
) -> tuple[RunSet, list[tuple[Any, ...]]]:
    """The runs' outcome flags on the records ``episodes`` (pooled; None: each run's test
    set); raises :class:`ReportError` if they ran other episodes."""
    if not run_dirs:
        raise ReportError(f"{option}: no run folders")
    keys: list[tuple[Any, ...]] | None = None
    flags: dict[str, list[list[bool]]] = {name: [] for name in OUTCOMES}
    groups: list[str] = []
    for run_dir in run_dirs:
        config = read_resolved_config(run_dir)
        if config is None:
            raise ReportError(f"{option}: {run_dir} has no readable resolved_config.yaml")
        names: list[str | None] = list(episodes) if episodes else [None]
        records = [read_episodes(run_dir, name) for name in names]
        rows = [row for part, _ in records for row in part]
        run_keys = [episode_key(row) for row in rows]
        if keys is None:
            keys = run_keys
            groups = ["all"] * len(rows)
            if by != "all":
                env = make_env(OmegaConf.create(config), evaluation=True)
                groups = [
                    group_of(by, env, row, generated, near)
                    for part, generated in records
                    for row in part
                ]
        elif run_keys != keys:
            raise ReportError(
                f"{option}: {run_dir} ran other episodes than {run_dirs[0]}; compare records "
                "of the same draw (omniexp.evaluate --episodes N --seed S)"
            )
        position_tol = float(config["trainer"]["goal_position_tol"])
        per_episode = [outcomes(row, position_tol) for row in rows]
        for name in OUTCOMES:
            if name == "unsafe":
                flags[name].append([e["collision"] or e["out_of_map"] for e in per_episode])
            else:
                flags[name].append([e[name] for e in per_episode])
    assert keys is not None
    arrays = {name: np.array(v, dtype=bool).reshape(len(run_dirs), -1) for name, v in flags.items()}
    return RunSet(list(run_dirs), arrays, groups), keys


def _interval(values: np.ndarray) -> tuple[float, float]:
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def paired_difference(
    candidate: np.ndarray,
    baseline: np.ndarray,
    rng: np.random.Generator,
    resamples: int,
    runs: bool,
) -> tuple[float, float]:
    """95% bootstrap interval of mean-over-runs(candidate) - mean-over-runs(baseline), rates
    over the episodes; ``candidate`` (Rc, E) and ``baseline`` (Rb, E) flags of the same E
    episodes. Episodes are resampled together; with ``runs`` each set's runs too."""
    n = candidate.shape[1]
    idx = rng.integers(0, n, size=(resamples, n))
    means = []
    for flags in (candidate, baseline):
        rates = flags.astype(np.float32)[:, idx].mean(axis=-1)  # (R, resamples)
        if runs:
            pick = rng.integers(0, len(flags), size=(resamples, len(flags)))
            means.append(rates[pick, np.arange(resamples)[:, None]].mean(axis=1))
        else:
            means.append(rates.mean(axis=0))
    return _interval(means[0] - means[1])


def compare(
    candidate: RunSet, baseline: RunSet, by: str = "all", resamples: int = 4000, seed: int = 0
) -> list[dict[str, Any]]:
    """One row per (group, outcome): ``group``, ``episodes``, ``outcome``, ``candidate``,
    ``baseline``, ``difference``, ``ci_episodes``, ``ci_runs`` (low, high), ``higher`` and
    ``lower`` (episodes where the candidate's rate over its runs is above / below)."""
    rng = np.random.default_rng(seed)
    names = ["all", *sorted(set(candidate.groups) - {"all"}, key=lambda n: group_order(by, n))]
    table = []
    for group in names:
        mask = np.array([group in ("all", g) for g in candidate.groups])
        for outcome in OUTCOMES:
            c = candidate.flags[outcome][:, mask]
            b = baseline.flags[outcome][:, mask]
            per_episode = c.mean(axis=0) - b.mean(axis=0)
            table.append(
                {
                    "group": group,
                    "episodes": int(mask.sum()),
                    "outcome": outcome,
                    "candidate": float(c.mean()),
                    "baseline": float(b.mean()),
                    "difference": float(c.mean() - b.mean()),
                    "ci_episodes": paired_difference(c, b, rng, resamples, runs=False),
                    "ci_runs": paired_difference(c, b, rng, resamples, runs=True),
                    "higher": int((per_episode > 0).sum()),
                    "lower": int((per_episode < 0).sum()),
                }
            )
    return table


def markdown(table: list[dict[str, Any]], n_candidate: int, n_baseline: int) -> str:
    lines = [
        f"| episodes | outcome | candidate ({n_candidate} runs) | baseline ({n_baseline} runs) "
        "| difference | 95% CI, episodes | 95% CI, runs and episodes | episodes higher / lower |",
        "|---|---|---:|---:|---:|---|---|---|",
    ]

    def points(value: float) -> str:
        return f"{100 * value:+.2f}"

    for row in table:
        (el, eh), (rl, rh) = row["ci_episodes"], row["ci_runs"]
        lines.append(
            f"| {row['group']} ({row['episodes']}) | {row['outcome']} | "
            f"{100 * row['candidate']:.2f}% | {100 * row['baseline']:.2f}% | "
            f"{points(row['difference'])} | [{points(el)}, {points(eh)}] | "
            f"[{points(rl)}, {points(rh)}] | {row['higher']} / {row['lower']} |"
        )
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.report.compare",
        description="A candidate's runs against a baseline's on the same episodes: rates, "
        "their paired difference and its 95%% bootstrap intervals.",
    )
    parser.add_argument("paths", nargs="+", help="the candidate's run folders (or their parents)")
    parser.add_argument(
        "--against", nargs="+", required=True, help="the baseline's run folders (or parents)"
    )
    add_episode_options(parser, by="all", pooled=True)
    parser.add_argument(
        "--against-episodes",
        nargs="+",
        metavar="FILE",
        help="the baseline's records instead of --episodes' (e.g. the same runs evaluated "
        "without --safety-filter); one per --episodes record, same draws",
    )
    add_bootstrap_options(parser)
    return parser.parse_args(argv)


def add_bootstrap_options(parser: argparse.ArgumentParser) -> None:
    """``--resamples``, ``--seed`` (the bootstrap's) and ``--out`` (a new JSON file)."""
    parser.add_argument("--resamples", type=int, default=4000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="the bootstrap's seed")
    parser.add_argument("--out", type=Path, help="also write the table as JSON here")


def check_bootstrap_options(args: argparse.Namespace) -> None:
    """Raise :class:`ReportError` for too few resamples or an ``--out`` file that exists."""
    if args.resamples < 100:
        raise ReportError(f"--resamples: must be >= 100, got {args.resamples}")
    if args.out is not None and args.out.exists():
        raise ReportError(f"--out: {args.out} exists; choose another file")


def _run_dirs(patterns: Sequence[str]) -> list[Path]:
    """Run folders under ``patterns``, none allowed (:func:`read_set` names the option)."""
    return [shown(d) for root in expand_paths(patterns) for d in find_run_dirs(root)]


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if not args.near > 0:
            raise ReportError(f"--near: must be > 0 (metres), got {args.near}")
        check_bootstrap_options(args)
        against_episodes = args.against_episodes or args.episodes
        if args.against_episodes and len(args.against_episodes) != len(args.episodes or []):
            raise ReportError(
                "--against-episodes: one record per --episodes record, got "
                f"{len(args.against_episodes)} for {len(args.episodes or [])}"
            )
        candidate, keys = read_set(_run_dirs(args.paths), args.episodes, args.by, args.near, "runs")
        baseline, base_keys = read_set(
            _run_dirs(args.against), against_episodes, "all", args.near, "--against"
        )
        if base_keys != keys:
            raise ReportError(
                f"--against: {baseline.runs[0]} ran other episodes than {candidate.runs[0]}; "
                "compare records of the same draw"
            )
        baseline = RunSet(baseline.runs, baseline.flags, candidate.groups)
        table = compare(candidate, baseline, args.by, args.resamples, args.seed)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(markdown(table, len(candidate.runs), len(baseline.runs)))
    n = table[0]["episodes"]
    print(
        f"{len(candidate.runs)} candidate and {len(baseline.runs)} baseline runs on the same "
        f"{n} episodes; {args.resamples} bootstrap resamples, seed {args.seed}"
    )
    if args.out is not None:
        record = {
            "candidate": [str(d) for d in candidate.runs],
            "baseline": [str(d) for d in baseline.runs],
            "episodes": args.episodes,
            "against_episodes": against_episodes,
            "by": args.by,
            "resamples": args.resamples,
            "seed": args.seed,
            "rows": table,
        }
        args.out.write_text(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
