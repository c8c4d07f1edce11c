"""``python -m omniexp.report``: loading run folders, statistics, tables, plots, the CLI."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import TINY, run_cli
from scipy import stats

from omniexp.report import bootstrap_ci, load_runs, main, summarize
from omniexp.report.tables import table5, table6

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: Final position errors [m] and success flags of the fake sweep, per k3 and seed 0, 1, 2.
ERRORS = {"5": [0.41, 0.45, 0.52], "10": [0.05, 0.30, 0.12]}
SUCCESS = {"5": [True, True, False], "10": [True, True, True]}


def config(seed: int, k3: float = 10.0, target_deg: float = 90.0) -> dict[str, Any]:
    """A realistic subset of a resolved ``.hydra/config.yaml`` (with one interpolation)."""
    return {
        "seed": seed,
        "env": {
            "dt": 0.1,
            "width": 10.0,
            "height": 10.0,
            "start": [2.0, 2.0, 0.0],
            "target": [8.0, 7.2, target_deg],
            "d0": 0.5,
            "max_episode_steps": 100,
            "obstacles": {"count": 1, "layout_seed": 0},
        },
        "reward": {
            "k3": k3,
            "k6": 3.0,
            "terms": {"target_region": {"_target_": "TargetRegionBonus", "k3": "${reward.k3}"}},
        },
        "trainer": {"total_steps": 300, "eval_interval": 150, "skip_done": False},
    }


def metrics(seed: int, error: float, success: bool, reached_deg: float = 92.0) -> dict[str, Any]:
    """metrics.json as run.py writes it."""
    return {
        "final_position_error": error,
        "min_distance": error * 0.9,
        "orientation_error_deg": abs((reached_deg - 90.0 + 180.0) % 360.0 - 180.0),
        "final_orientation_deg": (reached_deg + 180.0) % 360.0 - 180.0,
        "success": success,
        "collision": False,
        "out_of_map": False,
        "terminated": True,
        "termination": "distance_increase",
        "episode_length": 80,
        "path_length": 7.9,
        "wheel_speed_change": 0.3,
        "return": -1500.0 + 100 * seed,
        "q_start": -10.0,
        "wall_time_s": 2.0,
        "steps_per_second": 150.0,
        "env_steps": 300,
        "episodes": 3,
        "seed": seed,
        "resumed": False,
        "code_version": "0.1.0+git.test",
    }


def write_run(
    run_dir: Path,
    overrides: list[str],
    cfg: dict[str, Any],
    status: dict[str, Any] | None,
    result: dict[str, Any] | None,
    curve: str | None = "jsonl",
) -> None:
    """Write one run folder in the documented formats (see the team brief)."""
    hydra_dir = run_dir / ".hydra"
    hydra_dir.mkdir(parents=True)
    (hydra_dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    (hydra_dir / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    exclude = {"override_dirname": {"exclude_keys": ["seed", "trainer.skip_done"]}}
    (hydra_dir / "hydra.yaml").write_text(yaml.safe_dump({"hydra": {"job": {"config": exclude}}}))
    if status is not None:
        (run_dir / "status.json").write_text(json.dumps(status))
    if result is None:
        return
    (run_dir / "metrics.json").write_text(json.dumps(result))
    error = result["final_position_error"]
    evals = [
        {"step": 150, "final_position_error": error + 2.0, "orientation_error_deg": 40.0},
        {"step": 300, "final_position_error": error, "orientation_error_deg": 2.0},
    ]
    if curve == "jsonl":
        lines = "".join(json.dumps({**e, "success": 0.0}) + "\n" for e in evals)
        (run_dir / "evaluations.jsonl").write_text(lines)
    elif curve == "tb":
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"))
        for e in evals:
            for key in ("final_position_error", "orientation_error_deg"):
                writer.add_scalar(f"eval/{key}", e[key], e["step"])
        writer.close()
    target = cfg["env"]["target"]
    layout = {
        "width": 10.0,
        "height": 10.0,
        "robot_radius": 0.125,
        "obstacles": [{"x": 5.0, "y": 4.0, "radius": 0.8}],
        "start": [2.0, 2.0, 0.0],
        "target": target,
        "d0": 0.5,
        "layout_seed": 0,
    }
    (run_dir / "layout.json").write_text(json.dumps(layout))
    t = np.linspace(0.0, 1.0, 81)[:, None]
    path = (1 - t) * np.array([2.0, 2.0, 0.0]) + t * np.array([8.0 - error, 7.2, 1.5])
    np.save(run_dir / "final_path.npy", path)


def ok_status(value: float) -> dict[str, Any]:
    return {"status": "ok", "error": None, "wall_time_s": 3.0, "objective": value}


@pytest.fixture
def fake_sweep(tmp_path: Path) -> Path:
    """2 configurations × 3 seeds, one failed job (k3=10, seed 3), one missing (k3=5, seed 3);
    one run has TensorBoard scalars instead of evaluations.jsonl."""
    root = tmp_path / "multirun" / "2026-01-01" / "12-00-00"
    for k3, errors in ERRORS.items():
        for seed, error in enumerate(errors):
            overrides = ["trainer.total_steps=300", f"reward.k3={k3}", f"seed={seed}"]
            if seed == 2:
                overrides.insert(0, "trainer.skip_done=true")  # bookkeeping: same group
            write_run(
                root / f"reward.k3={k3},trainer.total_steps=300" / f"seed={seed}",
                overrides,
                config(seed, float(k3)),
                ok_status(error),
                metrics(seed, error, SUCCESS[k3][seed]),
                curve="tb" if (k3, seed) == ("10", 2) else "jsonl",
            )
    failed = {"status": "failed", "error": "RuntimeError: CUDA out of memory", "wall_time_s": 0.1}
    write_run(
        root / "reward.k3=10,trainer.total_steps=300" / "seed=3",
        ["trainer.total_steps=300", "reward.k3=10", "seed=3"],
        config(3, 10.0),
        failed,
        None,
    )
    write_run(
        root / "reward.k3=5,trainer.total_steps=300" / "seed=3",
        ["trainer.total_steps=300", "reward.k3=5", "seed=3"],
        config(3, 5.0),
        None,
        None,
    )
    return root


def test_load_runs_one_row_per_folder(fake_sweep: Path) -> None:
    runs = load_runs([fake_sweep])
    assert len(runs) == 8
    assert runs["status"].value_counts().to_dict() == {"ok": 6, "failed": 1, "missing": 1}
    assert list(runs["group"].cat.categories) == ["reward.k3=5", "reward.k3=10"]
    assert runs.attrs["varying"] == ["reward.k3"]
    assert runs.attrs["common"] == ["trainer.total_steps=300"]
    assert runs.groupby("group", observed=True).size().to_dict() == {
        "reward.k3=5": 4,
        "reward.k3=10": 4,
    }
    assert (runs["cfg.reward.terms.target_region.k3"] == runs["cfg.reward.k3"]).all()
    failed = runs[runs["status"] == "failed"].iloc[0]
    assert failed["error"] == "RuntimeError: CUDA out of memory" and failed["seed"] == 3
    tb_run = runs[runs["run"] == "reward.k3=10,trainer.total_steps=300/seed=2"].iloc[0]
    assert tb_run["curve_source"] == "tensorboard"
    assert tb_run["curve"]["step"].tolist() == [150, 300]
    assert tb_run["curve"]["final_position_error"].iloc[-1] == pytest.approx(0.12, abs=1e-6)
    ok = runs[runs["status"] == "ok"]
    assert all(p.shape == (81, 3) for p in ok["final_path"])
    assert runs["target_deg"].eq(90.0).all()
    single = load_runs([fake_sweep / "reward.k3=5,trainer.total_steps=300" / "seed=0"])
    assert single[["run", "group", "status"]].values.tolist() == [["seed=0", "all", "ok"]]


def test_summary_matches_scipy(fake_sweep: Path) -> None:
    runs = load_runs([fake_sweep])
    summary = summarize(runs, ["final_position_error", "success"], n_resamples=2000, seed=0)
    assert summary["group"].astype(str).tolist() == ["reward.k3=5"] * 2 + ["reward.k3=10"] * 2
    for k3, errors in ERRORS.items():
        x = np.array(errors)
        row = summary[(summary["group"] == f"reward.k3={k3}")].set_index("metric")
        err = row.loc["final_position_error"]
        assert err["n"] == 3 and err["kind"] == "value"
        assert err["mean"] == pytest.approx(x.mean())
        assert err["std"] == pytest.approx(x.std(ddof=1))
        assert err["iqm"] == pytest.approx(stats.trim_mean(x, 0.25))
        for name, func in (
            ("mean", np.mean),
            ("iqm", lambda v, axis: stats.trim_mean(v, 0.25, axis=axis)),
        ):
            ci = stats.bootstrap(
                (x,), func, n_resamples=2000, method="percentile", rng=np.random.default_rng(0)
            ).confidence_interval
            assert (err[f"{name}_ci_low"], err[f"{name}_ci_high"]) == pytest.approx(
                (ci.low, ci.high)
            )
        success = row.loc["success"]
        assert success["kind"] == "rate"
        assert success["mean"] == pytest.approx(np.mean(SUCCESS[k3]))
        assert np.isnan(success["iqm"])


def test_ablation_view_groups_by_any_column(fake_sweep: Path) -> None:
    runs = load_runs([fake_sweep])
    summary = summarize(runs, ["return"], by=["ov.reward.k3", "cfg.env.d0"])
    assert summary[["ov.reward.k3", "n"]].values.tolist() == [["10", 3], ["5", 3]]


def test_stratified_bootstrap_resamples_within_strata() -> None:
    a, b = np.array([0.1, 0.4, 0.2, 0.3]), np.array([2.0, 2.5, 3.0])

    def pooled_mean(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(np.concatenate([x, y], axis=-1), axis=-1)

    expected = stats.bootstrap(
        (a, b), pooled_mean, n_resamples=1000, method="percentile", rng=np.random.default_rng(3)
    ).confidence_interval
    assert bootstrap_ci([a, b], "mean", n_resamples=1000, seed=3) == pytest.approx(
        (expected.low, expected.high)
    )
    # a one-seed stratum resamples to itself; with no multi-seed stratum there is no CI
    low, high = bootstrap_ci([a, np.array([5.0])], "mean", n_resamples=1000)
    assert low >= (a.min() * 4 + 5.0) / 5 and high <= (a.max() * 4 + 5.0) / 5
    assert np.isnan(bootstrap_ci([np.array([1.0]), np.array([2.0])], "mean")).all()


def test_cli_writes_tables_and_plots(fake_sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(fake_sweep), "--resamples", "500"]) == 0
    printed = capsys.readouterr().out
    assert "### final_position_error" in printed and "### success (rate over seeds)" in printed
    assert "RuntimeError: CUDA out of memory" in printed
    assert "Missing runs (1)" in printed and "no status.json" in printed
    out = fake_sweep / "report"
    summary = pd.read_csv(out / "summary.csv")
    fpe = summary[summary["metric"] == "final_position_error"].set_index("group")
    assert fpe.loc["reward.k3=10", "mean"] == pytest.approx(np.mean(ERRORS["10"]))
    assert fpe["n"].tolist() == [3, 3]
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 8 and set(runs["status"]) == {"ok", "failed", "missing"}
    assert "| reward.k3=10 | 3 |" in (out / "summary.md").read_text()
    pngs = ["learning_curves.png", "bars_final_position_error.png", "bars_success.png"]
    pngs += ["trajectories_00_reward.k3=5.png", "trajectories_01_reward.k3=10.png"]
    for name in pngs:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC, name


def test_cli_glob_and_out(fake_sweep: Path, tmp_path: Path) -> None:
    pattern = str(fake_sweep.parent / "*")
    assert main([pattern, "--out", str(tmp_path / "rep"), "--no-plots"]) == 0
    assert (tmp_path / "rep" / "summary.csv").exists()
    assert not list((tmp_path / "rep").glob("*.png"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{empty}"], "no run folders"),
        (["{tmp}/nope"], "no such file or directory"),
        (
            ["{sweep}", "--metrics", "speed"],
            "--metrics: must be metrics.json keys (e.g. final_position_error",
        ),
        (
            ["{sweep}", "--metrics", "termination"],
            "--metrics: must be a numeric metric, got 'termination'",
        ),
    ],
)
def test_cli_bad_input_one_line_error(
    fake_sweep: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    message: str,
) -> None:
    (tmp_path / "empty").mkdir()
    paths = {"empty": tmp_path / "empty", "tmp": tmp_path, "sweep": fake_sweep}
    assert main([a.format(**paths) for a in args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def paper_sweep(root: Path) -> Path:
    """Folders as ``experiment=table5`` / ``experiment=table6`` lay them out: Table 5 with
    method=paper_previous/paper_proposed × 3 seeds, Table 6 with 3 target orientations."""
    previous, proposed = [0.41, 0.46, 0.44], [0.04, 0.37, 0.13]
    for name, errors in (("paper_previous", previous), ("paper_proposed", proposed)):
        for seed, error in enumerate(errors):
            write_run(
                root / "t5" / f"experiment=table5,method={name}" / f"seed={seed}",
                ["experiment=table5", f"method={name}", f"seed={seed}"],
                config(seed),
                ok_status(error),
                metrics(seed, error, True),
            )
    for target, reached, seeds in ((30, [34.0], 1), (60, [58.0, 59.0], 2), (300, [-54.5], 1)):
        for seed in range(seeds):
            result = metrics(seed, 0.1, True)
            signed = (reached[seed] - target + 180.0) % 360.0 - 180.0
            result.update(
                final_orientation_deg=(reached[seed] + 180.0) % 360.0 - 180.0,
                orientation_error_deg=abs(signed),
            )
            write_run(
                root / "t6" / f"env.target.2={target},experiment=table6" / f"seed={seed}",
                ["experiment=table6", f"env.target.2={target}", f"seed={seed}"],
                config(seed, target_deg=float(target)),
                ok_status(0.1),
                result,
            )
    return root


def test_table5_and_table6_layout(tmp_path: Path) -> None:
    root = paper_sweep(tmp_path)
    t5 = table5(load_runs([root / "t5"]))
    assert list(t5.columns) == ["No", "Seed", "Previous algorithm", "Proposed algorithm"]
    assert t5["No"].tolist() == ["1", "2", "3", "Average"]
    assert t5.iloc[-1]["Previous algorithm"] == pytest.approx(np.mean([0.41, 0.46, 0.44]))
    assert t5.iloc[-1]["Proposed algorithm"] == pytest.approx(np.mean([0.04, 0.37, 0.13]))
    (t6,) = table6(load_runs([root / "t6"])).values()
    assert t6["Target value (°)"].tolist() == ["30", "60", "300", "-"]
    assert t6["Reached value (°)"].tolist()[:3] == pytest.approx([34.0, 58.5, 305.5])
    assert t6["Error (°)"].tolist() == pytest.approx([4.0, 1.5, 5.5, np.mean([4.0, 1.5, 5.5])])
    assert t6["Seeds"].tolist() == ["1", "2", "1", "4"]


def test_cli_paper_format(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = paper_sweep(tmp_path)
    assert main([str(root / "t5"), "--format", "paper", "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "### Table 5. Position Error from Target point [m]" in printed
    assert "| No | Seed | Previous algorithm | Proposed algorithm |" in printed
    assert "| Average | - | 0.436667 | 0.180000 |" in printed
    assert "### Table 6\n\nnot available: Table 6 needs runs with at least two" in printed
    assert (root / "t5" / "report" / "table5.csv").exists()
    assert main([str(root / "t6"), "--format", "paper", "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "| No | Target value (°) | Reached value (°) | Error (°) | Seeds |" in printed
    assert "not available: Table 5 needs exactly two configurations" in printed


@pytest.mark.slow
def test_report_over_real_sweep_with_failing_job(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A real ``-m`` sweep: 2 configurations × seeds 0, 1 train; seed=-1 fails validation."""
    sweep = tmp_path / "sweep"
    sweep_args = ["reward.k3=5,10", "seed=0,1,-1", f"hydra.sweep.dir={sweep}"]
    proc = run_cli("-m", *TINY, *sweep_args, cwd=tmp_path)
    assert "seed: must be an integer in [0, 4294967295]" in proc.stderr
    assert main([str(sweep), "--format", "paper", "--resamples", "200"]) == 0
    printed = capsys.readouterr().out
    assert "6 runs (4 ok, 2 failed, 0 missing) in 2 configurations; grouped by: reward.k3" in (
        printed
    )
    assert printed.count("seed: must be an integer in [0, 4294967295], got -1") == 2
    assert "### Table 5\n\nnot available" in printed
    summary = pd.read_csv(sweep / "report" / "summary.csv")
    fpe = summary[summary["metric"] == "final_position_error"]
    assert fpe["group"].tolist() == ["reward.k3=5", "reward.k3=10"]
    assert fpe["n"].tolist() == [2, 2]
    runs = pd.read_csv(sweep / "report" / "runs.csv")
    ok = runs[runs["status"] == "ok"]
    assert (ok["env_steps"] == 300).all() and (ok["curve_source"] == "evaluations.jsonl").all()
    mean = ok[ok["group"] == "reward.k3=5"]["final_position_error"].mean()
    assert fpe.iloc[0]["mean"] == pytest.approx(mean)
    for name in ("learning_curves.png", "bars_final_position_error.png", "paper.md"):
        assert (sweep / "report" / name).exists(), name
    assert len(list((sweep / "report").glob("trajectories_*.png"))) == 2


def test_table6_per_family_when_other_overrides_vary(tmp_path: Path) -> None:
    root = paper_sweep(tmp_path)
    for target in (30, 60):
        write_run(
            root / "t6b" / f"env.target.2={target},reward.k3=20" / "seed=0",
            ["experiment=table6", f"env.target.2={target}", "reward.k3=20", "seed=0"],
            config(0, k3=20.0, target_deg=float(target)),
            ok_status(0.1),
            metrics(0, 0.1, True),
        )
    tables = table6(load_runs([root / "t6", root / "t6b"]))
    assert list(tables) == ["", "reward.k3=20"]
    assert tables["reward.k3=20"]["Target value (°)"].tolist() == ["30", "60", "-"]
    assert tables[""]["Target value (°)"].tolist() == ["30", "60", "300", "-"]


def test_same_overrides_with_different_resolved_configs_are_two_groups(tmp_path: Path) -> None:
    """A preset that changed between two sweeps: the same command line, another config.
    The groups are told apart by the config values that differ, not merged."""
    for name, k6 in (("old", 3.0), ("new", 5.0)):
        for seed in (0, 1):
            cfg = config(seed)
            cfg["reward"]["k6"] = k6
            if name == "new":
                cfg["trainer"]["added_later"] = 1  # a key the old runs lack: not compared
            write_run(
                tmp_path / name / f"seed={seed}",
                [f"seed={seed}"],
                cfg,
                ok_status(1.0),
                metrics(seed, 1.0 if name == "old" else 0.5, True),
            )
    runs = load_runs([tmp_path])
    assert runs.groupby("group", observed=True).size().to_dict() == {
        "reward.k6=3.0": 2,
        "reward.k6=5.0": 2,
    }
    same = load_runs([tmp_path / "old"])
    assert list(same["group"].cat.categories) == ["all"]
