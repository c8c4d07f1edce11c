"""``hydra/launcher=slurm`` through its real submission path (hydra-submitit-launcher,
submitit's SlurmExecutor, an sbatch array) against fake SLURM commands on PATH
(tests/fake_slurm.py) that run the submitted script on this machine."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from conftest import run_cli
from fake_slurm import install

pytest.importorskip("hydra_plugins.hydra_submitit_launcher")


@pytest.mark.slow
def test_slurm_preset_submits_an_array_whose_jobs_run_and_write_metrics(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    state = tmp_path / "slurm"
    install(tmp_path / "bin", state)
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}")
    sweep = tmp_path / "sweep"
    proc = run_cli(
        "-m",
        "hydra/launcher=slurm",
        "experiment=smoke",
        "seed=0,1",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
        timeout=240,
    )
    if proc.returncode != 0:  # what the jobs said, for a failure that only shows under load
        logs = sorted((sweep / ".submitit").rglob("*_log.*")) if sweep.exists() else []
        states = {p.stem: p.read_text() for p in state.glob("*.state")}
        tails = "".join(f"\n--- {p.name}: {p.read_text()[-1500:]}" for p in logs)
        pytest.fail(f"{proc.stderr[-2000:]}\nstates: {states}{tails}")

    # one sbatch call: an array of the two jobs with the preset's resources
    (submitted,) = [json.loads(p.read_text()) for p in state.glob("*.json")]
    assert submitted["array"] == "0-1%2"
    assert submitted["job-name"] == "omniexp"
    assert submitted["cpus-per-task"] == "1" and submitted["time"] == "240"
    assert submitted["mem"] == "4GB"
    job_id = submitted["job_id"]
    # the launcher returns once the results are pickled; the scripts end just after
    deadline = time.monotonic() + 30
    states: dict[str, str] = {}
    while time.monotonic() < deadline:
        states = {p.stem: p.read_text() for p in state.glob("*.state")}
        if set(states.values()) == {"COMPLETED"}:
            break
        time.sleep(0.2)
    assert states == {f"{job_id}_0": "COMPLETED", f"{job_id}_1": "COMPLETED"}
    for seed in (0, 1):
        run = sweep / "experiment=smoke" / f"seed={seed}"
        status = json.loads((run / "status.json").read_text())
        metrics = json.loads((run / "metrics.json").read_text())
        assert status["status"] == "ok" and metrics["seed"] == seed
        assert metrics["env_steps"] == 300
        assert status["objective"] == metrics["final_position_error"]
        # the job ran as array task <seed> of the submission, through srun's log files
        logs = sweep / ".submitit" / f"{job_id}_{seed}"
        assert (logs / f"{job_id}_{seed}_0_result.pkl").exists()
        assert f"run folder: {run}" in (logs / f"{job_id}_{seed}_0_log.out").read_text()
    assert "sweep: 2 jobs, 2 ok, 0 failed, 0 skipped" in proc.stdout
