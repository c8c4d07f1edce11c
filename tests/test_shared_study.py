"""Two Optuna sweeper processes share one sqlite study (``hydra.sweeper.storage``): Optuna
numbers the trials across both, the folders carry those numbers, and the second process
proposes other points than the first (its sampler is seeded with its first trial number)."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

import pytest
import yaml

pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")

from omniexp.errors import ConfigError  # after the skip: omniexp.optuna_sweeper needs the plugin
from omniexp.optuna_sweeper import check_storage

OLD_OPTUNA_NEW_SQLALCHEMY = (
    int(version("optuna").split(".")[0]) < 3 and int(version("sqlalchemy").split(".")[0]) >= 2
)
needs_sqlalchemy_1 = pytest.mark.skipif(
    OLD_OPTUNA_NEW_SQLALCHEMY,
    reason=f"optuna {version('optuna')} storage needs SQLAlchemy<2, found "
    f'{version("sqlalchemy")}: pip install -e ".[launchers]"',
)
PARAMS = [f"reward.k{i}" for i in range(3, 7)]


def launch(*args: str, cwd: Path) -> subprocess.Popen[str]:
    """Start ``python -m omniexp.run ARGS`` (output in pipes)."""
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    return subprocess.Popen(
        [sys.executable, "-m", "omniexp.run", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def study_trials(db: Path) -> dict[int, dict[str, Any]]:
    """Trial number -> state, params and value, read from the sqlite file itself."""
    with sqlite3.connect(db) as con:
        trials = {
            number: {"state": state, "params": {}, "id": trial_id}
            for trial_id, number, state in con.execute("SELECT trial_id, number, state FROM trials")
        }
        by_id = {t["id"]: t for t in trials.values()}
        for trial_id, name, value in con.execute(
            "SELECT trial_id, param_name, param_value FROM trial_params"
        ):
            by_id[trial_id]["params"][name] = value
        for trial_id, value in con.execute("SELECT trial_id, value FROM trial_values"):
            by_id[trial_id]["value"] = value
    return trials


def started_trials(db: Path) -> int:
    try:
        with sqlite3.connect(db) as con:
            return int(con.execute("SELECT count(*) FROM trials").fetchone()[0])
    except sqlite3.OperationalError:  # no file or no tables yet
        return 0


@pytest.mark.slow
@needs_sqlalchemy_1
def test_two_processes_share_one_study_and_propose_different_points(tmp_path: Path) -> None:
    db = tmp_path / "study.db"
    common = [
        "-m",
        "hparams_search=optuna_k3_k6",
        "experiment=smoke",
        "hydra.sweeper.n_trials=2",
        f"hydra.sweeper.storage=sqlite:///{db}",
    ]
    first = launch(*common, f"hydra.sweep.dir={tmp_path / 'w0'}", cwd=tmp_path)
    deadline = time.monotonic() + 60
    while started_trials(db) == 0 and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)  # the second joins once the study exists (both at once race to create it)
    second = launch(*common, f"hydra.sweep.dir={tmp_path / 'w1'}", cwd=tmp_path)
    for proc in (first, second):
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, err[-2000:]

    trials = study_trials(db)
    assert sorted(trials) == [0, 1, 2, 3]
    assert all(t["state"] == "COMPLETE" for t in trials.values())
    points = {json.dumps(t["params"], sort_keys=True) for t in trials.values()}
    assert len(points) == 4  # the second process does not repeat the first one's points

    folders = sorted(tmp_path.glob("w*/trial=*/seed=0"))
    numbers = sorted(int(run.parent.name.split(",")[0].removeprefix("trial=")) for run in folders)
    assert numbers == [0, 1, 2, 3]  # Optuna's trial numbers, not 0, 1 in each process
    for run in folders:
        trial = trials[int(run.parent.name.split(",")[0].removeprefix("trial="))]
        cfg = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())
        assert {key: cfg["reward"][key.split(".")[1]] for key in PARAMS} == trial["params"]
        status = json.loads((run / "status.json").read_text())
        assert status["objective"] == pytest.approx(trial["value"])
    assert {run.parents[1].name for run in folders} == {"w0", "w1"}


def test_storage_with_sqlalchemy_2_and_optuna_2_is_refused_with_the_fix(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import omniexp.optuna_sweeper as sweeper

    versions = {"optuna": "2.10.1", "sqlalchemy": "2.1.10"}
    monkeypatch.setattr(sweeper, "version", versions.__getitem__)
    check_storage(None)  # no storage: nothing to check
    with pytest.raises(ConfigError, match=r"needs SQLAlchemy<2, found 2\.1\.10 — pip install"):
        check_storage("sqlite:///study.db")
    versions["sqlalchemy"] = "1.4.54"
    check_storage("sqlite:///study.db")
