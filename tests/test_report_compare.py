"""``omniexp.report.compare``: two sets of runs on the same episodes, their rates, the paired
difference and its bootstrap intervals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from omniexp.report import compare

ROOT = Path(__file__).resolve().parents[1]
PAPER_MAP_RUN = ROOT / "results/paper_map_protocol/paper_map_any_start/seed0"
THROUGH_OBSTACLE = ([5.5, 1.24, 0.0], [9.5, 1.24, 0.0])  # blocked on the paper's map
OPEN_LINE = ([2.0, 9.0, 0.0], [8.0, 9.0, 0.0])
RECORD = "evaluation_fresh_seed7.json"
LINES = [THROUGH_OBSTACLE, THROUGH_OBSTACLE, OPEN_LINE, OPEN_LINE]


def episode(line: tuple[list[float], list[float]], outcome: str) -> dict[str, object]:
    """One evaluated episode ending in ``outcome``: goal, collision, out, stall."""
    return {
        "layout_seed": 0,
        "start": line[0],
        "target": line[1],
        "within_goal": outcome == "goal",
        "collision": outcome == "collision",
        "out_of_map": outcome == "out",
        "termination": "truncated" if outcome == "stall" else "pose_reached",
        "final_position_error": 1.0,
    }


def make_run(
    folder: Path, outcomes: list[str], lines: list[tuple[list[float], list[float]]] | None = None
) -> Path:
    """A run folder whose record holds one episode per outcome, on ``lines`` (default LINES)."""
    folder.mkdir(parents=True)
    shutil.copy(PAPER_MAP_RUN / "resolved_config.yaml", folder / "resolved_config.yaml")
    rows = [episode(line, outcome) for line, outcome in zip(lines or LINES, outcomes, strict=True)]
    (folder / RECORD).write_text(json.dumps({"episodes": rows}))
    return folder


def two_sets(tmp_path: Path) -> tuple[list[Path], list[Path]]:
    candidate = [
        make_run(tmp_path / "c0", ["goal", "goal", "goal", "goal"]),
        make_run(tmp_path / "c1", ["collision", "goal", "goal", "goal"]),
    ]
    baseline = [
        make_run(tmp_path / "b0", ["stall", "out", "goal", "goal"]),
        make_run(tmp_path / "b1", ["goal", "collision", "goal", "goal"]),
        make_run(tmp_path / "b2", ["stall", "goal", "goal", "goal"]),
    ]
    return candidate, baseline


def rows_by(table: list[dict[str, object]]) -> dict[tuple[object, object], dict[str, object]]:
    return {(row["group"], row["outcome"]): row for row in table}


def test_rates_are_means_over_runs_and_the_difference_is_paired(tmp_path: Path) -> None:
    candidate_dirs, baseline_dirs = two_sets(tmp_path)
    candidate, _ = compare.read_set(candidate_dirs, [RECORD], "line", 0.3, "runs")
    baseline, _ = compare.read_set(baseline_dirs, [RECORD], "all", 0.3, "--against")
    assert candidate.groups == ["blocked", "blocked", "clear", "clear"]
    baseline = compare.RunSet(baseline.runs, baseline.flags, candidate.groups)
    table = rows_by(compare.compare(candidate, baseline, by="line", resamples=500))
    assert [key[0] for key in table][:: len(compare.OUTCOMES)] == ["all", "clear", "blocked"]
    goal = table[("all", "within_goal")]
    assert goal["candidate"] == pytest.approx((4 / 4 + 3 / 4) / 2)
    assert goal["baseline"] == pytest.approx((2 / 4 + 3 / 4 + 3 / 4) / 3)
    assert goal["difference"] == pytest.approx(goal["candidate"] - goal["baseline"])
    # episode 0: candidate 1/2 vs baseline 1/3 within goal; episode 1: 1 vs 1/3
    assert (goal["higher"], goal["lower"]) == (2, 0)
    unsafe = table[("blocked", "unsafe")]
    assert (unsafe["candidate"], unsafe["baseline"]) == (pytest.approx(0.25), pytest.approx(1 / 3))
    assert table[("blocked", "stalled")]["baseline"] == pytest.approx(1 / 3)
    clear = table[("clear", "within_goal")]  # every run reaches both: nothing to resample
    assert clear["difference"] == 0.0
    assert clear["ci_episodes"] == clear["ci_runs"] == (0.0, 0.0)
    for row in table.values():
        for key in ("ci_episodes", "ci_runs"):
            low, high = row[key]
            assert low <= row["difference"] + 1e-9 and row["difference"] - 1e-9 <= high


def test_the_episode_interval_covers_a_known_difference_about_95_percent_of_the_time() -> None:
    """Two policies whose episodes succeed with known probabilities (0.9 and 0.8, correlated
    through a shared difficulty): the episodes-only interval holds the true difference of
    rates in close to 95% of fresh draws (a wrong, e.g. unpaired or too narrow, resampling
    falls outside 0.88 - 0.99)."""
    rng = np.random.default_rng(1)
    true, covered, trials = 0.1, 0, 300
    for _ in range(trials):
        hard = rng.random(300)
        candidate = (hard < 0.9)[None]
        baseline = (hard < 0.8)[None]
        low, high = compare.paired_difference(candidate, baseline, rng, 400, runs=False)
        covered += low <= true <= high
    assert 0.88 <= covered / trials <= 0.99


def test_pairing_makes_the_interval_narrower_than_independent_draws() -> None:
    rng = np.random.default_rng(2)
    hard = rng.random(400)
    paired = compare.paired_difference(
        (hard < 0.9)[None], (hard < 0.85)[None], rng, 2000, runs=False
    )
    shuffled = compare.paired_difference(
        (hard < 0.9)[None], (rng.permutation(hard) < 0.85)[None], rng, 2000, runs=False
    )
    assert paired[1] - paired[0] < 0.6 * (shuffled[1] - shuffled[0])


def test_resampling_runs_widens_the_interval_when_runs_disagree() -> None:
    rng = np.random.default_rng(3)
    good, bad = np.ones(200, dtype=bool), np.zeros(200, dtype=bool)
    candidate = np.stack([good, bad])  # one seed always, one never
    baseline = np.stack([np.arange(200) % 2 == 0] * 2)
    episodes = compare.paired_difference(candidate, baseline, rng, 2000, runs=False)
    runs = compare.paired_difference(candidate, baseline, rng, 2000, runs=True)
    assert episodes[0] <= 0.0 <= episodes[1] and episodes[1] - episodes[0] < 0.2
    assert runs[0] <= -0.4 and runs[1] >= 0.4


def test_sets_on_other_episodes_are_refused(tmp_path: Path, capsys) -> None:
    candidate = make_run(tmp_path / "c", ["goal"] * 4)
    other = make_run(tmp_path / "b", ["goal"] * 4, LINES[::-1])
    args = [str(candidate), "--against", str(other), "--episodes", RECORD]
    assert compare.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --against:") and "other episodes" in err
    assert len(err.splitlines()) == 1
    third = make_run(tmp_path / "c2", ["goal"] * 3, LINES[:3])
    assert (
        compare.main([str(candidate), str(third), "--against", str(other), "--episodes", RECORD])
        == 2
    )
    assert "runs:" in capsys.readouterr().err


def test_cli_prints_the_table_writes_json_and_refuses_to_overwrite(tmp_path: Path, capsys) -> None:
    candidate_dirs, baseline_dirs = two_sets(tmp_path)
    out = tmp_path / "compare.json"
    args = [
        *map(str, candidate_dirs),
        "--against",
        *map(str, baseline_dirs),
        "--episodes",
        RECORD,
        "--by",
        "line",
        "--resamples",
        "300",
        "--out",
        str(out),
    ]
    assert compare.main(args) == 0
    text = capsys.readouterr().out
    assert "| all (4) | within_goal | 87.50% | 66.67% | +20.83 |" in text
    assert "2 candidate and 3 baseline runs on the same 4 episodes" in text
    record = json.loads(out.read_text())
    assert len(record["rows"]) == 3 * len(compare.OUTCOMES) and record["by"] == "line"
    before = out.read_text()
    assert compare.main(args) == 2
    assert "--out:" in capsys.readouterr().err and out.read_text() == before


def test_several_records_are_pooled_one_after_the_other(tmp_path: Path, capsys) -> None:
    """Two draws of two episodes each: the rates are over all four, and a record that only
    one set has is an error."""
    runs = []
    for name, outcomes in (("c", ["goal", "goal", "collision", "goal"]), ("b", ["out"] * 4)):
        run = make_run(tmp_path / name, outcomes[:2], LINES[:2])
        rows = [episode(line, o) for line, o in zip(LINES[2:], outcomes[2:], strict=True)]
        (run / "evaluation_fresh_seed8.json").write_text(json.dumps({"episodes": rows}))
        runs.append(run)
    candidate, keys = compare.read_set(
        runs[:1], [RECORD, "evaluation_fresh_seed8.json"], "line", 0.3, "runs"
    )
    assert len(keys) == 4 and candidate.groups == ["blocked", "blocked", "clear", "clear"]
    assert candidate.flags["within_goal"].tolist() == [[True, True, False, True]]
    args = [str(runs[0]), "--against", str(runs[1]), "--episodes", RECORD]
    assert compare.main([*args, "evaluation_fresh_seed8.json", "--resamples", "200"]) == 0
    assert "| all (4) | within_goal | 75.00% | 0.00% | +75.00 |" in capsys.readouterr().out
    assert compare.main([*args, "evaluation_fresh_seed9.json"]) == 2
    assert "evaluation_fresh_seed9.json does not exist" in capsys.readouterr().err


def test_the_baseline_can_read_other_records_of_the_same_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--against-episodes``: the same runs evaluated two ways (e.g. with and without the
    safety filter), compared episode by episode."""
    run = make_run(tmp_path / "r0", ["goal", "goal", "goal", "goal"])
    rows = [
        episode(line, o)
        for line, o in zip(LINES, ["collision", "out", "goal", "goal"], strict=True)
    ]
    (run / "evaluation_plain.json").write_text(json.dumps({"episodes": rows}))
    out = tmp_path / "table.json"
    args = [str(run), "--against", str(run), "--episodes", RECORD, "--resamples", "200"]
    assert (
        compare.main([*args, "--against-episodes", "evaluation_plain.json", "--out", str(out)]) == 0
    )
    table = rows_by(json.loads(out.read_text())["rows"])
    assert table[("all", "unsafe")]["difference"] == pytest.approx(-0.5)
    assert table[("all", "within_goal")]["difference"] == pytest.approx(0.5)
    assert compare.main([*args, "--against-episodes", "a.json", "b.json"]) == 2
    assert "--against-episodes: one record per --episodes record" in capsys.readouterr().err
