"""A persistent run index: every run folder's row of the runs frame in one SQLite file.

Table ``runs`` (primary key ``path``, the run's absolute folder) holds the columns of
:func:`omniexp.report.load.read_run` that are values (``run``, ``status``, ``error``, ``seed``,
``overrides``, ``cfg.*``, ``target_deg``, every ``metrics.json`` key, ``job_wall_time_s``)
plus ``code_version``, ``exclude_keys`` and ``indexed_at`` (UTC, ISO 8601); not the curve,
layout or final path. Lists (``overrides``, list-valued ``cfg.*``) are stored as JSON text,
booleans as 0/1; table ``columns`` records which columns hold which, so that
:func:`read_index` gives them back as tuples and booleans.

``run`` is the folder relative to the folder it was indexed from, with that folder's name
first. Re-indexing a run replaces its row; a key no run had before becomes a new column
(``ALTER TABLE``), older rows hold NULL there.
"""

from __future__ import annotations

import json
import math
import re
import sqlite3
from collections.abc import Iterable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from omniexp.report.load import (
    OBJECT_COLUMNS,
    ReportError,
    add_groups,
    expand_paths,
    read_run,
    runs_under,
)

#: Where ``python -m omniexp.index`` writes unless told otherwise.
DEFAULT_INDEX = Path("multirun") / "index.sqlite"
#: Columns of a runs-frame row that are not stored (arrays, frames, dicts).
NOT_STORED = ("curve", "layout", "final_path", "curve_source")


def _quote(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


def _encode(value: Any) -> tuple[Any, str | None]:
    """(SQLite value, kind): kind ``bool`` / ``json`` when decoding needs it, else None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool):
        return int(value), "bool"
    if isinstance(value, tuple | list | dict):
        return json.dumps(value), "json"
    if isinstance(value, float) and math.isnan(value):
        return None, None
    if value is None or isinstance(value, int | float | str):
        return value, "plain"
    return str(value), "plain"


def _merge_kind(old: str | None, new: str | None) -> str | None:
    if old is None or old == new:
        return new
    return old if new is None else "mixed"


def index_row(run_dir: Path, root: Path, indexed_at: str) -> dict[str, Any]:
    """The stored values of one run folder (unencoded), from :func:`read_run`."""
    row = read_run(run_dir, root)
    row["run"] = f"{root.name}/{row['run']}" if run_dir != root else row["run"]
    row["exclude_keys"] = tuple(row.pop("_exclude", ()))
    row.setdefault("code_version", None)
    row["indexed_at"] = indexed_at
    return {k: v for k, v in row.items() if k not in NOT_STORED}


def _connect(db: Path, readonly: bool = False) -> sqlite3.Connection:
    if readonly:
        if not db.is_file():
            raise ReportError(f"{db}: no such index file")
        return sqlite3.connect(f"file:{db.resolve()}?mode=ro", uri=True)
    if db.exists() and not db.is_file():
        raise ReportError(f"{db}: not a file")
    db.parent.mkdir(parents=True, exist_ok=True)
    return sqlite3.connect(db)


def _existing(conn: sqlite3.Connection) -> tuple[dict[str, str], dict[str, str | None]]:
    """(lower-case column name -> stored name, column name -> kind)."""
    names = {r[1].lower(): r[1] for r in conn.execute("PRAGMA table_info(runs)")}
    kinds = dict(conn.execute("SELECT name, kind FROM columns").fetchall())
    return names, kinds


def index_runs(paths: Sequence[str | Path], db: Path = DEFAULT_INDEX) -> list[str]:
    """Add (or replace) the row of every run folder under ``paths`` in ``db``; returns the
    paths of the runs written. All in one transaction: on an error nothing is changed.

    Raises:
        ReportError: a path does not exist or holds no run folder; ``db`` is no index.
    """
    roots = expand_paths([str(p) for p in paths])
    runs = [(run_dir, root) for root, found in runs_under(roots) for run_dir in found]
    now = datetime.now(timezone.utc).isoformat(timespec="seconds")
    rows: dict[str, dict[str, Any]] = {}
    for run_dir, root in runs:  # a run under two of the folders: labelled by the first
        if str(run_dir) not in rows:
            rows[str(run_dir)] = index_row(run_dir, root, now)
    conn = _connect(db)
    try:
        with conn:
            conn.execute("CREATE TABLE IF NOT EXISTS runs (path TEXT PRIMARY KEY)")
            conn.execute("CREATE TABLE IF NOT EXISTS columns (name TEXT PRIMARY KEY, kind TEXT)")
            names, kinds = _existing(conn)
            for row in rows.values():
                encoded = {k: _encode(v) for k, v in row.items()}
                for key, (_, kind) in encoded.items():
                    if key.lower() not in names:
                        conn.execute(f"ALTER TABLE runs ADD COLUMN {_quote(key)}")
                        names[key.lower()] = key
                    merged = _merge_kind(kinds.get(names[key.lower()]), kind)
                    if merged != kinds.get(names[key.lower()]):
                        kinds[names[key.lower()]] = merged
                        conn.execute(
                            "INSERT OR REPLACE INTO columns VALUES (?, ?)",
                            (names[key.lower()], merged),
                        )
                columns = ", ".join(_quote(names[k.lower()]) for k in encoded)
                marks = ", ".join("?" for _ in encoded)
                conn.execute(
                    f"INSERT OR REPLACE INTO runs ({columns}) VALUES ({marks})",
                    [v for v, _ in encoded.values()],
                )
    except sqlite3.DatabaseError as exc:
        raise ReportError(f"{db}: not a run index ({exc})") from exc
    finally:
        conn.close()
    return list(rows)


def _decode(values: pd.Series, kind: str | None) -> pd.Series:
    if kind == "bool":
        return values.map(lambda v: None if v is None or v != v else bool(v)).astype(object)
    if kind == "json":

        def load(v: Any) -> Any:
            if not isinstance(v, str):
                return v
            data = json.loads(v)
            return tuple(data) if isinstance(data, list) else data

        return values.map(load)
    return values


def read_index(db: Path) -> pd.DataFrame:
    """Every row of the index as a DataFrame (lists as tuples, booleans as bools)."""
    conn = _connect(db, readonly=True)
    try:
        frame = pd.read_sql_query("SELECT * FROM runs", conn)
        kinds = dict(conn.execute("SELECT name, kind FROM columns").fetchall())
    except (sqlite3.DatabaseError, pd.errors.DatabaseError) as exc:
        raise ReportError(f"{db}: not a run index ({str(exc).splitlines()[0]})") from exc
    finally:
        conn.close()
    return pd.DataFrame({c: _decode(frame[c], kinds.get(c)) for c in frame.columns})


BACKTICKED = re.compile(r"`([^`]+)`")


def select(frame: pd.DataFrame, where: str) -> pd.DataFrame:
    """The rows matching ``where``, a :meth:`pandas.DataFrame.query` expression (column names
    with dots in backticks). Raises ReportError naming an unknown column or a bad expression."""
    unknown = [name for name in BACKTICKED.findall(where) if name not in frame.columns]
    if unknown:
        raise ReportError(f"--where: no column {unknown[0]!r} in the index")
    try:
        return frame.query(where)
    except pd.errors.UndefinedVariableError as exc:
        name = re.search(r"name '([^']+)'", str(exc))
        raise ReportError(
            f"--where: no column {repr(name[1]) if name else where} in the index"
        ) from exc
    except Exception as exc:
        text = str(exc).strip().splitlines()
        raise ReportError(f"--where: {type(exc).__name__}: {text[0] if text else where}") from exc


def load_index(db: Path, where: str | None = None, ignore: Iterable[str] = ()) -> pd.DataFrame:
    """The runs frame of :func:`omniexp.report.load.load_runs`, from the index: the runs
    matching ``where`` (all if None), grouped the same way; ``curve``, ``layout`` and
    ``final_path`` are None (not in the index).

    Raises:
        ReportError: no index at ``db``, a bad ``where``, or no run matches.
    """
    runs = read_index(db)
    if where:
        runs = select(runs, where)
    if runs.empty:
        raise ReportError(f"{db}: no run matches --where {where!r}" if where else f"{db}: empty")
    runs = runs.reset_index(drop=True)
    runs["overrides"] = [tuple(o) if isinstance(o, tuple | list) else () for o in runs["overrides"]]
    extra: dict[str, list[Any]] = {
        "_exclude": [tuple(e) if isinstance(e, tuple | list) else () for e in runs["exclude_keys"]]
    }
    extra |= {c: [None] * len(runs) for c in (*OBJECT_COLUMNS, "curve_source") if c not in runs}
    runs = pd.concat([runs.drop(columns="exclude_keys"), pd.DataFrame(extra)], axis=1)
    runs = add_groups(runs, ignore)
    return runs.sort_values(["group", "seed"], kind="stable", ignore_index=True)
