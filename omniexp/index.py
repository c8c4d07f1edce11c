"""``python -m omniexp.index FOLDER... [--db PATH]``: add every run folder under the folders
to one SQLite run index (default ``multirun/index.sqlite``), replacing the rows of runs
indexed before. ``python -m omniexp.report --index PATH --where "..."`` reads it back; so do
``sqlite3``, ``pandas.read_sql`` and DuckDB. See :mod:`omniexp.report.index`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from omniexp.report.index import DEFAULT_INDEX, index_runs, read_index
from omniexp.report.load import ReportError


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m omniexp.index",
        description="Add run folders (sweeps, single runs) to a persistent SQLite run index.",
    )
    parser.add_argument("paths", nargs="+", help="sweep dirs, run dirs or glob patterns")
    parser.add_argument(
        "--db", type=Path, default=DEFAULT_INDEX, help=f"index file (default: {DEFAULT_INDEX})"
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 with a one-line error on bad input)."""
    args = parse_args(argv)
    try:
        written = index_runs(args.paths, args.db)
        total = len(read_index(args.db))
    except ReportError as exc:
        print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except OSError as exc:  # --db not writable
        print(
            f"error: --db: cannot write {exc.filename or args.db} ({exc.strerror or exc})",
            file=sys.stderr,
        )
        return 2
    print(f"indexed {len(written)} runs into {args.db} ({total} runs in the index)")
    print(f'query: python -m omniexp.report --index {args.db} --where "<pandas query>"')
    return 0


if __name__ == "__main__":
    sys.exit(main())
