"""What a run and a sweep tell the user: the run folder, the result line and the TensorBoard
command (console and omniexp.log), the sweep summary with any launcher, the install hint for
a launcher preset without its plugin, and no sweeper set-up noise."""

from __future__ import annotations

import itertools
import json
import os
import re
from pathlib import Path

import pytest
from conftest import TINY, main_error_lines, run_cli
from hydra.core.config_store import ConfigStore
from hydra.core.plugins import Plugins
from hydra.plugins.launcher import Launcher

from omniexp.summary import count_jobs, job_stamps, outcome, result_line, sweep_lines

METRICS = {
    "final_position_error": 0.00342,
    "orientation_error_deg": 0.171,
    "success": True,
    "collision": False,
    "out_of_map": False,
    "termination": "pose_reached",
    "episode_length": 230,
    "env_steps": 150000,
    "wall_time_s": 612.4,
    "steps_per_second": 244.9,
}


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({}, "success (ended by pose_reached after 230 steps)"),
        ({"termination": "truncated"}, "success (truncated at the step limit after 230 steps)"),
        ({"success": False, "collision": True}, "no success: collision after 230 steps"),
        ({"success": False, "out_of_map": True}, "no success: out of map after 230 steps"),
        (
            {"success": False, "termination": "distance_increase"},
            "no success: outside d0, ended by distance_increase after 230 steps",
        ),
        (
            {"success": False, "termination": "truncated"},
            "no success: outside d0, truncated at the step limit after 230 steps",
        ),
    ],
)
def test_outcome_says_success_or_why_not(changes: dict[str, object], expected: str) -> None:
    assert outcome({**METRICS, **changes}) == expected


def test_result_line() -> None:
    assert result_line(METRICS, 650.0) == (
        "result: final position error 0.00342 m, orientation error 0.171 deg, success (ended "
        "by pose_reached after 230 steps); wall time: 150000 steps in 612.4 s (245 steps/s), "
        "650.0 s in all"
    )
    best = result_line({**METRICS, "selected_step": 120000})
    assert best.startswith("result (best evaluated policy, step 120000): final position")
    target = result_line({**METRICS, "selected_step": 150000, "selected_actor": "target"})
    assert target.startswith("result (target actor, step 150000): final position")


def messages(text: str) -> list[str]:
    """The omniexp.summary lines of a console or omniexp.log, without Hydra's prefix."""
    return re.findall(r"\[omniexp\.summary\]\[INFO\] - (.*)", text)


def test_run_prints_folder_result_and_tensorboard_also_in_its_log(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    assert "trainer.progress=false" in TINY  # the lines do not depend on the progress bar
    proc = run_cli(*TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    printed = messages(proc.stdout)
    assert len(printed) == 3, proc.stdout
    assert printed[0] == f"run folder: {run_dir}"
    metrics = json.loads((run_dir / "metrics.json").read_text())
    wall = json.loads((run_dir / "status.json").read_text())["wall_time_s"]
    assert printed[1] == result_line(metrics, wall)
    assert f"final position error {metrics['final_position_error']:.3g} m" in printed[1]
    assert "steps in" in printed[1] and "steps/s" in printed[1]
    assert printed[2] == f"tensorboard --logdir {run_dir / 'tb'}"
    assert messages((run_dir / "omniexp.log").read_text()) == printed


def summary_line(stdout: str) -> str:
    (line,) = [line for line in stdout.splitlines() if line.startswith("sweep: ")]
    return line


def test_sweep_summary_with_the_population_launcher(tmp_path: Path) -> None:
    """One population of four members (in this process), two of them with a bad value."""
    sweep = tmp_path / "sweep"
    proc = run_cli(
        "-m",
        "hydra/launcher=population",
        "hydra.launcher.processes=1",
        *TINY,
        "seed=0,1",
        "reward.k3=10,-1",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp_path,
    )
    assert proc.returncode != 0
    expected = f"sweep: 4 jobs, 2 ok, 2 failed, 0 skipped (already done) in {sweep}"
    assert summary_line(proc.stdout) == expected
    failed = [line for line in proc.stdout.splitlines() if line.startswith("  failed: ")]
    assert len(failed) == 2 and all("reward.k3=-1" in line for line in failed)
    assert proc.stdout.splitlines()[-1] == f"report: python -m omniexp.report {sweep}"


def test_count_jobs_from_the_job_folders(tmp_path: Path) -> None:
    """ok / failed / skipped from what one launch wrote: a rewritten .hydra/ and status.json."""
    clock = itertools.count(1_700_000_000 * 10**9, 10**9)  # distinct mtimes, 1 s apart

    def write(path: Path, text: str) -> None:
        path.write_text(text)
        stamp = next(clock)
        os.utime(path, ns=(stamp, stamp))

    def job(name: str, status: str | None) -> Path:
        d = tmp_path / name
        (d / ".hydra").mkdir(parents=True, exist_ok=True)
        write(d / ".hydra" / "overrides.yaml", f"- {name}\n")
        if status:
            write(d / "status.json", json.dumps({"status": status}))
        return d

    done, old = job("done", "ok"), job("old", "ok")
    (done / "tb").mkdir()
    before = job_stamps(tmp_path)
    job("done", None)  # relaunched, skipped: status.json untouched
    new, bad, killed = job("new", "ok"), job("bad", "failed"), job("killed", None)
    refused = job("refused", None)  # relaunched, status ok untouched, but its job failed
    counts = count_jobs(before, job_stamps(tmp_path), failed_here={refused})
    assert counts == {"ok": [new], "failed": [bad, killed, refused], "skipped": [done]}
    assert old not in [j for jobs in counts.values() for j in jobs]  # not part of this launch


def test_sweep_lines(tmp_path: Path) -> None:
    jobs = [tmp_path / f"k3={k}" / "seed=0" for k in range(4)]
    for job in jobs:
        job.mkdir(parents=True)
        (job / "status.json").write_text(json.dumps({"status": "failed", "error": "boom"}))
    one = sweep_lines(tmp_path, {"ok": jobs[:1], "failed": [], "skipped": []})
    assert one == [
        f"sweep: 1 job, 1 ok, 0 failed, 0 skipped (already done) in {tmp_path}",
        f"report: python -m omniexp.report {tmp_path}",
    ]
    lines = sweep_lines(tmp_path, {"ok": [], "failed": jobs, "skipped": []}, shown=2)
    assert lines[1:4] == [
        "  failed: k3=0/seed=0: boom",
        "  failed: k3=1/seed=0: boom",
        "  ... and 2 more failed jobs",
    ]


@pytest.mark.parametrize(
    ("override", "removed", "package"),
    [
        ("hydra/launcher=parallel", "launcher/joblib.yaml", "hydra-joblib-launcher"),
        ("hydra/launcher=slurm", "launcher/submitit_slurm.yaml", "hydra-submitit-launcher"),
        ("hparams_search=optuna_k3_k6", "sweeper/optuna.yaml", "hydra-optuna-sweeper"),
    ],
)
def test_launcher_preset_without_its_plugin_says_what_to_install(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    override: str,
    removed: str,
    package: str,
) -> None:
    """The plugin's config taken out of Hydra's ConfigStore, as if it were not installed."""
    Plugins.instance().discover(Launcher)  # the plugins have registered their configs
    group, name = removed.split("/")
    monkeypatch.delitem(ConfigStore.instance().repo["hydra"][group], name)
    err = main_error_lines(["-m", override, "seed=0,1"], tmp_path, monkeypatch, capsys)
    assert err == [
        f"error: hydra/{removed.removesuffix('.yaml')}: not found; it comes with the Hydra "
        f'plugin {package} — pip install "omniexp[launchers]"'
    ]
    assert not list(tmp_path.iterdir())  # nothing launched
