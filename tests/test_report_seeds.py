"""``python -m omniexp.report.seeds``: one configuration's seeds on the same episodes, the
seeds the unit of the statistics (read back from committed evaluation records)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from omniexp.report import seeds

ROOT = Path(__file__).resolve().parents[1]
A27 = [ROOT / "results" / "any_pose" / "a27_batch_256" / f"seed{s}" for s in range(5)]
DRAWS = [f"evaluation_fresh_seed2026129{d}.json" for d in range(2)]


def test_per_run_rates_are_the_records_and_the_intervals_are_over_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "seeds.json"
    assert seeds.main([*map(str, A27), "--episodes", *DRAWS, "--out", str(out)]) == 0
    assert "5 runs on the same 400 episodes" in capsys.readouterr().out
    rows = {row["outcome"]: row for row in json.loads(out.read_text())["rows"]}
    summaries = [[json.loads((run / name).read_text())["summary"] for name in DRAWS] for run in A27]
    within = np.array([np.mean([s["within_goal_rate"] for s in run]) for run in summaries])
    assert rows["within_goal"]["runs"] == pytest.approx(within.tolist())
    assert rows["within_goal"]["mean"] == pytest.approx(within.mean())
    t_low, t_high = stats.t.interval(0.95, 4, loc=within.mean(), scale=stats.sem(within))
    assert rows["within_goal"]["t_ci"] == pytest.approx([t_low, t_high])
    b_low, b_high = rows["within_goal"]["bootstrap_ci"]
    assert within.min() <= b_low < within.mean() < b_high <= within.max()
    unsafe = np.array(
        [np.mean([s["collision_rate"] for s in run]) for run in summaries]
    )  # a27's unsafe ends on these draws never both collide and leave the map
    exits = np.array([np.mean([s["out_of_map_rate"] for s in run]) for run in summaries])
    assert rows["unsafe"]["runs"] == pytest.approx((unsafe + exits).tolist())


@pytest.mark.parametrize(
    "bad",
    [
        [str(A27[0]), "--episodes", DRAWS[0]],  # one run: no statistics over seeds
        [*map(str, A27[:2]), "--resamples", "10"],
        [*map(str, A27[:2]), "--episodes", "evaluation_nothing.json"],
    ],
)
def test_bad_input_is_a_one_line_error(bad: list[str], capsys: pytest.CaptureFixture) -> None:
    assert seeds.main(bad) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def test_an_existing_out_file_is_refused_and_kept(tmp_path: Path, capsys) -> None:
    out = tmp_path / "kept.json"
    out.write_text("mine\n")
    assert seeds.main([*map(str, A27[:2]), "--episodes", DRAWS[0], "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error: --out:") and out.read_text() == "mine\n"
