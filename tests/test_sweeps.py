"""Real ``-m`` sweeps with tiny budgets: job folders, status.json, a failing job, skip_done,
the joblib and submitit launchers, and Optuna over k3..k6."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from conftest import run_cli

#: The conftest TINY budget as a preset, so job folders show only the swept keys.
SMOKE = "experiment=smoke"


def read(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def last_line(text: str) -> str:
    return [line for line in text.splitlines() if line.strip()][-1]


def job_dirs(sweep: Path) -> list[str]:
    return sorted(str(p.parent.relative_to(sweep)) for p in sweep.rglob(".hydra"))


@pytest.mark.slow
def test_sweep_names_jobs_and_skip_done_skips_finished_ones(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    args = ["-m", SMOKE, "reward.k3=5,10", "seed=0,1", f"hydra.sweep.dir={sweep}"]
    proc = run_cli(*args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    expected = [f"experiment=smoke,reward.k3={k}/seed={s}" for k in (10, 5) for s in (0, 1)]
    assert job_dirs(sweep) == expected
    for name in expected:
        status = read(sweep / name / "status.json")
        assert status["status"] == "ok" and status["error"] is None
        metrics = read(sweep / name / "metrics.json")
        assert metrics["env_steps"] == 300 and metrics["seed"] == int(name[-1])
        assert status["objective"] == metrics["final_position_error"]
    assert not (tmp_path / "multirun").exists()
    assert f"sweep: 4 jobs, 4 ok, 0 failed, 0 skipped (already done) in {sweep}" in proc.stdout
    assert f"report: python -m omniexp.report {sweep}" in proc.stdout
    stamps = {p: p.stat().st_mtime_ns for p in sweep.rglob("*") if p.suffix in {".json", ".pt"}}

    again = run_cli(*args, "trainer.skip_done=true", cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.count("already done, skipped") == 4
    assert "sweep: 4 jobs, 0 ok, 0 failed, 4 skipped (already done)" in again.stdout
    assert job_dirs(sweep) == expected  # skip_done is not part of the folder name
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps

    # each run's own config record, which Hydra's relaunch did not touch
    record = sweep / expected[0] / "resolved_config.yaml"
    stored = yaml.safe_load(record.read_text())
    assert stored["reward"]["k3"] == 10 and stored["seed"] == 0 and "hydra" not in stored
    assert stored["reward"]["terms"]["target_region"]["k3"] == 10  # interpolation resolved
    # a finished run trained with another config is refused, not skipped, and kept as it is
    stored["agent"]["tau"] = 0.5
    record.write_text(yaml.safe_dump(stored))
    refused = run_cli(*args, "trainer.skip_done=true", cwd=tmp_path)
    assert refused.returncode == 2
    line = last_line(refused.stderr)
    assert line.startswith("error: trainer.skip_done: ") and "agent.tau: 0.5 -> 0.001" in line
    assert refused.stdout.count("already done, skipped") == 3
    assert "sweep: 4 jobs, 0 ok, 1 failed, 3 skipped (already done)" in refused.stdout
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


@pytest.mark.slow
def test_failing_job_keeps_the_other_jobs_results(tmp_path: Path) -> None:
    """400 obstacles pass validation but cannot be placed: a ConfigError inside the job."""
    sweep = tmp_path / "sweep"
    proc = run_cli(
        "-m", SMOKE, "env.obstacles.count=400,4", f"hydra.sweep.dir={sweep}", cwd=tmp_path
    )
    assert proc.returncode == 2
    assert last_line(proc.stderr).startswith("error: env.obstacles: could not place 400")
    failed = sweep / "env.obstacles.count=400,experiment=smoke" / "seed=0"
    status = read(failed / "status.json")
    assert status["status"] == "failed" and "could not place 400" in status["error"]
    assert status["wall_time_s"] >= 0
    assert not (failed / "metrics.json").exists()
    ok = sweep / "env.obstacles.count=4,experiment=smoke" / "seed=0"  # launched after the failure
    assert read(ok / "status.json")["status"] == "ok"
    assert read(ok / "metrics.json")["env_steps"] == 300
    # the summary comes although Hydra skips on_multirun_end after a failed job
    assert f"sweep: 2 jobs, 1 ok, 1 failed, 0 skipped (already done) in {sweep}" in proc.stdout
    assert f"  failed: {failed.relative_to(sweep)}: env.obstacles: could not place" in proc.stdout
    assert proc.stdout.splitlines()[-1] == f"report: python -m omniexp.report {sweep}"


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["parallel", "submitit"])
def test_launcher_runs_a_two_job_sweep(tmp_path: Path, launcher: str) -> None:
    sweep = tmp_path / "sweep"
    proc = run_cli(
        "-m",
        f"hydra/launcher={launcher}",
        SMOKE,
        "seed=0,1",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    runs = [sweep / "experiment=smoke" / f"seed={s}" for s in (0, 1)]
    for seed, run in enumerate(runs):
        assert read(run / "status.json")["status"] == "ok"
        assert read(run / "metrics.json")["seed"] == seed
    overrides = yaml.safe_load((runs[0] / ".hydra" / "overrides.yaml").read_text())
    assert f"hydra/launcher={launcher}" not in overrides  # task overrides only
    hydra_cfg = yaml.safe_load((runs[0] / ".hydra" / "hydra.yaml").read_text())
    assert hydra_cfg["hydra"]["runtime"]["choices"]["hydra/launcher"] == launcher
    assert "sweep: 2 jobs, 2 ok, 0 failed, 0 skipped" in proc.stdout  # jobs in other processes
    if launcher == "submitit":
        assert list((sweep / ".submitit").glob("*/*_result.pkl"))  # ran through submitit


@pytest.mark.slow
def test_optuna_runs_three_trials_and_records_the_best(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    proc = run_cli(
        "-m",
        "hparams_search=optuna_k3_k6",
        SMOKE,
        "hydra.sweeper.n_trials=3",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    trials = sorted(sweep.glob("trial=*/seed=0"))
    assert len(trials) == 3
    values = {}
    for run in trials:
        assert read(run / "status.json")["status"] == "ok"
        cfg = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())
        params = {f"reward.k{i}": cfg["reward"][f"k{i}"] for i in range(3, 7)}
        values[json.dumps(params)] = read(run / "metrics.json")["final_position_error"]
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert best["best_value"] == pytest.approx(min(values.values()))
    assert json.loads(min(values, key=values.__getitem__)) == best["best_params"]
    assert "sweep: 3 jobs, 3 ok, 0 failed, 0 skipped" in proc.stdout
    assert f"best trial: {sweep / 'optimization_results.yaml'}" in proc.stdout
    assert "alembic" not in proc.stdout + proc.stderr  # the storage set-up's INFO lines
