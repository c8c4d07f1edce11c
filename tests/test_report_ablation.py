"""The ablation: ``conf/ablation/`` steps compose cumulatively from the paper to
``experiment=best``, and ``python -m omniexp.report --format ablation`` tabulates them."""

from __future__ import annotations

import itertools
import json
import math
import re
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
from omniexp.report.ablation import (
    ablation_table,
    best_evaluation_error,
    change_label,
    first_success_step,
)
from omniexp.runfiles import config_differences, flatten_config

#: The step that is exactly ``experiment=best`` (but for the ablation metadata).
BEST_STEP = "a11_long_episodes"
ABLATION = Path(CONF) / "ablation"


def step_files() -> list[tuple[str, dict[str, Any]]]:
    """(option name, its YAML) of every step, in step order."""
    found = [(p.stem, yaml.safe_load(p.read_text())) for p in ABLATION.glob("*.yaml")]
    return sorted(found, key=lambda item: item[1]["ablation"]["step"])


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


def differing(a: dict[str, Any], b: dict[str, Any]) -> set[str]:
    """The keys whose values differ, the ablation metadata aside."""
    keys = {d.split(":")[0] for d in config_differences(a, b)}
    return {k for k in keys if k.split(".")[0] != "ablation"}


def resolved(*overrides: str, resolve: bool = True) -> dict[str, Any]:
    """The composed config flattened, resolved as the report reads a run's (or with its
    interpolations as written)."""
    container = OmegaConf.to_container(composed(*overrides), resolve=resolve)
    assert isinstance(container, dict)
    return flatten_config(container)


def set_by(step_yaml: dict[str, Any]) -> tuple[dict[str, Any], set[str]]:
    """What a step's YAML sets itself: its body's dotted keys -> values, and the groups whose
    option it overrides in its defaults."""
    body = {k: v for k, v in step_yaml.items() if k not in ("defaults", "ablation")}
    groups = {
        key.removeprefix("override /")
        for entry in step_yaml["defaults"]
        if isinstance(entry, dict)
        for key in entry
        if key.startswith("override /")
    }
    return flatten_config(body), groups


def test_steps_are_numbered_in_order_each_pulling_the_previous_one() -> None:
    steps = step_files()
    assert [y["ablation"]["step"] for _, y in steps] == list(range(len(steps)))
    assert all(y["ablation"]["name"] == name for name, y in steps)
    assert steps[0][1]["defaults"][0] == {"/experiment@_global_": "paper_proposed"}
    for (before, _), (_, step_yaml) in itertools.pairwise(steps):
        assert step_yaml["defaults"][0] == before


def test_steps_are_cumulative_one_change_each() -> None:
    """Each step changes only what its own YAML sets (its body's keys, the groups it
    overrides), the label names each of its body's new values, and later steps keep them."""
    previous = resolved("experiment=paper_proposed")
    written = resolved("experiment=paper_proposed", resolve=False)
    kept: dict[str, Any] = {}
    for k, (name, step_yaml) in enumerate(step_files()):
        cfg = composed(f"ablation={name}")
        validate(cfg)
        assert (cfg.ablation.step, cfg.ablation.name) == (k, name)
        values = resolved(f"ablation={name}")
        body, groups = set_by(step_yaml)
        kept.update(body)
        for key, value in kept.items():
            assert values[key] == pytest.approx(value), (name, key)
        as_written = resolved(f"ablation={name}", resolve=False)  # interpolations unexpanded
        diff = differing(written, as_written)
        assert diff, name
        assert all(key in body or key.split(".")[0] in groups for key in diff), (name, diff)
        written = as_written
        label = change_label(previous, values)
        for key in body:
            if previous.get(key) != values[key]:
                assert f"{key}=" in label, (name, key, label)
        previous = values
    assert composed("ablation=a4_goal_obstacles").state.normalize is True  # kept


def test_a0_is_paper_proposed_on_the_common_budget() -> None:
    a0, paper = resolved("ablation=a0_paper"), resolved("experiment=paper_proposed")
    body, groups = set_by(dict(step_files())["a0_paper"])
    assert not groups
    assert differing(paper, a0) == set(body)


def test_docs_list_the_computed_labels() -> None:
    """docs/report.md's table of the steps and docs/results.md's ablation table show, per
    step, what the report computes from the composed configs."""
    labels, previous = {}, resolved("experiment=paper_proposed")
    for name, step_yaml in step_files():
        values = resolved(f"ablation={name}")
        labels[step_yaml["ablation"]["step"]] = change_label(previous, values)
        previous = values
    docs = Path(CONF).parent / "docs"
    steps_table = re.findall(
        r"^\| (\d+) \| `a\d+_\w+` \| `([^`]*)`", (docs / "report.md").read_text(), re.M
    )
    assert {int(k): v for k, v in steps_table} == labels
    text = (docs / "results.md").read_text()
    section = text[text.index("## The ablation:") :]
    results = re.findall(r"^\| (\d+) \| ([^|]+) \| \d+ \|", section[: section.index("\n## ")], re.M)
    rows = {int(k): v for k, v in results if not v.startswith("a0_")}
    assert rows == {k: v for k, v in labels.items() if k > 0}


def test_change_label_rules() -> None:
    before = {
        "seed": 0,
        "ablation.step": 1,
        "trainer.progress": True,
        "agent._target_": "omniexp.agents.ddpg.DDPG",
        "agent.lr": 1e-4,
        "reward.k": 1.0,
        "reward.gone": 3,
        "reward.terms.a._target_": "m.A",
        "reward.terms.a.k": 1.0,
        "reward.terms.old._target_": "m.Old",
        "env.flag": False,
        "env.start": (1.0, 2.0),
    }
    after = {
        "seed": 5,
        "ablation.step": 2,
        "trainer.progress": False,
        "agent._target_": "omniexp.agents.ddpg.TD3",
        "agent.lr": 1e-3,
        "agent.delay": 2,
        "reward.k": 2.0,
        "reward.extra": 0.5,
        "reward.terms.a._target_": "m.A",
        "reward.terms.a.k": 2.0,
        "reward.terms.new._target_": "m.New",
        "reward.terms.new.v": 1,
        "env.flag": True,
        "env.start": (1.0, 3.0),
        "env.added": None,
    }
    assert change_label(before, after) == (
        "agent=TD3 agent.lr=0.001 +env.added=null env.flag=true env.start=[1,3] reward.k=2 "
        "reward.terms[+new,-old]"
    )
    assert change_label(before, before) == ""
    assert change_label({"x.y": 1}, {}) == "~x.y"
    # a key the older run's code did not have yet counts as off there (ADDED_KEYS)
    assert change_label({"x.y": 1}, {"x.y": 1, "env.num_envs": 1}) == ""
    assert change_label({"x.y": 1, "env.num_envs": 1}, {"x.y": 1}) == ""
    assert change_label({"x.y": 1}, {"x.y": 1, "env.num_envs": 16}) == "env.num_envs=16"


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
    names = sorted(name for name, _ in step_files())  # glob sorts: a10 < a2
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
        "agent": {"tau": 0.001 * (step or 0)},  # what each step changes
        "ablation": None if step is None else {"step": step, "name": name},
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
    assert table["change"].tolist() == ["a0_paper", "agent.tau=0.002", "agent.tau=0.01"]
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
    assert (out / "ablation.md").read_text().count("| 10 | agent.tau=0.01 |") == 1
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
    assert table["change"].iloc[-1] == "a0_paper"  # a family's first row: its step's name


@pytest.mark.slow
def test_real_step_run_records_its_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A tiny real run of a step: .hydra/config.yaml names the row, the report reads it."""
    run_dir = tmp_path / "run"
    proc = run_cli("ablation=a1_normalize", *TINY, f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    saved = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
    assert saved.ablation.step == 1 and saved.ablation.name == "a1_normalize"
    assert main([str(run_dir), "--format", "ablation", "--no-plots"]) == 0
    assert "| 1 | a1_normalize | 1 |" in capsys.readouterr().out  # a first row: its name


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
