"""``python -m omniexp.index`` and ``python -m omniexp.report --index``: a persistent SQLite
run index, read back with the real ``sqlite3``."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from test_report import config, metrics, ok_status, write_run

from omniexp.index import main as index_main
from omniexp.report import main as report_main
from omniexp.report.index import read_index

#: Final position error [m] per sweep, reward.k3 and seed 0, 1.
SWEEPS = {"a": {5: [0.40, 0.42], 20: [0.10, 0.12]}, "b": {15: [0.20, 0.22], 8: [0.30, 0.32]}}
ASK = 'SELECT path, "cfg.reward.k3", final_position_error FROM runs WHERE "cfg.reward.k3" > 10'


def sweep(root: Path, name: str) -> Path:
    """One fake sweep: 2 values of reward.k3 × 2 seeds, and one failed job."""
    for k3, errors in SWEEPS[name].items():
        for seed, error in enumerate(errors):
            write_run(
                root / name / f"reward.k3={k3}" / f"seed={seed}",
                [f"reward.k3={k3}", f"seed={seed}"],
                config(seed, float(k3)),
                ok_status(error),
                metrics(seed, error, error < 0.3),
            )
    failed = {"status": "failed", "error": "RuntimeError: boom", "wall_time_s": 0.1}
    write_run(
        root / name / "reward.k3=50" / "seed=0",
        ["reward.k3=50", "seed=0"],
        config(0, 50.0),
        failed,
        None,
    )
    return root / name


def rows(db: Path, sql: str = "SELECT * FROM runs ORDER BY path") -> list[dict]:
    conn = sqlite3.connect(db)
    conn.row_factory = sqlite3.Row
    try:
        return [dict(r) for r in conn.execute(sql)]
    finally:
        conn.close()


def test_two_sweeps_answer_k3_above_10(tmp_path: Path) -> None:
    db = tmp_path / "multirun" / "index.sqlite"
    assert index_main([str(sweep(tmp_path, "a")), "--db", str(db)]) == 0
    assert index_main([str(sweep(tmp_path, "b")), "--db", str(db)]) == 0
    assert len(rows(db)) == 10
    found = {
        (Path(r["path"]).parts[-3], r["cfg.reward.k3"], r["final_position_error"])
        for r in rows(db, ASK)
    }
    expected = {("a", 20.0, e) for e in SWEEPS["a"][20]} | {("b", 15.0, e) for e in SWEEPS["b"][15]}
    assert found == expected | {("a", 50.0, None), ("b", 50.0, None)}  # the failed jobs too
    row = rows(db, f"{ASK} AND status = 'ok' ORDER BY path")[0]
    full = rows(db, f"SELECT * FROM runs WHERE path = '{row['path']}'")[0]
    assert Path(full["path"]).is_absolute() and full["run"] == "a/reward.k3=20/seed=0"
    assert full["status"] == "ok" and full["error"] is None and full["seed"] == 0
    assert full["code_version"] == "0.1.0+git.test" and full["success"] == 1
    assert json.loads(full["overrides"]) == ["reward.k3=20", "seed=0"]
    assert json.loads(full["cfg.env.target"]) == [8.0, 7.2, 90.0]
    assert full["indexed_at"].endswith("+00:00")
    failed = rows(db, 'SELECT status, error FROM runs WHERE "cfg.reward.k3" = 50')
    assert failed == [{"status": "failed", "error": "RuntimeError: boom"}] * 2
    # read back as the runs frame: lists as tuples, booleans as bools
    frame = read_index(db)
    assert frame["cfg.env.target"].iloc[0] == (8.0, 7.2, 90.0)
    assert set(frame["success"].dropna()) == {True, False}


def test_reindexing_is_idempotent_and_a_changed_run_updates_its_row(tmp_path: Path) -> None:
    db = tmp_path / "index.sqlite"
    root = sweep(tmp_path, "a")
    assert index_main([str(root), "--db", str(db)]) == 0
    before = rows(db)
    assert index_main([str(root), str(root / "reward.k3=5"), "--db", str(db)]) == 0
    after = rows(db)
    strip = [{k: v for k, v in r.items() if k != "indexed_at"} for r in after]
    assert strip == [{k: v for k, v in r.items() if k != "indexed_at"} for r in before]
    # from an inner folder: the same rows, labelled relative to it
    assert index_main([str(root / "reward.k3=5"), "--db", str(db)]) == 0
    inner = rows(db)
    assert [r["path"] for r in inner] == [r["path"] for r in before]
    assert {r["run"] for r in inner} >= {"reward.k3=5/seed=0", "reward.k3=5/seed=1"}
    keep = ("indexed_at", "run")
    assert [{k: v for k, v in r.items() if k not in keep} for r in inner] == [
        {k: v for k, v in r.items() if k not in keep} for r in before
    ]
    # the run's files change: new metrics value, a new metric and config key
    run = root / "reward.k3=5" / "seed=1"
    result = json.loads((run / "metrics.json").read_text())
    result.update(final_position_error=0.05, new_metric=1.5)
    (run / "metrics.json").write_text(json.dumps(result))
    cfg = config(1, 5.0)
    cfg["agent"] = {"tau": 0.01}
    (run / ".hydra" / "config.yaml").write_text(json.dumps(cfg))
    assert index_main([str(run), "--db", str(db)]) == 0
    updated = {r["path"]: r for r in rows(db)}
    assert len(updated) == len(before)
    assert updated[str(run)]["final_position_error"] == 0.05
    assert updated[str(run)]["new_metric"] == 1.5 and updated[str(run)]["cfg.agent.tau"] == 0.01
    others = [r for p, r in updated.items() if p != str(run)]
    assert all(r["new_metric"] is None and r["cfg.agent.tau"] is None for r in others)
    assert {r["path"]: r["final_position_error"] for r in others} == {
        r["path"]: r["final_position_error"] for r in before if r["path"] != str(run)
    }


def test_report_from_the_index(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "index.sqlite"
    assert index_main([str(sweep(tmp_path, "a")), str(sweep(tmp_path, "b")), "--db", str(db)]) == 0
    out = tmp_path / "report"
    where = "`cfg.reward.k3` > 10 and status == 'ok'"
    args = ["--index", str(db), "--where", where, "--out", str(out), "--resamples", "200"]
    assert report_main(args) == 0
    text = capsys.readouterr().out
    assert "4 runs (4 ok, 0 failed, 0 missing) in 2 configurations; grouped by: reward.k3" in text
    assert "learning curves and trajectories skipped" in text
    assert (out / "bars_final_position_error.png").is_file()
    assert not list(out.glob("learning_curves*")) and not list(out.glob("trajectories*"))
    summary = (out / "summary.csv").read_text()
    assert "reward.k3=15" in summary and "reward.k3=20" in summary and "reward.k3=5" not in summary
    import pandas as pd

    table = pd.read_csv(out / "summary.csv")
    error = table[table["metric"] == "final_position_error"].set_index("group")["mean"]
    assert error.to_dict() == pytest.approx({"reward.k3=15": 0.21, "reward.k3=20": 0.11})
    success = table[table["metric"] == "success"].set_index("group")
    assert set(success["kind"]) == {"rate"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["index", "{tmp}/missing"], "missing: no such file or directory"),
        (["index", "{tmp}/empty"], "no run folders"),
        (
            ["report", "--index", "{db}", "--where", "`cfg.reward.k9` > 10"],
            "no column 'cfg.reward.k9'",
        ),
        (["report", "--index", "{db}", "--where", "k9 > 10"], "no column 'k9'"),
        (["report", "--index", "{db}", "--where", "`cfg.reward.k3` >"], "--where: SyntaxError"),
        (["report", "--index", "{db}", "--where", "`cfg.reward.k3` > 99"], "no run matches"),
        (["report", "--index", "{tmp}/nope.sqlite"], "no such index file"),
        (["index", "{sweep}", "--db", "{tmp}/junk.sqlite"], "not a run index"),
    ],
)
def test_bad_input_one_line_error_and_the_index_is_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    db = tmp_path / "index.sqlite"
    root = sweep(tmp_path, "a")
    assert index_main([str(root), "--db", str(db)]) == 0
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk.sqlite").write_text("not a database\n")
    before = rows(db)
    capsys.readouterr()
    command, *rest = (a.format(tmp=tmp_path, db=db, sweep=root) for a in args)
    main = index_main if command == "index" else report_main
    assert (
        main(rest + (["--db", str(db)] if command == "index" and "--db" not in rest else [])) == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert rows(db) == before
    assert (tmp_path / "junk.sqlite").read_text() == "not a database\n"


def test_a_missing_folder_among_good_ones_writes_nothing(tmp_path: Path) -> None:
    db = tmp_path / "index.sqlite"
    assert index_main([str(sweep(tmp_path, "a")), "--db", str(db)]) == 0
    before = rows(db)
    assert index_main([str(sweep(tmp_path, "b")), str(tmp_path / "gone"), "--db", str(db)]) == 2
    assert rows(db) == before


def test_the_index_reports_what_the_folders_report(tmp_path: Path) -> None:
    a, b = sweep(tmp_path, "a"), sweep(tmp_path, "b")
    db = tmp_path / "index.sqlite"
    assert index_main([str(a), str(b), "--db", str(db)]) == 0
    common = ["--no-plots", "--resamples", "200", "--out"]
    assert report_main([str(a), str(b), *common, str(tmp_path / "folders")]) == 0
    assert report_main(["--index", str(db), *common, str(tmp_path / "index")]) == 0
    folders = (tmp_path / "folders" / "summary.csv").read_text()
    assert (tmp_path / "index" / "summary.csv").read_text() == folders
