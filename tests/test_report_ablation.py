"""The ablation: ``conf/ablation/`` steps compose cumulatively from the paper to
``experiment=best``, and ``python -m omniexp.report --format ablation`` tabulates them."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import CONF, TINY, run_cli, sweep_jobs
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import DictConfig, OmegaConf

from omniexp.config import register_resolvers, validate
from omniexp.report import bootstrap_ci, load_runs, main
from omniexp.report.ablation import ablation_table, best_evaluation_error, first_success_step

#: The steps in order and what each one adds to the previous one (dotted key -> value).
STEPS: list[tuple[str, dict[str, Any]]] = [
    ("a0_paper", {"trainer.total_steps": 100000, "trainer.eval_interval": 10000}),
    ("a1_normalize", {"state.normalize": True}),
    ("a2_horizon", {"agent.gamma": 0.99, "agent.tau": 0.005}),
    (
        "a3_shaped",
        {
            "reward.terms.pose_reached._target_": "omniexp.env.shaping.PoseReachedBonus",
            "termination.rules.pose_reached._target_": "omniexp.env.terminations.PoseReached",
        },
    ),
    ("a4_goal_obstacles", {"state._target_": "omniexp.env.states.GoalObstaclesState"}),
    ("a5_exploring_starts", {"env.random_start_prob": 0.5}),
    ("a6_td3", {"agent._target_": "omniexp.agents.ddpg.TD3", "agent.actor_lr": 1e-3}),
    ("a7_log_progress", {"reward.k_logd": 2.0, "reward.k_logtheta": 1.0}),
    (
        "a8_fine_state",
        {"state.fine_position_scale": 0.2, "state.fine_orientation_scale_deg": 10.0},
    ),
    ("a9_select_best", {"trainer.final_policy": "best"}),
    ("a10_budget", {"trainer.total_steps": 150000, "trainer.eval_interval": 5000}),
    ("a11_long_episodes", {"env.max_episode_steps": 800}),
]
#: The top-level part of the config each step may change (besides ``ablation``).
TOUCHES = {
    "a0_paper": ("trainer.",),
    "a1_normalize": ("state.",),
    "a2_horizon": ("agent.",),
    "a3_shaped": ("reward.", "termination."),
    "a4_goal_obstacles": ("state.",),
    "a5_exploring_starts": ("env.",),
    "a6_td3": ("agent.",),
    "a7_log_progress": ("reward.",),
    "a9_select_best": ("trainer.",),
    "a8_fine_state": ("state.",),
    "a10_budget": ("trainer.",),
    "a11_long_episodes": ("env.",),
}
#: The step that is exactly ``experiment=best`` (but for the ablation metadata).
BEST_STEP = "a11_long_episodes"


def composed(*overrides: str) -> DictConfig:
    register_resolvers()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("config", overrides=list(overrides))


def flat(cfg: DictConfig) -> dict[str, Any]:
    """Dotted keys -> values (unresolved), without the ablation metadata."""
    out: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            out[prefix[:-1]] = node

    container = OmegaConf.to_container(cfg, resolve=False)
    assert isinstance(container, dict)
    container.pop("ablation")
    walk(container, "")
    return out


def changed(a: dict[str, Any], b: dict[str, Any]) -> set[str]:
    return {k for k in a.keys() | b.keys() if a.get(k, "<absent>") != b.get(k, "<absent>")}


def test_step_options_are_the_documented_ones() -> None:
    names = sorted(p.stem for p in (Path(CONF) / "ablation").glob("*.yaml"))
    assert names == sorted(name for name, _ in STEPS)


def test_steps_are_cumulative_one_change_each() -> None:
    previous = flat(composed("experiment=paper_proposed"))
    for k, (name, change) in enumerate(STEPS):
        cfg = composed(f"ablation={name}")
        validate(cfg)
        assert (cfg.ablation.step, cfg.ablation.name) == (k, name)
        assert cfg.ablation.change
        values = flat(cfg)
        so_far: dict[str, Any] = {}  # every change so far, this one included (later wins)
        for _, earlier in STEPS[: k + 1]:
            so_far.update(earlier)
        for key, value in so_far.items():
            assert values[key] == pytest.approx(value), (name, key)
        assert {key for key in change if previous.get(key) != change[key]} == set(change), name
        diff = changed(previous, values)
        assert diff and all(key.startswith(TOUCHES[name]) for key in diff), (name, diff)
        previous = values
    assert composed("ablation=a4_goal_obstacles").state.normalize is True  # kept


def test_a0_is_paper_proposed_on_the_common_budget() -> None:
    a0, paper = flat(composed("ablation=a0_paper")), flat(composed("experiment=paper_proposed"))
    assert changed(a0, paper) == {"trainer.total_steps", "trainer.eval_interval"}


def test_best_step_is_experiment_best() -> None:
    step = composed(f"ablation={BEST_STEP}")
    best = composed("experiment=best")
    assert best.ablation is None
    assert flat(step) == flat(best)
    validate(step)


def test_no_ablation_by_default_and_metadata_is_typed() -> None:
    assert composed().ablation is None
    assert composed("experiment=smoke").ablation is None
    with pytest.raises(ConfigCompositionException):
        composed("ablation=a1_normalize", "ablation.stage=1")
    with pytest.raises(ConfigCompositionException):
        composed("ablation=a1_normalize", "ablation.step=one")


def test_tiny_budget_of_a_step_with_experiment_smoke() -> None:
    cfg = composed("ablation=a11_long_episodes", "experiment=smoke")
    assert cfg.trainer.total_steps == 300 and cfg.agent._target_.endswith("TD3")
    assert cfg.ablation.step == 11


def test_sweep_glob_runs_every_step() -> None:
    jobs = sweep_jobs(["ablation=glob(a*)", "seed=range(0,2)"])
    names = sorted(name for name, _ in STEPS)  # glob sorts: a10 < a2
    assert jobs == [[f"ablation={n}", f"seed={s}"] for n in names for s in (0, 1)]


# -- the report over synthetic run folders -----------------------------------------------------

D0 = 0.5
#: step -> (option name, per seed: final error, orientation error, collision, first-success
#: step or None, wall time [s]). Folder names sort a10 < a2: rows must follow the step number.
FAKE: dict[int, tuple[str, list[tuple[float, float, bool, int | None, float]]]] = {
    0: ("a0_paper", [(8.0, 90.0, False, None, 100.0), (6.0, 70.0, True, None, 120.0)]),
    2: (
        "a2_horizon",
        [
            (0.3, 5.0, False, 200, 200.0),
            (0.6, 8.0, False, 300, 300.0),
            (2.0, 9.0, False, None, 250.0),
        ],
    ),
    10: ("a10_last", [(0.1, 1.0, False, 100, 400.0), (0.2, 2.0, False, 300, 500.0)]),
}


def write_run(
    run_dir: Path,
    step: int | None,
    name: str,
    seed: int,
    status: str | None,
    result: tuple[float, float, bool, int | None, float] | None,
    extra: tuple[str, ...] = (),
) -> None:
    """One run folder as run.py writes it (config with ablation metadata, status, metrics,
    evaluations every 100 steps to 400)."""
    cfg: dict[str, Any] = {
        "seed": seed,
        "env": {"d0": D0, "target": [8.0, 7.2, 90.0]},
        "trainer": {"total_steps": 400},
        "ablation": None if step is None else {"step": step, "name": name, "change": f"c{step}"},
    }
    hydra = run_dir / ".hydra"
    hydra.mkdir(parents=True)
    (hydra / "config.yaml").write_text(yaml.safe_dump(cfg))
    overrides = (
        [f"ablation={name}", *extra, f"seed={seed}"] if step is not None else [f"seed={seed}"]
    )
    (hydra / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    if status is not None:
        message = None if status == "ok" else "RuntimeError: boom"
        record = {"status": status, "error": message, "wall_time_s": 9999.0}
        (run_dir / "status.json").write_text(json.dumps(record))
    if result is None:
        return
    error, orientation, collision, first, wall = result
    metrics = {
        "final_position_error": error,
        "orientation_error_deg": orientation,
        "success": error <= D0 and not collision,
        "collision": collision,
        "out_of_map": False,
        "wall_time_s": wall,
        "env_steps": 400,
    }
    (run_dir / "metrics.json").write_text(json.dumps(metrics))
    rows = []
    for at in (100, 200, 300, 400):
        reached = first is not None and at >= first
        value = error if at == 400 else (0.4 if reached else 3.0)
        rows.append({"step": at, "final_position_error": value, "collision": 0.0})
    if first is None:  # close to the target but crashed: not a success
        rows[0].update(final_position_error=0.2, collision=1.0)
    (run_dir / "evaluations.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


@pytest.fixture
def fake_ablation(tmp_path: Path) -> Path:
    """Steps 0, 2, 10 with 2-3 ok seeds each, plus a failed run in step 2 and a missing one
    in step 10."""
    root = tmp_path / "multirun" / "ablation"
    for step, (name, seeds) in FAKE.items():
        for seed, result in enumerate(seeds):
            write_run(root / f"ablation={name}" / f"seed={seed}", step, name, seed, "ok", result)
    write_run(root / "ablation=a2_horizon" / "seed=7", 2, "a2_horizon", 7, "failed", None)
    write_run(root / "ablation=a10_last" / "seed=7", 10, "a10_last", 7, None, None)
    return root


def test_first_success_step_uses_the_success_rule() -> None:
    curve = pd.DataFrame(
        {
            "step": [100, 200, 300],
            "final_position_error": [0.1, 0.6, 0.5],
            "collision": [1.0, 0.0, 0.0],
        }
    )
    assert first_success_step(curve, 0.5) == 300
    assert math.isnan(first_success_step(curve, 0.05))
    assert math.isnan(first_success_step(None, 0.5))


def test_ablation_table_numbers(fake_ablation: Path) -> None:
    table = ablation_table(load_runs([fake_ablation]), n_resamples=500)
    assert table["step"].tolist() == [0, 2, 10]
    assert table["name"].tolist() == ["a0_paper", "a2_horizon", "a10_last"]
    assert table["change"].tolist() == ["c0", "c2", "c10"]
    assert table[["n", "ok", "failed", "missing"]].values.tolist() == [
        [2, 2, 0, 0],
        [4, 3, 1, 0],
        [3, 2, 0, 1],
    ]
    means = []
    for row, (_, seeds) in zip(table.itertuples(), FAKE.values(), strict=True):
        errors = np.array([s[0] for s in seeds])
        orientation = np.array([s[1] for s in seeds])
        means.append(errors.mean())
        assert row.position_error_mean == pytest.approx(errors.mean())
        assert (row.position_error_ci_low, row.position_error_ci_high) == pytest.approx(
            bootstrap_ci([errors], "mean", n_resamples=500)
        )
        assert row.orientation_error_mean == pytest.approx(orientation.mean())
        assert (row.orientation_error_ci_low, row.orientation_error_ci_high) == pytest.approx(
            bootstrap_ci([orientation], "mean", n_resamples=500)
        )
        assert row.wall_time_s_median == pytest.approx(np.median([s[4] for s in seeds]))
    assert math.isnan(table["position_error_delta"].iloc[0])
    assert table["position_error_delta"].tolist()[1:] == pytest.approx(np.diff(means))
    assert table["success"].tolist() == [0, 1, 2]
    assert table["collision_free"].tolist() == [1, 3, 2]
    assert table["seeds_ever_succeeded"].tolist() == [0, 2, 2]
    assert math.isnan(table["first_success_step_median"].iloc[0])
    assert table["first_success_step_median"].tolist()[1:] == [250.0, 200.0]
    # wall time x step / env steps: step 2's seeds 200 s x 200/400 and 300 s x 300/400
    assert table["first_success_wall_time_s_median"].iloc[1] == pytest.approx((100 + 225) / 2)


def test_cli_ablation_format(fake_ablation: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(fake_ablation), "--format", "ablation", "--no-plots"]) == 0
    printed = capsys.readouterr().out
    lines = [line for line in printed.splitlines() if line.startswith("| ")]
    assert lines[0].startswith("| step | change | n | final position error [m], mean [95% CI]")
    rows = [line.split(" | ") for line in lines[1:4]]
    assert [r[0] for r in rows] == ["| 0", "| 2", "| 10"]
    assert rows[1][2] == "4 (1 failed)" and rows[2][2] == "3 (1 missing)"
    assert rows[0][4] == "–" and rows[1][4] == f"{np.mean([0.3, 0.6, 2.0]) - 7.0:+.4g}"
    float(rows[1][6])  # the best evaluation on the way, a number
    assert rows[1][7:9] == ["1/4", "3/4"]
    assert rows[0][9] == "— (0/2)" and rows[1][9] == "250 (2/4)"
    assert "RuntimeError: boom" in printed and "Missing runs (1)" in printed
    out = fake_ablation / "report"
    csv = pd.read_csv(out / "ablation.csv")
    assert csv["step"].tolist() == [0, 2, 10] and csv["n"].tolist() == [2, 4, 3]
    assert (out / "ablation.md").read_text().count("| 10 | c10 |") == 1
    assert (out / "summary.csv").exists()


def test_runs_without_ablation_metadata_one_line_error(
    fake_ablation: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_run(fake_ablation / "plain" / "seed=0", None, "", 0, "ok", (1.0, 1.0, False, None, 1.0))
    assert main([str(fake_ablation), "--format", "ablation", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: --format ablation: 1 of 10 runs")
    assert "no ablation metadata (ablation.step" in err and "plain/seed=0" in err
    assert main([str(fake_ablation), "--no-plots"]) == 0  # the other formats do not need it


def test_other_varying_overrides_give_one_table_each(fake_ablation: Path) -> None:
    for seed in (0, 1):
        result = (1.0 + seed, 3.0, False, None, 10.0)
        run_dir = fake_ablation / "ablation=a0_paper,env=empty" / f"seed={seed}"
        write_run(run_dir, 0, "a0_paper", seed, "ok", result, extra=("env=empty",))
    table = ablation_table(load_runs([fake_ablation]), n_resamples=200)
    assert table[["family", "step"]].values.tolist() == [
        ["", 0],
        ["", 2],
        ["", 10],
        ["env=empty", 0],
    ]
    assert table["position_error_mean"].iloc[-1] == pytest.approx(1.5)
    assert math.isnan(table["position_error_delta"].iloc[-1])


@pytest.mark.slow
def test_real_step_run_records_its_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A tiny real run of a step: .hydra/config.yaml names the row, the report reads it."""
    run_dir = tmp_path / "run"
    proc = run_cli("ablation=a1_normalize", *TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    saved = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    assert saved.ablation.step == 1 and saved.ablation.name == "a1_normalize"
    assert main([str(run_dir), "--format", "ablation", "--no-plots"]) == 0
    assert "| 1 | state.normalize=true | 1 |" in capsys.readouterr().out


def test_best_evaluation_error_is_the_selected_evaluations_position_error() -> None:
    curve = pd.DataFrame(
        {
            "step": [10, 20, 30, 40],
            "final_position_error": [3.0, 0.001, 0.02, 0.03],
            "orientation_error_deg": [1.0, 0.0, 5.0, 0.1],
            "collision": [0.0, 1.0, 0.0, 0.0],  # the closest one crashed: not eligible
            "out_of_map": [0.0, 0.0, 0.0, 0.0],
        }
    )
    # scores 3.01, inf, 0.07, 0.031 -> step 40
    assert best_evaluation_error(curve) == pytest.approx(0.03)
    crashed = curve.assign(collision=1.0)
    assert math.isnan(best_evaluation_error(crashed))
    assert math.isnan(best_evaluation_error(None))
