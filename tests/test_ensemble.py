"""Several runs as one controller (omniexp/ensemble.py, ``CriticVote``): the members' actors
propose, the mean of their critics picks; an ensemble folder is evaluated like a run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_evaluate import RANDOM
from test_trainer import run_tiny

from omniexp.agents.search import CriticVote, QFunction
from omniexp.ensemble import ENSEMBLE_FILE
from omniexp.ensemble import main as ensemble
from omniexp.evaluate import main as evaluate
from omniexp.report.compare import main as compare
from omniexp.report.load import find_run_dirs, run_folders
from omniexp.train.protocol import SUMMARY_KEYS


def prefers(best: np.ndarray) -> QFunction:
    """A critic that rates an action by minus its squared distance to ``best``."""
    return lambda obs, actions: -((actions - best) ** 2).sum(axis=1)


def test_the_vote_takes_the_proposal_the_critics_rate_highest_on_average() -> None:
    left, right = np.array([-1.0, 0.0], np.float32), np.array([1.0, 0.0], np.float32)
    policies = [lambda obs: left, lambda obs: right]
    obs = np.zeros(4, dtype=np.float32)
    # one critic prefers each; the third tips the mean towards the right
    vote = CriticVote(policies, [prefers(left), prefers(right), prefers(right * 0.5)])
    proposals, rating = vote.ratings(obs)
    assert proposals.shape == (2, 2) and rating.shape == (2,)
    assert np.array_equal(vote(obs), right)
    assert rating[1] > rating[0]
    # without the third critic the two tie: the first proposal is taken
    assert np.array_equal(CriticVote(policies, [prefers(left), prefers(right)])(obs), left)
    with pytest.raises(ValueError, match=">= 2 actors"):
        CriticVote(policies[:1], [prefers(left)])


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    run_dir = tmp_path_factory.mktemp("run")
    metrics = run_tiny(run_dir, *RANDOM, "trainer.test_episodes=12")
    return run_dir, metrics


def test_an_ensemble_of_one_run_twice_acts_as_that_run(
    run: tuple[Path, dict], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Identical members propose the same action: the ensemble folder's evaluation is the
    run's own test set to the last digit, recorded as the ensemble with its members."""
    run_dir, metrics = run
    folder = tmp_path / "ensembles" / "twice"
    assert ensemble([str(folder), str(run_dir), str(run_dir)]) == 0
    assert evaluate([str(folder)]) == 0
    record = json.loads((folder / "evaluation.json").read_text())
    assert record["policy"] == "ensemble2:shipped"
    assert [Path(m).resolve() for m in record["members"]] == [run_dir.resolve()] * 2
    assert all(".." not in Path(m).parts for m in record["members"]), "normalised paths"
    assert record["summary"] == {k: metrics[f"test_{k}"] for k in SUMMARY_KEYS}
    rows = [json.loads(r) for r in (run_dir / "test_episodes.jsonl").read_text().splitlines()]
    assert record["episodes"] == rows
    # the report's tables of training runs pass it by; named, it is compared like a run
    assert find_run_dirs(tmp_path) == [] and find_run_dirs(folder) == [folder]
    monkeypatch.chdir(tmp_path)  # the reports name folders inside the working one relatively
    assert run_folders(["ensembles/twice"]) == [Path("ensembles/twice")]
    monkeypatch.undo()
    table = tmp_path / "compare.json"
    assert evaluate([str(run_dir)]) == 0  # the run's own evaluation.json, the same episodes
    args = [str(folder), "--against", str(run_dir), "--episodes", "evaluation.json"]
    assert compare([*args, "--out", str(table)]) == 0
    rows = json.loads(table.read_text())["rows"]
    assert rows and all(row["difference"] == 0.0 for row in rows), rows


def test_bad_ensembles_are_one_line_errors_and_write_nothing(
    run: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir, _ = run
    other = tmp_path / "other"
    assert run_tiny(other, *RANDOM, "trainer.test_episodes=2", "state.normalize=true")
    cases = [
        ([str(tmp_path / "a"), str(run_dir)], "an ensemble needs >= 2 runs, got 1"),
        ([str(tmp_path / "b"), str(run_dir), str(other)], "its state config differs"),
        ([str(tmp_path / "c"), str(run_dir), str(run_dir), "--policy", "x"], "--policy: must"),
        ([str(run_dir), str(run_dir), str(run_dir)], "exists; choose a new folder"),
    ]
    for args, message in cases:
        assert ensemble(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (args, err)
    assert not any((tmp_path / name).exists() for name in "abc")
    assert not (run_dir / ENSEMBLE_FILE).exists()
    folder = tmp_path / "ensemble"
    assert ensemble([str(folder), str(run_dir), str(run_dir)]) == 0
    assert evaluate([str(folder), "--policy", "last", "--out", str(tmp_path / "e.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "members' vote" in err[0] and not (tmp_path / "e.json").exists()
